"""The paper's protocol (its Results section) as data: runs, ground truth, baselines and tables.

:func:`run` executes a :class:`Protocol` and returns an :class:`Outcome` (every result as host
NumPy arrays, every table as a :class:`Table`); :mod:`jaxmorph.report` turns it into CSV files,
``summary.md`` and figures, and ``jaxmorph reproduce`` is the command that does both.

The protocol (paper Sections 5.1-5.2, Tables 6-7 and Appendix B):

* **circle** (R = 0.40 m, the phi space, reward ``sin 2 phi``): SAC, DDPG and PPO for ``episodes``
  episodes; the phi grid sweep, PSO, BO, CMA-ES and gradient ascent at their paper budgets
  (2,025 / 3,630 / 45 / 720 / 60 evaluations);
* **ellipse** (a = 0.40, b = 0.25) and **rectangle** (w = 0.70, h = 0.40), ``r_hyb``, N = 720:
  SAC, DDPG and PPO for ``episodes`` episodes, and CMA-ES, PSO and gradient ascent on the same
  budget of ``episodes`` reward evaluations;
* the dense-grid ground truth of every task (float64 by default) and the paper's two baselines,
  equal-dex (``L1 = L2 = sqrt(E[r^2] / 2)``) and band-match (``L1 = (a + b) / 2``,
  ``L2 = (a - b) / 2`` for the band ``(b, a) = task.band()``).

Every method runs all seeds in one jit call (``jaxmorph.optimize``) with its default config (the RL
agents with the paper's Table 5, ``preset="paper"``: :func:`method_config`); two
runs are in flight at a time on a machine with two or more cores (:func:`default_workers`).

Conventions of the tables:

* designs are canonicalised to ``L1 >= L2`` before they are averaged (the reward is symmetric);
* "mean +- std" across seeds uses the sample standard deviation (``ddof=1``); with one seed the
  std is undefined and written as NaN;
* R is the BEST reward (best design evaluated during the run); GREEDY (the method's final
  recommendation) has its own tables;
* every reward in a table, and every gap, is the reward of the action the method returned
  **re-evaluated in float64** (:func:`rescore_actions`) (the runs themselves are float32, which resolves rewards near the
  optimum to ~6e-8 and can put a float32 reward a few ulps *above* the float64 optimum); the
  per-seed CSVs keep both the run's own reward and the float64 one;
* the circle's phi is recovered from the design, ``phi = atan2(L2, L1)`` (canonical, so
  ``phi <= 45 deg``), and ``w_norm`` is the circle problem's reward (``sin 2 phi``).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import datetime
import os
import platform
import threading
import time
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks

__all__ = [
    "TASKS", "RL_METHODS", "CIRCLE_METHODS", "SHAPE_METHODS", "LABELS", "GAP_TOLS",
    "label", "Protocol", "QUICK_SEEDS", "QUICK_EPISODES", "quick", "Planned", "Run", "Truth", "Outcome",
    "Table", "plan", "min_episodes", "run", "run_one", "ground_truth", "baselines", "rescore_actions",
    "per_seed_table", "circle_summary", "combined_table", "ground_truth_table", "gap_table",
    "phi_deg", "annulus", "environment", "PER_SEED_COLUMNS", "default_workers",
]

TASKS = ("circle", "ellipse", "rectangle")
RL_METHODS = ("sac", "ddpg", "ppo")
#: Circle methods, in the order of the paper's circle summary table.
CIRCLE_METHODS = RL_METHODS + ("grid", "pso", "bo", "cmaes", "gradient")
#: Ellipse/rectangle methods: the paper's three agents first, then ours on the same budget.
SHAPE_METHODS = RL_METHODS + ("cmaes", "pso", "gradient")
LABELS = {
    "sac": "SAC", "ddpg": "DDPG", "ppo": "PPO", "grid": "Grid", "pso": "PSO", "bo": "BO",
    "cmaes": "CMA-ES", "gradient": "Gradient", "random": "Random",
}


def label(method: str) -> str:
    """The name a table or figure shows for ``method``: :data:`LABELS`, else the name itself (a
    user-registered method)."""
    return LABELS.get(method, method)


#: Gap thresholds at which "evaluations to reach the optimum" are counted.
GAP_TOLS = (1e-4, 1e-6)

QUICK_SEEDS = (1, 2)
QUICK_EPISODES = 512


@dataclasses.dataclass(frozen=True)
class Protocol:
    """What :func:`run` runs.

    Args:
      seeds: integer seeds, distinct (the paper's 1-5 by default).
      episodes: RL episodes per seed, and the budget of evaluations of CMA-ES, PSO and gradient
        ascent on the ellipse and rectangle (the paper's 5,000).
      tasks: a subset of :data:`TASKS`, in any order (run in the order of :data:`TASKS`).
      circle_methods: methods run on the circle (default :data:`CIRCLE_METHODS`); the non-RL ones
        run at their paper budgets.
      shape_methods: methods run on the ellipse and rectangle (default :data:`SHAPE_METHODS`).
      x64_ground_truth: compute the ground truth and the baselines in float64.
      label: a name for reports ("full", "quick", ...).
    """

    seeds: tuple[int, ...] = (1, 2, 3, 4, 5)
    episodes: int = 5000
    tasks: tuple[str, ...] = TASKS
    circle_methods: tuple[str, ...] = CIRCLE_METHODS
    shape_methods: tuple[str, ...] = SHAPE_METHODS
    x64_ground_truth: bool = True
    label: str = "full"

    def __post_init__(self):
        from jaxmorph.methods import available
        from jaxmorph.methods.core import check_seeds

        object.__setattr__(self, "seeds", check_seeds(self.seeds))
        _checks.check_int("episodes", self.episodes)
        tasks = tuple(self.tasks)
        for t in tasks:
            _checks.check_choice("task", t, TASKS)
        if not tasks:
            raise ValueError("tasks must name at least one of " + ", ".join(TASKS))
        object.__setattr__(self, "tasks", tuple(t for t in TASKS if t in tasks))
        for field in ("circle_methods", "shape_methods"):
            methods = tuple(getattr(self, field))
            for m in methods:
                _checks.check_choice("method", m, available())
            if len(set(methods)) != len(methods):
                raise ValueError(f"{field} must be distinct, got {list(methods)}")
            object.__setattr__(self, field, methods)
        need = min_episodes(self)
        if self.episodes < need:
            raise ValueError(
                f"episodes must be >= {need} for this protocol (the smallest budget every method "
                f"accepts), got {self.episodes}"
            )

    def methods(self, task: str) -> tuple[str, ...]:
        return self.circle_methods if task == "circle" else self.shape_methods

    def budget(self, task: str, method: str) -> int | None:
        """Evaluations per seed: ``episodes`` for RL (and every method off the circle); on the
        circle the non-RL methods keep their paper budgets (``None``)."""
        if method in RL_METHODS or task != "circle":
            return self.episodes
        return None


def quick(**overrides: Any) -> Protocol:
    """The reduced protocol of ``jaxmorph reproduce --quick`` (what CI runs end to end)."""
    return Protocol(**{"seeds": QUICK_SEEDS, "episodes": QUICK_EPISODES, "label": "quick", **overrides})


def method_config(method: str) -> dict:
    """The keyword arguments a reproduction passes ``optimize`` for ``method``: the RL agents run
    their ``preset="paper"`` (the paper's Table 5, :mod:`jaxmorph.presets`), the other methods their
    defaults."""
    from jaxmorph import presets

    return {"preset": "paper"} if presets.names(method) else {}


class Planned(NamedTuple):
    task: str
    method: str
    budget: int | None  # None: the method's paper budget


def plan(protocol: Protocol) -> list[Planned]:
    """The runs of ``protocol`` in execution order."""
    return [Planned(t, m, protocol.budget(t, m)) for t in protocol.tasks for m in protocol.methods(t)]


def min_episodes(protocol: Protocol) -> int:
    """The smallest ``episodes`` every method of ``protocol`` that is given that budget accepts."""
    from jaxmorph.methods import get_method

    need = 1
    for t in protocol.tasks:
        for m in protocol.methods(t):
            if protocol.budget(t, m) is not None:
                meth = get_method(m, **method_config(m))
                need = max(need, meth.init_evals + meth.evals_per_step)
    return need


class Run(NamedTuple):
    """One method on one task over all seeds: the :class:`~jaxmorph.Result` (host arrays), and
    the float64 rewards of its BEST and GREEDY actions (``(S,)`` each, see :func:`rescore_actions`)."""

    task: str
    method: str
    seeds: tuple[int, ...]
    result: Any
    seconds: float  # wall time including compilation
    best_reward64: np.ndarray
    greedy_reward64: np.ndarray

    def designs(self, which: str = "best") -> np.ndarray:
        """BEST or GREEDY designs ``(S, 3)`` as the method returned them (float64 copies)."""
        _checks.check_choice("which", which, ("best", "greedy"))
        return np.asarray(self.result.best_design if which == "best" else self.result.greedy_design, np.float64)

    def rewards64(self, which: str = "best") -> np.ndarray:
        _checks.check_choice("which", which, ("best", "greedy"))
        return self.best_reward64 if which == "best" else self.greedy_reward64


class Truth(NamedTuple):
    """A task's ground truth and the paper's two baselines (designs ``(3,)``, float64)."""

    task: str
    kind: str
    band: tuple[float, float]  # (b, a): the radial band of the path
    design: np.ndarray
    reward: float
    equal_dex: np.ndarray
    equal_dex_reward: float
    band_match: np.ndarray
    band_match_reward: float
    n_evals: int
    seconds: float


@dataclasses.dataclass
class Outcome:
    """Everything a protocol produced: runs keyed by ``(task, method)``, ground truth by task."""

    protocol: Protocol
    runs: dict[tuple[str, str], Run]
    truth: dict[str, Truth]
    wall_s: float
    env: dict[str, str]

    def methods(self, task: str) -> list[str]:
        return [m for m in self.protocol.methods(task) if (task, m) in self.runs]

    @property
    def complete(self) -> bool:
        return all((p.task, p.method) in self.runs for p in plan(self.protocol))


class Table(NamedTuple):
    """A table as data: column names and rows of plain Python values."""

    columns: tuple[str, ...]
    rows: list[tuple]

    def column(self, name: str) -> list:
        i = self.columns.index(name)
        return [r[i] for r in self.rows]


# ----------------------------------------------------------------------------------------------
# running


def baselines(task_name: str, x64: bool = True) -> dict[str, tuple[np.ndarray, float]]:
    """The paper's two baselines for paper problem ``task_name``: ``{"equal-dex": (design, reward),
    "band-match": (design, reward)}``, designs ``(L1, L2, pi/2)`` from
    :func:`jaxmorph.contextual.baseline_designs` and rewards from the problem's reward (its kind,
    sample count and weights), both computed in float64 if ``x64`` (else in float32)."""
    import jaxmorph as jm
    from jaxmorph.contextual import baseline_designs

    with jax.enable_x64(bool(x64)):
        problem = jm.problems.paper(task_name)
        designs = baseline_designs(problem.task)
        d = jnp.stack(list(designs.values()))
        r = jm.reward(d, problem.task, kind=problem.kind, n_points=problem.n_points, weights=problem.weights)
        return {name: (np.asarray(d[i], np.float64), float(r[i])) for i, name in enumerate(designs)}


def rescore_actions(task_name: str, actions) -> np.ndarray:
    """Float64 rewards of paper problem ``task_name`` at actions ``(..., dim)``
    (:func:`jaxmorph.ground_truth.score`: the action is mapped to its design in float64 too)."""
    import jaxmorph as jm
    from jaxmorph.ground_truth import score

    return score(jm.problems.paper(task_name), actions)


def ground_truth(task_name: str, x64: bool = True) -> Truth:
    """Dense-grid optimum of the paper problem ``task_name`` and the two baselines' rewards."""
    import jaxmorph as jm
    from jaxmorph.ground_truth import optimum

    t0 = time.perf_counter()
    problem = jm.problems.paper(task_name)
    gt = optimum(problem, x64=x64)
    with jax.enable_x64(True):  # tasks keep float64 parameters until used
        band = tuple(float(v) for v in problem.task.band())
    base = baselines(task_name, x64)
    (eq, eq_r), (bm, bm_r) = base["equal-dex"], base["band-match"]
    return Truth(
        task=task_name, kind=problem.kind, band=band, design=np.asarray(gt.design, np.float64), reward=float(gt.reward),
        equal_dex=eq, equal_dex_reward=eq_r, band_match=bm, band_match_reward=bm_r,
        n_evals=int(gt.n_evals), seconds=time.perf_counter() - t0,
    )


def run_one(protocol: Protocol, planned: Planned) -> Run:
    """Run one planned (task, method) over all seeds of ``protocol``."""
    import jaxmorph as jm

    problem = jm.problems.paper(planned.task)
    t0 = time.perf_counter()
    res = jm.optimize(planned.method, problem, seeds=protocol.seeds, budget=planned.budget,
                      **method_config(planned.method))
    res = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(res))  # host arrays
    seconds = time.perf_counter() - t0
    r64 = rescore_actions(planned.task, np.stack([np.asarray(res.best_action), np.asarray(res.greedy_action)]))
    return Run(planned.task, planned.method, protocol.seeds, res, seconds, r64[0], r64[1])


def environment() -> dict[str, str]:
    """Versions, device and machine load, for reports."""
    dev = jax.devices()[0]
    try:
        load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:  # not available on this platform
        load = "n/a"
    return {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "jax": jax.__version__,
        "device": f"{dev.device_kind} ({dev.platform}, {jax.device_count()} device(s))",
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores, Python {platform.python_version()}",
        "load": load,
    }


def default_workers() -> int:
    """Runs in flight at once: 2 on a machine with two or more cores, else 1. Each run is mostly
    XLA compilation (single-threaded, and it releases the GIL), so two at a time use both cores of
    a 2-core CPU; more buys nothing there."""
    return max(1, min(2, os.cpu_count() or 1))


def run(
    protocol: Protocol,
    on_truth: Callable[[Truth], None] | None = None,
    on_run: Callable[[Run, int, int], None] | None = None,
    workers: int | None = None,
    progress: Any = None,
) -> Outcome:
    """Run ``protocol``: the ground truth of every task, then every planned run.

    Args:
      protocol: what to run.
      on_truth: called with each task's :class:`Truth` (in task order) once it is computed, before
        any ``on_run``.
      on_run: called as ``on_run(run, index, total)`` as each run finishes (``index`` counts the
        finished runs from 1), e.g. to write its per-seed CSV at once, so an interrupted protocol
        keeps what finished. Both callbacks are called in the calling thread.
      workers: jobs in flight at once, each on its own thread (default :func:`default_workers`).
        Results do not depend on it (every run is its own jit call with its own keys); per-run wall
        times do, as runs share the CPU.
      progress: a text stream (e.g. ``sys.stderr``) that gets one line as each run starts, its place
        in the plan and what it is: ``[3/20] sac on ellipse (5 seeds)``; ``None``: no lines.

    Returns:
      :class:`Outcome`. A ``KeyboardInterrupt`` (or any error) propagates after the runs not yet
      started are cancelled; what ``on_run`` saw is complete.
    """
    workers = default_workers() if workers is None else _checks.check_int("workers", workers)
    t0 = time.perf_counter()
    env = environment()
    todo = plan(protocol)
    truth, runs = {}, {}
    lock = threading.Lock()

    def job(i: int, planned: Planned) -> Run:
        if progress is not None:
            with lock:  # one whole line per job, whichever worker starts it
                progress.write(f"[{i}/{len(todo)}] {planned.method} on {planned.task} "
                               f"({len(protocol.seeds)} seed{'s' if len(protocol.seeds) > 1 else ''})\n")
                progress.flush()
        return run_one(protocol, planned)

    pool = concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="jaxmorph-run")
    try:
        gt = {t: pool.submit(ground_truth, t, protocol.x64_ground_truth) for t in protocol.tasks}
        pending = {pool.submit(job, i, p): p for i, p in enumerate(todo, 1)}
        for t, f in gt.items():
            truth[t] = f.result()
            if on_truth is not None:
                on_truth(truth[t])
        for i, f in enumerate(concurrent.futures.as_completed(pending), 1):
            r = f.result()
            runs[(r.task, r.method)] = r
            if on_run is not None:
                on_run(r, i, len(todo))
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)  # runs in flight finish; none start
        raise
    pool.shutdown(wait=True)
    env["load_end"] = environment()["load"]
    env["workers"] = str(workers)
    return Outcome(protocol, runs, truth, time.perf_counter() - t0, env)


# ----------------------------------------------------------------------------------------------
# tables


def phi_deg(design: np.ndarray) -> np.ndarray:
    """The circle's phi in degrees, ``atan2(L2, L1)`` of the canonical design (``<= 45``)."""
    d = np.asarray(design, np.float64)
    l1, l2 = np.maximum(d[..., 0], d[..., 1]), np.minimum(d[..., 0], d[..., 1])
    return np.degrees(np.arctan2(l2, l1))


def annulus(design: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reachable annulus ``(r_min, r_max) = (|L1 - L2|, L1 + L2)`` of designs ``(..., 3)``."""
    d = np.asarray(design, np.float64)
    return np.abs(d[..., 0] - d[..., 1]), d[..., 0] + d[..., 1]


def _canonical(design) -> np.ndarray:
    d = np.array(design, np.float64)
    swap = d[..., 1] > d[..., 0]
    d[swap, 0], d[swap, 1] = d[swap, 1], d[swap, 0].copy()
    return d


def _std(x) -> float:
    x = np.asarray(x, np.float64)
    return float(np.std(x, ddof=1)) if x.size > 1 else float("nan")


PER_SEED_COLUMNS = (
    "seed", "best_L1", "best_L2", "best_theta2", "best_reward", "best_reward_f64",
    "greedy_L1", "greedy_L2", "greedy_theta2", "greedy_reward", "greedy_reward_f64", "evaluations",
)


def per_seed_table(r: Run) -> Table:
    """One row per seed: BEST and GREEDY designs as the method returned them (not canonicalised),
    the run's own (float32) reward and the design's float64 reward, and the evaluations made."""
    res = r.result
    b, g = r.designs("best"), r.designs("greedy")
    rows = [(int(s), float(b[i, 0]), float(b[i, 1]), float(b[i, 2]), float(res.best_reward[i]),
             float(r.best_reward64[i]), float(g[i, 0]), float(g[i, 1]), float(g[i, 2]),
             float(res.greedy_reward[i]), float(r.greedy_reward64[i]), int(res.n_evals))
            for i, s in enumerate(r.seeds)]
    return Table(PER_SEED_COLUMNS, rows)


def circle_summary(outcome: Outcome, which: str = "best") -> Table:
    """The paper's circle table: one row per method, means over seeds of the canonical design."""
    _checks.check_choice("which", which, ("best", "greedy"))
    rows = []
    for m in outcome.methods("circle"):
        r = outcome.runs[("circle", m)]
        d, w = _canonical(r.designs(which)), r.rewards64(which)
        rows.append((label(m), float(np.mean(phi_deg(d))), float(np.mean(d[:, 0])),
                     float(np.mean(d[:, 1])), float(np.mean(w))))
    return Table(("Method", "phi_deg", "L1_m", "L2_m", "w_norm"), rows)


def combined_table(outcome: Outcome, task: str, which: str = "best") -> Table:
    """The paper's per-algorithm table for ``task``: mean and std over seeds of the canonical L1,
    L2 and the reward (rows in protocol order: SAC, DDPG, PPO, then further methods)."""
    _checks.check_choice("which", which, ("best", "greedy"))
    rows = []
    for m in outcome.methods(task):
        run_ = outcome.runs[(task, m)]
        d, r = _canonical(run_.designs(which)), run_.rewards64(which)
        rows.append((label(m), float(np.mean(d[:, 0])), _std(d[:, 0]), float(np.mean(d[:, 1])),
                     _std(d[:, 1]), float(np.mean(r)), _std(r)))
    return Table(("Algo", "L1_mean", "L1_std", "L2_mean", "L2_std", "R_mean", "R_std"), rows)


def ground_truth_table(truth: "Outcome | dict[str, Truth]") -> Table:
    """One row per task (in :data:`TASKS` order): the optimum and the two baselines. Accepts an
    :class:`Outcome` or a ``{task: Truth}`` mapping (so it can be written before any run)."""
    truth = truth.truth if isinstance(truth, Outcome) else truth
    cols = (
        "task", "kind", "L1", "L2", "reward", "equal_dex_L1", "equal_dex_L2", "equal_dex_reward",
        "band_match_L1", "band_match_L2", "band_match_reward",
    )
    rows = []
    for t in (t for t in TASKS if t in truth):
        g = truth[t]
        rows.append((t, g.kind, float(g.design[0]), float(g.design[1]), g.reward,
                     float(g.equal_dex[0]), float(g.equal_dex[1]), g.equal_dex_reward,
                     float(g.band_match[0]), float(g.band_match[1]), g.band_match_reward))
    return Table(cols, rows)


def _median_hits(hits: np.ndarray):
    ok = hits[hits > 0]
    return (float(np.median(ok)) if ok.size else None), int(ok.size)


def gap_table(outcome: Outcome) -> Table:
    """Per (task, method): evaluations, wall time, BEST/GREEDY gaps to the ground truth (float64
    rewards of the returned designs; median and worst over seeds) and the evaluations until the best-so-far gap is below each of
    :data:`GAP_TOLS` (median over the seeds that got there, and how many did)."""
    cols = ["task", "method", "evaluations", "seconds", "best_gap_median", "best_gap_max",
            "greedy_gap_median", "greedy_gap_max"]
    for tol in GAP_TOLS:
        cols += [f"evals_to_{tol:g}", f"seeds_reaching_{tol:g}"]
    rows = []
    for t in outcome.protocol.tasks:
        opt = outcome.truth[t].reward
        for m in outcome.methods(t):
            r = outcome.runs[(t, m)]
            bg, gg = opt - r.best_reward64, opt - r.greedy_reward64
            row = [t, label(m), int(r.result.n_evals), r.seconds, float(np.median(bg)),
                   float(np.max(bg)), float(np.median(gg)), float(np.max(gg))]
            for tol in GAP_TOLS:
                row += list(_median_hits(r.result.evals_to_gap(opt, tol)))
            rows.append(tuple(row))
    return Table(tuple(cols), rows)


def runs_of(outcome: Outcome, task: str, methods: Sequence[str] | None = None) -> list[Run]:
    ms = outcome.methods(task) if methods is None else [m for m in methods if (task, m) in outcome.runs]
    return [outcome.runs[(task, m)] for m in ms]

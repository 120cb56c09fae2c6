"""One functional interface for every optimiser, and the driver that runs it under ``lax.scan``.

A :class:`Method` is a record of pure functions over an explicit state pytree, in the spirit of
optax's ``GradientTransformation`` and evosax's ``ask``/``tell``::

    state, evals = method.init(key, problem)          # may evaluate (PSO's swarm, BO's design)
    state, evals = method.step(state, key, problem)   # exactly `evals_per_step` evaluations
    action = method.recommend(state, problem)         # the GREEDY recommendation now

``evals`` is an :class:`Evals` record (the actions evaluated and their rewards). Every evaluation
goes through ``problem(actions)`` (or ``jax.value_and_grad`` of it), so the reward lives in one
place. Ask/tell methods are built with :func:`from_ask_tell`.

:func:`solve` runs one seed for a budget of evaluations; :func:`solve_seeds` vmaps it over PRNG keys
and is jit-compiled once per (method, problem structure, budget): all seeds in one call.
:func:`optimize` is the front door by method name, and :func:`sweep` runs a method for several
values of numeric config fields and every seed in one compiled call.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import sys
from typing import Any, Callable, NamedTuple

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks, _random, runtime
from jaxmorph.methods import registry
from jaxmorph.problem import Problem, check_single_task

__all__ = [
    "Evals",
    "Method",
    "Result",
    "from_ask_tell",
    "solve",
    "solve_seeds",
    "optimize",
    "sweep",
    "numeric_fields",
    "keys_from_seeds",
    "n_steps_for_budget",
    "evaluate_in_panels",
    "canonicalize",
    "check_seeds",
    "MAX_SEED",
    "keep_best",
    "nan_to_neginf",
    "resolve_devices",
    "PROGRESS_REPORTS",
]

#: Progress reports per run with ``progress=True`` (one every 5% of the steps; every step of a
#: shorter run).
PROGRESS_REPORTS = 20


class Evals(NamedTuple):
    """Evaluations made by one ``init`` or ``step``: actions ``(k, dim)`` and rewards ``(k,)``."""

    actions: jax.Array
    rewards: jax.Array


class Method(NamedTuple):
    """An optimiser as pure functions. Hashable (so jit can cache on it) when built once per config.

    Attributes:
      name: short name ("cmaes", "pso", ...).
      init: ``(key, problem) -> (state, Evals)``; ``Evals`` may hold zero evaluations.
      step: ``(state, key, problem) -> (state, Evals)`` with exactly ``evals_per_step`` evaluations.
      recommend: ``(state, problem) -> action (dim,)``: the final (GREEDY) recommendation, or
        ``None``: the best action evaluated (GREEDY is BEST).
      evals_per_step: evaluations made by each ``step``.
      init_evals: evaluations made by ``init``.
      default_budget: the paper's budget of evaluations for this method (``None``: no default).
      config: the frozen config the method was built from (for reports).
      extras: optional ``(state, problem) -> pytree`` of small things to return from the final state
        (e.g. an RL agent's policy parameters, for contextual use); they appear in
        ``Result.extras`` with a leading seed axis. Keep it small: it is returned per seed.
      pools: whether the method accepts a task pool (a problem whose task has batch shape
        ``(K,)``: one policy for every task, as the RL agents do); a method that optimises one
        design for one task refuses a pool with advice.
      compile_for: ``"latency"`` (XLA's older CPU emitters: less compile time, the default) or
        ``"throughput"`` (XLA's defaults: the RL agents, whose training runs faster so); see
        :mod:`jaxmorph.runtime`.
    """

    name: str
    init: Callable
    step: Callable
    recommend: Callable | None = None
    evals_per_step: int = 1
    init_evals: int = 0
    default_budget: int | None = None
    config: Any = None
    extras: Callable | None = None
    pools: bool = False
    compile_for: str = "latency"


def check_keys(keys) -> jax.Array:
    """``keys`` as PRNG keys, one per seed: raw uint32 keys ``(S, 2)`` (threefry) or typed keys of shape
    ``(S,)``; otherwise an error naming ``keys``."""
    if isinstance(keys, jax.Array) and jnp.issubdtype(keys.dtype, jax.dtypes.prng_key):
        if keys.ndim != 1 or keys.shape[0] < 1:
            raise ValueError(f"keys must be a 1-D array of typed PRNG keys (one per seed), got shape {keys.shape}")
        return keys
    try:
        arr = np.asarray(keys)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"keys must be PRNG keys of shape (S, 2), got {keys!r}") from exc
    width = jax.eval_shape(lambda: jax.random.PRNGKey(0)).shape[-1]  # 2 for threefry (JAX's default)
    if arr.dtype != np.uint32 or arr.ndim != 2 or arr.shape[1] != width or arr.shape[0] < 1:
        raise ValueError(f"keys must be uint32 PRNG keys of shape (S, {width}) (jax.random.PRNGKey per seed), "
                         f"got dtype {arr.dtype} and shape {arr.shape}")
    return jnp.asarray(keys)


def from_ask_tell(
    name: str,
    init: Callable,
    ask: Callable,
    tell: Callable,
    recommend: Callable | None,
    evals_per_step: int,
    default_budget: int | None = None,
    config: Any = None,
    extras: Callable | None = None,
) -> Method:
    """Build a :class:`Method` from ask/tell functions.

    ``init(key, problem) -> state`` (no evaluations), ``ask(state, key, problem) -> (actions,
    state)``, ``tell(state, actions, rewards, key, problem) -> state``; ``recommend`` as in
    :class:`Method` (``None``: GREEDY is BEST).
    """

    def _init(key, problem):
        state = init(key, problem)
        empty = Evals(jnp.zeros((0, problem.dim)), jnp.zeros((0,)))
        return state, empty

    def _step(state, key, problem):
        k_ask, k_tell = _random.split(key)
        actions, state = ask(state, k_ask, problem)
        rewards = problem(actions)
        state = tell(state, actions, rewards, k_tell, problem)
        return state, Evals(actions, rewards)

    return Method(name, _init, _step, recommend, evals_per_step, 0, default_budget, config, extras)


@struct.dataclass(eq=False)
class Result:
    """What a run returns, per seed (every array has a leading seed axis ``S``; a :func:`sweep`
    adds a leading axis ``H`` before it).

    Attributes:
      best_action, best_design, best_reward: BEST, the best design evaluated during the run.
      greedy_action, greedy_design, greedy_reward: GREEDY, the method's final recommendation,
        scored after the run (not counted in ``n_evals``; where the method has no
        recommendation, GREEDY is BEST and its reward BEST's).
      curve: ``(S, n_evals)`` best-so-far reward after each evaluation.
      rewards: ``(S, n_evals)`` the reward of each evaluation in order (training curves).
      extras: what the method's ``extras`` exported from its final state (``{}`` if nothing).
      n_evals: evaluations made per seed (a Python int).
      method, problem: names, for reports.

    A pytree (a pytree dataclass, :mod:`jaxmorph._struct`): the arrays and ``extras`` are its leaves; ``n_evals``,
    ``method`` and ``problem`` are static.
    """

    best_action: jax.Array
    best_design: jax.Array
    best_reward: jax.Array
    greedy_action: jax.Array
    greedy_design: jax.Array
    greedy_reward: jax.Array
    curve: jax.Array
    rewards: jax.Array
    extras: Any = struct.field(default_factory=dict)
    n_evals: int = struct.field(pytree_node=False, default=0)
    method: str = struct.field(pytree_node=False, default="")
    problem: str = struct.field(pytree_node=False, default="")

    @property
    def n_seeds(self) -> int:
        return int(np.shape(self.best_reward)[0])

    def gap(self, optimum: float, which: str = "best", problem=None) -> np.ndarray:
        """The gap of BEST (``which="best"``) or GREEDY (``"greedy"``) per seed: ``reference -
        reward``, never negative.

        ``problem`` given, each seed's action is re-scored in float64
        (:func:`jaxmorph.ground_truth.score`), as the command line does; otherwise the run's own
        rewards are used (float32 in a float32 run, so one can round above a float64 optimum).
        The reference is ``optimum``, or the largest of those rewards if one exceeds it (a reward
        rounded up, or a design that the ground truth's grid missed): the best value known.
        """
        _checks.check_choice("which", which, ("best", "greedy"))
        optimum = _checks.as_real("optimum", optimum)
        if problem is not None:
            from jaxmorph.ground_truth import score

            r = score(problem, self.best_action if which == "best" else self.greedy_action)
        else:
            r = np.asarray(self.best_reward if which == "best" else self.greedy_reward, np.float64)
        finite = r[np.isfinite(r)]
        reference = max(optimum, float(finite.max())) if finite.size else optimum
        return reference - r

    def evals_to_gap(self, optimum: float, tol: float) -> np.ndarray:
        """Per seed, the number of evaluations until the best-so-far gap is ``<= tol`` (-1: never)."""
        optimum, tol = _checks.as_real("optimum", optimum), _checks.as_real("tol", tol)
        hit = (optimum - np.asarray(self.curve)) <= tol
        first = np.argmax(hit, axis=1) + 1
        return np.where(hit.any(axis=1), first, -1)

    def canonical_designs(self, which: str = "best") -> np.ndarray:
        """Designs with ``L1 >= L2`` (the reward is symmetric in L1 <-> L2), shape ``(S, 3)``."""
        _checks.check_choice("which", which, ("best", "greedy"))
        d = np.array(self.best_design if which == "best" else self.greedy_design)  # on the host: no compile
        l1, l2 = d[..., 0].copy(), d[..., 1].copy()
        d[..., 0], d[..., 1] = np.maximum(l1, l2), np.minimum(l1, l2)
        return d

    def summary(self, optimum: float | None = None, problem=None) -> str:
        """One line per seed: BEST's design and reward, GREEDY's reward and, given ``optimum``,
        BEST's :meth:`gap` (with ``problem``: re-scored in float64)."""
        d = self.canonical_designs("best")
        gaps = None if optimum is None else self.gap(optimum, "best", problem)
        lines = [f"{self.method} on {self.problem}: {self.n_seeds} seed(s), {self.n_evals} evaluations each"]
        for i in range(self.n_seeds):
            s = (
                f"  seed #{i}: BEST L1={d[i, 0]:.5f} L2={d[i, 1]:.5f} reward={float(self.best_reward[i]):.6f}"
                f"  GREEDY reward={float(self.greedy_reward[i]):.6f}"
            )
            if gaps is not None:
                s += f"  gap={float(gaps[i]):.2e}"
            lines.append(s)
        return "\n".join(lines)


def nan_to_neginf(rewards: jax.Array) -> jax.Array:
    """``rewards`` with NaN (an invalid design) replaced by ``-inf``, so that it never wins."""
    return jnp.where(jnp.isnan(rewards), -jnp.inf, rewards)


#: :func:`evaluate_in_panels` pads a seed's batch of designs to a multiple of this many.
PANEL = 16


def evaluate_in_panels(problem: Problem, actions: jax.Array) -> jax.Array:
    """``problem(actions)`` for ``(k, dim)`` actions, evaluated padded to a multiple of
    :data:`PANEL` designs (the padding's rewards are dropped).

    The reward's two sums over the samples are one vector-matrix product over every design of the
    call (:func:`jaxmorph.reward.terms_from_radii`); under vmapped seeds, over every seed's designs
    together. XLA's CPU kernel for it adds the columns of a last, partial panel in another order
    than the others, so a design's reward could depend on where its seed sits in the call and on
    how many seeds there are. Padded, each seed's designs fill whole panels (any panel width that
    divides ``2 * PANEL``), alone or among others: the same bits either way.
    """
    pad = -actions.shape[0] % PANEL
    if pad == 0:
        return problem(actions)
    return problem(jnp.concatenate([actions, jnp.zeros((pad,) + actions.shape[1:], actions.dtype)]))[: actions.shape[0]]


def keep_best(actions: jax.Array, rewards: jax.Array, best_a: jax.Array, best_r: jax.Array):
    """The better of ``(best_a, best_r)`` and the best of ``k`` new evaluations.

    Args:
      actions: ``(k, dim)`` evaluated actions; rewards: ``(k,)`` their rewards (NaN never wins).
      best_a, best_r: the incumbent action ``(dim,)`` and reward ``()``.

    Returns:
      ``(best_a, best_r)``: the incumbent unless a new reward is strictly greater (ties keep the
      incumbent; among new ones the first maximum wins).
    """
    if rewards.shape[0] == 0:
        return best_a, best_r
    r = nan_to_neginf(rewards)
    i = jnp.argmax(r)
    better = r[i] > best_r
    return jnp.where(better, actions[i], best_a), jnp.where(better, r[i], best_r)


def canonicalize(design: jax.Array) -> jax.Array:
    """Swap L1 and L2 where needed so that ``L1 >= L2``.

    The reward is symmetric under L1 <-> L2 (the annulus and every IK elbow angle are), so a method
    may land on either of two mirror-image optima; averaging raw designs across seeds would mix them
    and report a design that is optimal for nobody.
    """
    l1, l2 = design[..., 0], design[..., 1]
    hi, lo = jnp.maximum(l1, l2), jnp.minimum(l1, l2)
    return design.at[..., 0].set(hi).at[..., 1].set(lo)


def _memory_bytes() -> int:
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # not POSIX: assume 2^40 bytes
        return 2**40


#: The most steps one run may take: ``lax.scan`` counts them in int32.
MAX_STEPS = 2**31 - 1


def n_steps_for_budget(method: Method, budget: int | None, n_seeds: int = 1) -> int:
    """Number of steps that fit in ``budget`` evaluations (never exceeding it).

    Budgets a run cannot hold are refused: more than :data:`MAX_STEPS` steps, or a curve and a
    reward per evaluation (``2 * budget * n_seeds`` floats, returned by every run) larger than the
    machine's memory.
    """
    if budget is None:
        if method.default_budget is None:
            raise ValueError(f"method {method.name!r} has no default budget; pass budget=<evaluations>")
        budget = method.default_budget
    budget = _checks.check_int("budget", budget, minimum=1)
    minimum = method.init_evals + method.evals_per_step
    if budget < minimum:
        raise ValueError(
            f"budget={budget} is too small for {method.name!r}: it needs at least {minimum} evaluations "
            f"({method.init_evals} at init + {method.evals_per_step} per step)"
        )
    n_steps = (budget - method.init_evals) // method.evals_per_step
    if n_steps > MAX_STEPS:
        raise ValueError(
            f"budget={budget} is too large for {method.name!r}: at most {MAX_STEPS} steps of "
            f"{method.evals_per_step} evaluations fit in one run"
        )
    need = 2 * (method.init_evals + n_steps * method.evals_per_step) * n_seeds * jnp.dtype(jnp.result_type(float)).itemsize
    if need > _memory_bytes():
        limit = _memory_bytes() // (2 * n_seeds * jnp.dtype(jnp.result_type(float)).itemsize)
        raise ValueError(
            f"budget={budget} is too large: the curve and rewards of {n_seeds} seed(s) alone take "
            f"{need / 2**30:.3g} GiB, more than this machine's {_memory_bytes() / 2**30:.3g} GiB "
            f"(at most budget={limit} here)"
        )
    return n_steps


def solve(method: Method, problem: Problem, key: jax.Array, n_steps: int, report: Callable | None = None):
    """Run one seed: ``init``, then ``n_steps`` steps under ``lax.scan``, and score GREEDY.

    ``report``, if given, is called inside the scan body (so it is traced) as
    ``report(step, best_reward)`` after each step, with the step's index (0-based, not batched)
    and the best reward so far.

    Returns a dict of per-seed arrays (see :class:`Result`).
    """
    return _add_greedy_rewards(method, problem, _run(method, problem, key, n_steps, report), n_lead=0)


def _run(method: Method, problem: Problem, key: jax.Array, n_steps: int, report: Callable | None = None):
    """:func:`solve` without GREEDY's reward. The seeds' drivers leave it out and score every
    GREEDY action in one program after the run (:func:`_add_greedy_rewards`): evaluated inside the
    driver, the reward would be compiled twice into it, once in the loop and once after."""
    k_init, k_loop = _random.split(key)
    state, ev0 = method.init(k_init, problem)
    dtype = jnp.result_type(float)

    none_yet = jnp.zeros((problem.dim,), dtype), jnp.asarray(-jnp.inf, dtype)
    best_a, best_r = keep_best(ev0.actions, ev0.rewards, *none_yet)

    def body(carry, xs):
        state, best_a, best_r = carry
        k, i = xs
        state, ev = method.step(state, k, problem)
        best_a, best_r = keep_best(ev.actions, ev.rewards, best_a, best_r)
        if report is not None:
            report(i, best_r)
        return (state, best_a, best_r), ev.rewards

    keys = _random.split(k_loop, n_steps)
    xs = (keys, jnp.arange(n_steps, dtype=jnp.int32))
    (state, best_a, best_r), step_rewards = jax.lax.scan(body, (state, best_a, best_r), xs)
    rewards = jnp.concatenate([ev0.rewards.astype(dtype), step_rewards.reshape(-1).astype(dtype)])
    curve = _running_max(nan_to_neginf(rewards))
    greedy_a = best_a if method.recommend is None else method.recommend(state, problem)
    return dict(
        best_action=best_a,
        best_design=problem.design(best_a),
        best_reward=best_r,
        greedy_action=greedy_a,
        greedy_design=problem.design(greedy_a),
        curve=curve,
        rewards=rewards,
        extras={} if method.extras is None else method.extras(state, problem),
    )


def _running_max(x: jax.Array) -> jax.Array:
    """``lax.cummax(x)`` for a 1-D ``x``, as a sequential scan: the same numbers (a maximum is
    exact in any order), and XLA's CPU compiler takes a quarter of the time over it."""
    return jax.lax.scan(lambda m, v: (jnp.maximum(m, v),) * 2, jnp.asarray(-jnp.inf, x.dtype), x)[1]


# --------------------------------------------------------------------------------------------
# Progress: a host callback compiled into the scan body only when asked for.
# --------------------------------------------------------------------------------------------

_SEED_AXIS = "seed"  # the vmapped seed axis (its name lets the progress report reduce over seeds)


def _print_progress(label: str, total: int, done, best) -> None:
    """One progress report: a bar redrawn in place on a terminal (stderr), a line otherwise."""
    done, best = int(done), float(best)
    stream = sys.stderr
    if getattr(stream, "isatty", lambda: False)():
        width = 30
        filled = min(width, round(width * done / total))
        end = "\n" if done >= total else ""
        stream.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total} evaluations, best {best:.6g}{end}")
    else:
        stream.write(f"{label}: {done}/{total} evaluations, best reward {best:.6g}\n")
    stream.flush()


def _progress_report(method: Method, n_steps: int, problem: Problem) -> Callable:
    """``report(step, best)`` for :func:`solve`: after the steps that cross a multiple of
    ``n_steps / PROGRESS_REPORTS`` (and the last), a host callback with the evaluations done and
    the best reward over the vmapped seeds."""
    n_reports = min(n_steps, PROGRESS_REPORTS)
    total = method.init_evals + n_steps * method.evals_per_step
    host = functools.partial(_print_progress, f"{method.name} on {problem.name}", total)

    def report(i, best_r):
        best = jax.lax.pmax(best_r, _SEED_AXIS)
        crossed = (i + 1) * n_reports // n_steps > i * n_reports // n_steps
        done = method.init_evals + (i + 1) * method.evals_per_step
        jax.lax.cond(crossed, lambda: jax.debug.callback(host, done, best), lambda: None)

    return report


def _solve_seeds(method, n_steps, problem, keys, progress: bool = False):
    """Every seed's run, vmapped; GREEDY's reward is added by :func:`_add_greedy_rewards`."""
    report = _progress_report(method, n_steps, problem) if progress else None
    return jax.vmap(lambda k: _run(method, problem, k, n_steps, report), axis_name=_SEED_AXIS)(keys)


_solve_jits = {kind: runtime.jit_for(_solve_seeds, kind, static_argnums=(0, 1), static_argnames=("progress",))
               for kind in runtime.COMPILE_FOR}
_solve_seeds_jit = _solve_jits["latency"]


def _compile_for(method: Method) -> str:
    return runtime.check_compile_for(method.compile_for, f"method {method.name!r}: compile_for")


def _solve_jit_for(method: Method):
    """The jitted :func:`_solve_seeds` that compiles ``method``'s run as its ``compile_for`` asks."""
    return _solve_jits[_compile_for(method)]


def _builtin_config(method: Method):
    """``(name, config)`` of a method the registry built from a built-in's config (its program is
    then decided by the two), else ``None``."""
    from jaxmorph.methods import registry

    if method.name not in registry.BUILTIN or method.config is None:
        return None
    build = registry._REGISTRY.get(method.name, (None, None))[1]
    if not getattr(build, "__module__", "").startswith("jaxmorph."):  # a name re-registered by the user
        return None
    try:
        same = registry._build(method.name, method.config) is method
    except Exception:  # a config the builder refuses: not one of the registry's methods
        return None
    return (method.name, method.config) if same else None


def _solve_seeds_call(method, n_steps, problem, keys, progress: bool):
    """``_solve_seeds_jit``, through the program store of :mod:`jaxmorph.cache` (when it is on,
    for a built-in method without progress reports), so that a later process skips its trace."""
    run = functools.partial(_solve_jit_for(method), method, n_steps, progress=progress)
    built = None if progress else _builtin_config(method)
    if built is None:
        return run(problem, keys)
    from jaxmorph import cache

    return cache.stored_call("solve_seeds", run, (built, n_steps), (problem, keys), method.compile_for)


def _score_greedy_impl(problem, actions):
    return jax.vmap(problem)(actions)


_score_greedy = runtime.jit_for(_score_greedy_impl)


def _add_greedy_rewards(method: Method, problem: Problem, out: dict, n_lead: int = 1) -> dict:
    """``out`` (runs with ``n_lead`` leading batch axes) with ``greedy_reward``: BEST's reward
    where GREEDY is BEST, else every run's GREEDY action scored in one program per problem
    structure and action shape, whatever the method (so it compiles once for all of them)."""
    if method.recommend is None:
        return {**out, "greedy_reward": out["best_reward"]}
    a = out["greedy_action"]
    lead = a.shape[:n_lead]
    r = _score_greedy(problem, a.reshape((-1,) + a.shape[n_lead:]))
    return {**out, "greedy_reward": r.reshape(lead + r.shape[1:])}


#: Seeds are integers in ``[0, MAX_SEED]``: a threefry key holds 64 bits, so every such seed has
#: its own key (``(seed >> 32, seed & 0xFFFFFFFF)``, what ``jax.random.PRNGKey`` gives with 64-bit
#: integers; for seeds below 2^32 also what it gives without them).
MAX_SEED = 2**64 - 1


def check_seeds(seeds, name: str = "seeds") -> tuple[int, ...]:
    """``seeds`` as a tuple of distinct Python ints in ``[0, MAX_SEED]``, or a ValueError/TypeError
    naming ``name`` and the offending value."""
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise TypeError(f"{name} must be a sequence of integers, got {seeds!r}")
    arr = np.asarray(seeds, dtype=object) if not isinstance(seeds, np.ndarray) else seeds
    if arr.ndim != 1 or arr.size < 1:
        raise ValueError(f"{name} must be a non-empty 1-D sequence of integers, got {seeds!r}")
    out = []
    for s in arr.tolist():
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)):
            raise TypeError(f"{name} must hold integers, got {s!r} ({type(s).__name__})")
        s = int(s)
        if not 0 <= s <= MAX_SEED:
            raise ValueError(f"{name} must lie in [0, 2**64 - 1] (the 64 bits of a PRNG key), got {s}")
        out.append(s)
    if len(set(out)) != len(out):
        dup = sorted({s for s in out if out.count(s) > 1})
        raise ValueError(f"{name} must be distinct (a repeated seed repeats its run), got {dup} more than once")
    return tuple(out)


def keys_from_seeds(seeds) -> jax.Array:
    """PRNG keys ``(S, 2)`` for distinct integer seeds in ``[0, MAX_SEED]`` (see :func:`check_seeds`)."""
    seeds = check_seeds(seeds)
    if jax.config.jax_default_prng_impl != "threefry2x32":
        if max(seeds) >= 2**32:
            raise ValueError(f"seeds must be below 2**32 with the {jax.config.jax_default_prng_impl!r} PRNG, got {max(seeds)}")
        return jax.vmap(jax.random.PRNGKey)(jnp.asarray(np.asarray(seeds, np.uint32)))
    return jnp.asarray(np.array([(s >> 32, s & 0xFFFFFFFF) for s in seeds], dtype=np.uint32))


def solve_seeds(
    method: Method, problem: Problem, keys: jax.Array, budget: int | None = None, devices=None,
    progress: bool = False, score_greedy: bool = True,
) -> Result:
    """All seeds (one per key) in one jit-compiled call; compiled once per method/structure/budget.

    Args:
      method, problem: what to run.
      keys: PRNG keys, one per seed.
      budget: evaluations per seed (default: the method's).
      devices: ``None`` (the default device), ``"all"`` (every device of the job: all local GPUs
        or CPU devices, or every host's devices after ``jax.distributed.initialize``), an int ``n``
        (the first ``n`` of ``jax.devices()``) or a sequence of devices. The seed axis is then
        sharded over a 1-D mesh of those devices (``shard_map``); seeds that do not divide the
        device count are padded with extra keys whose runs are dropped (a run depends only on its
        own key, so the real seeds' results are those of the single-device call).
      progress: report progress on stderr while the program runs: the evaluations done per seed
        out of the total and the best reward over the seeds, :data:`PROGRESS_REPORTS` times per
        run; a bar redrawn in place when stderr is a terminal, plain lines otherwise (with
        ``devices``, each device reports on its own seeds). A host callback compiled into the
        program only when ``True``; the results are the same either way.
      score_greedy: score each seed's GREEDY recommendation with ``problem`` (in a second,
        small program shared by every method on the problem). ``False`` leaves
        ``Result.greedy_reward`` NaN and compiles nothing more, for a caller that scores the
        GREEDY actions itself (the command line re-scores them in float64).
    """
    if not isinstance(progress, bool):
        raise TypeError(f"progress must be True or False, got {progress!r}")
    if not isinstance(score_greedy, bool):
        raise TypeError(f"score_greedy must be True or False, got {score_greedy!r}")
    keys = check_keys(keys)
    if not method.pools:
        check_single_task(problem, f"method {method.name!r}")
    devices = None if devices is None else resolve_devices(devices)
    n_steps = n_steps_for_budget(method, budget, n_seeds=int(np.shape(keys)[0]))
    n_evals = method.init_evals + n_steps * method.evals_per_step
    if devices is None:
        out = _solve_seeds_call(method, n_steps, problem, keys, progress)
    else:
        out = _solve_seeds_sharded(method, n_steps, problem, keys, devices, progress)
    if score_greedy:
        out = _add_greedy_rewards(method, problem, out)
    else:
        shape = np.shape(out["best_reward"]) if method.recommend is None else np.shape(out["greedy_action"])[:-1]
        out = {**out, "greedy_reward": np.full(shape, np.nan, jnp.result_type(float))}
    return Result(**out, n_evals=n_evals, method=method.name, problem=problem.name)


def optimize(
    method: str | Method,
    problem: Problem,
    seeds=(0,),
    budget: int | None = None,
    keys=None,
    devices=None,
    progress: bool = False,
    preset: str | None = None,
    **overrides: Any,
) -> Result:
    """Run ``method`` on ``problem`` for every seed in one jit-compiled call.

    Args:
      method: a name from :func:`~jaxmorph.methods.available` or a :class:`Method`.
      problem: a :class:`~jaxmorph.problem.Problem`.
      seeds: integer seeds (one run each); ignored when ``keys`` is given.
      budget: reward evaluations per seed (default: the method's paper budget). Never exceeded:
        the number of steps is the largest that fits.
      keys: PRNG keys of shape ``(S, 2)`` (or typed keys) instead of ``seeds``.
      devices: shard the seeds over devices: ``None`` (default device), ``"all"``, an int or a
        sequence of devices (see :func:`solve_seeds`; seed counts that do not divide the devices
        are padded, and the padding runs dropped).
      progress: report progress on stderr while it runs (see :func:`solve_seeds`).
      preset: start from a named preset of the method's config instead of its defaults
        (:mod:`jaxmorph.presets`: ``"paper"`` and ``"sb3"`` for SAC, DDPG and PPO).
      **overrides: config fields of the method (e.g. ``popsize=16`` for CMA-ES); they win over
        the preset's.

    Returns:
      A :class:`Result` with one row per seed.
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jaxmorph.Problem, got {type(problem).__name__}")
    if isinstance(method, Method):
        if overrides or preset is not None:
            given = sorted(overrides) + ([f"preset={preset!r}"] if preset is not None else [])
            raise TypeError(f"overrides {given} need a method name, not a Method object")
        m = method
    elif isinstance(method, str):
        m = registry.get_method(method, preset=preset, **overrides)
    else:
        raise TypeError(
            f"method must be a name or a Method, got {method!r}; accepted names: {', '.join(registry.available())}"
        )
    if keys is None:
        keys = keys_from_seeds(seeds)
    return solve_seeds(m, problem, keys, budget, devices=devices, progress=progress)


# --------------------------------------------------------------------------------------------
# Sweeps: one compiled call over values of numeric config fields and over seeds.
# --------------------------------------------------------------------------------------------


def numeric_fields(config_cls: type) -> tuple[str, ...]:
    """The fields of a config class (:mod:`jaxmorph._struct`) that are pytree leaves (the numeric
    hyperparameters a :func:`sweep` can vmap over); the others are static."""
    return tuple(f.name for f in dataclasses.fields(config_cls) if f.metadata.get("pytree_node", True))


def _sweep_impl(build, config, n_steps, problem, keys, values):
    return jax.vmap(lambda v: _solve_seeds(build(config.replace(**v)), n_steps, problem, keys))(values)


_sweep_jits = {kind: runtime.jit_for(_sweep_impl, kind, static_argnums=(0, 1, 2)) for kind in runtime.COMPILE_FOR}


def sweep(
    method: str, problem: Problem, seeds=(0,), budget: int | None = None, keys=None, overrides=None, **values
) -> Result:
    """Run method ``method`` for each of ``H`` values of some numeric config fields and every
    seed, in one jit-compiled call (a ``vmap`` over the values of the vmapped driver).

    Args:
      method: a name from :func:`~jaxmorph.methods.available`; its default config, with
        ``overrides``, gives every field not swept.
      problem: a :class:`~jaxmorph.problem.Problem`.
      seeds: integer seeds; ignored when ``keys`` is given.
      budget: evaluations per run (default: the method's).
      keys: PRNG keys ``(S, 2)`` instead of ``seeds``.
      overrides: a dict of config fields (static ones too, e.g. ``{"widths": (32, 32)}``) that
        every run shares, as in :func:`optimize`.
      **values: numeric config fields (:func:`numeric_fields`) -> sequences of one length ``H``;
        value ``h`` of every field together make run ``h``. Each value is validated first, as
        ``config.replace(field=value)``.

    Returns:
      A :class:`Result` whose arrays have leading axes ``(H, S)``: row ``h`` is the run of the
      config with the ``h``-th values (the same numbers as :func:`optimize` with those overrides,
      up to float32 rounding: a swept value is a float32 array, an override a Python float).
    """
    if not isinstance(method, str):
        raise TypeError(f"method must be a method name, got {method!r}; accepted: {', '.join(registry.available())}")
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jaxmorph.Problem, got {type(problem).__name__}")
    config_cls, build = registry.lookup(method)
    numeric = numeric_fields(config_cls)
    if not values:
        raise TypeError(f"sweep needs a numeric field of {method!r} to sweep; numeric: {', '.join(numeric) or 'none'}")
    fields = [f.name for f in dataclasses.fields(config_cls)]
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise TypeError(f"unknown field(s) {unknown} for method {method!r}; fields: {', '.join(fields)}")
    static = sorted(set(values) - set(numeric))
    if static:
        raise TypeError(
            f"cannot sweep {static} of {method!r}: static (non-numeric) fields change the program; "
            f"numeric fields: {', '.join(numeric) or 'none'}"
        )
    dtype = jnp.result_type(float)
    arrays = {k: np.asarray(v, dtype=float) for k, v in values.items()}
    shapes = {k: a.shape for k, a in arrays.items()}
    if any(len(sh) != 1 for sh in shapes.values()) or len({sh[0] for sh in shapes.values()}) != 1:
        raise ValueError(f"swept values must be 1-D sequences of one length, got shapes {shapes}")
    if overrides is None:
        overrides = {}
    if not isinstance(overrides, dict):
        raise TypeError(f"overrides must be a dict of config fields, got {overrides!r}")
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise TypeError(f"unknown override(s) {unknown} for method {method!r}; fields: {', '.join(fields)}")
    clash = sorted(set(overrides) & set(values))
    if clash:
        raise TypeError(f"fields {clash} are both swept and overridden; give each once")
    config = config_cls(**overrides)
    for k, a in arrays.items():  # every value validated eagerly; the errors name the field
        for x in a:
            config.replace(**{k: float(x)})
    m = build(config)
    keys = keys_from_seeds(seeds) if keys is None else keys
    n_runs = int(np.shape(keys)[0]) * next(iter(arrays.values())).shape[0]
    n_steps = n_steps_for_budget(m, budget, n_seeds=n_runs)
    traced = {k: jnp.asarray(a, dtype) for k, a in arrays.items()}
    sweep_jit = _sweep_jits[_compile_for(m)]
    out = _add_greedy_rewards(m, problem, sweep_jit(build, config, n_steps, problem, keys, traced), n_lead=2)
    n_evals = m.init_evals + n_steps * m.evals_per_step
    return Result(**out, n_evals=n_evals, method=m.name, problem=problem.name)


# --------------------------------------------------------------------------------------------
# Seeds sharded across devices and hosts.
# --------------------------------------------------------------------------------------------


def resolve_devices(devices) -> tuple:
    """The devices named by ``devices`` (see :func:`solve_seeds`), validated."""
    all_devices = jax.devices()
    if isinstance(devices, str):
        if devices != "all":
            raise ValueError(f"devices must be 'all', an int, or a sequence of devices, got {devices!r}")
        return tuple(all_devices)
    if isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        if not 1 <= int(devices) <= len(all_devices):
            raise ValueError(
                f"devices={int(devices)} but this job has {len(all_devices)} device(s) "
                f"({all_devices[0].platform}); on a CPU, set XLA_FLAGS=--xla_force_host_platform_device_count=N "
                "before importing jax for N CPU devices"
            )
        return tuple(all_devices[: int(devices)])
    try:
        devs = tuple(devices)
    except TypeError:
        raise TypeError(f"devices must be 'all', an int, or a sequence of devices, got {devices!r}") from None
    if not devs or not all(isinstance(d, jax.Device) for d in devs):
        raise TypeError(f"devices must be a non-empty sequence of jax devices, got {devices!r}")
    if len(set(devs)) != len(devs):
        raise ValueError(f"devices must not repeat a device, got {devices!r}")
    return devs


@functools.lru_cache(maxsize=64)
def _sharded_fn(method: Method, n_steps: int, devices: tuple, progress: bool):
    from jax.sharding import Mesh, PartitionSpec as P

    mesh = Mesh(np.asarray(devices, dtype=object), ("seeds",))
    # Each device runs the vmapped driver on its block of keys; the problem is replicated.
    fn = jax.shard_map(
        functools.partial(_solve_seeds, method, n_steps, progress=progress),
        mesh=mesh,
        in_specs=(P(), P("seeds")),
        out_specs=P("seeds"),
        check_vma=False,
    )
    return mesh, runtime.jit_for(fn, _compile_for(method))


def _solve_seeds_sharded(method, n_steps, problem, keys, devices, progress=False):
    from jax.sharding import NamedSharding, PartitionSpec as P

    mesh, fn = _sharded_fn(method, n_steps, devices, progress)
    keys = np.asarray(jax.random.key_data(keys) if jnp.issubdtype(keys.dtype, jax.dtypes.prng_key) else keys)
    n = keys.shape[0]
    pad = (-n) % len(devices)
    if pad:  # padding keys: runs that are computed and dropped
        extra = np.asarray(jax.vmap(jax.random.PRNGKey)(jnp.arange(pad) + 2**30))
        keys = np.concatenate([keys, extra.astype(keys.dtype)])
    sharded_keys = jax.device_put(keys, NamedSharding(mesh, P("seeds")))
    out = fn(problem, sharded_keys)
    if jax.process_count() > 1:  # every host gets every seed's result
        from jax.experimental import multihost_utils

        out = multihost_utils.process_allgather(out, tiled=True)
    return jax.tree_util.tree_map(lambda x: x[:n], out)

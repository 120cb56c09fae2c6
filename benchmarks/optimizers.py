"""Optimiser benchmark: evaluations and wall time to a small gap, ours and peers, on the same reward.

Run:  python benchmarks/optimizers.py [--seeds 5] [--tasks ellipse rectangle] [--quick] [--x64]
                                      [--budget N] [--methods cmaes pso ...] [--repeats 3] [--no-peers]

For each task (the paper's ellipse and rectangle, ``jaxmorph.problems.paper``) the optimum comes
from ``jaxmorph.ground_truth.optimum`` (dense grid + zoom, in the run's dtype) and every run is
scored by its best-so-far gap ``optimum - best reward so far`` after each evaluation.

Ours: every method of ``jaxmorph.available()`` except the RL agents (sac, ddpg, ppo; they have their
own benchmark), plus registered variants (gradient with Adam), at its paper budget (or
``--budget``), all seeds in one ``jaxmorph.optimize`` call. Reported: median and max evaluations
until the gap is <= 1e-4 and <= 1e-6 (``>B``: not within the budget B; the median counts misses as
infinite), the final BEST gap, and wall time. The first call (seeds 0..S-1) compiles and runs; the
repeats (seeds S..2S-1, ...) hit the compile cache and their best time is "run s"; "compile s" is
the difference. "to 1e-4 s" is ``run s x median evaluations to 1e-4 / budget`` (every step of a
method costs the same, so this is the time the one call would have needed to stop there).

Peers, on the same reward: ``problem(actions)`` through one jitted function, one batched call per
generation (all seeds' candidates together), so the reward costs exactly what ours costs.

* pycma (``cma``): ``CMAEvolutionStrategy`` from the centre, sigma0 = 0.4 (action units, = our
  0.2 x range), popsize 12, bounds [-1, 1] (pycma's BoundTransform), otherwise its defaults; the S
  seeds run in lockstep in Python, so "ms/gen" is the wall time of one generation of all S seeds.
* evosax ``CMA_ES``: popsize 12, mean at the centre, ``std_init`` = 0.4, otherwise its defaults;
  no bounds of its own, so each sample is clipped into the box to be evaluated and the unclipped
  sample is told (ranked) with that reward. Jitted: ``lax.scan`` over generations, ``vmap`` over
  seeds, like ours; timed after compilation.
* evosax ``PSO``: 30 particles, w = 0.72, c1 = c2 = 1.49 (the paper's, as ours), positions
  uniform in the box and velocities U[-0.05, 0.05] in physical units (as ours), the initial swarm
  evaluated and its personal bests seeded from it, every position clipped into the box before it
  is evaluated and told (as ours). Differences left in: evosax draws one r1, r2 per particle, ours
  one per particle and coordinate.

"ms/gen" is the wall time of a run / its generations (CMA-ES: budget / 12; PSO: the initial swarm
+ iterations), all S seeds in the one call for ours and evosax (and in lockstep for pycma). Against
evosax both sides are timed again, once compiled, in alternation (ours, evosax, ours, ...; the best
of each), so that both see the same machine load; the ours-table "run s" is timed on its own.
Ratios are ours / peer: below 1 means ours needs fewer evaluations or less time. Targets (issue
3): our CMA-ES needs no more evaluations (median) than pycma to reach each gap, and is at least as
fast per generation as evosax.

Timings on a shared CPU are noisy; rerun on a quiet machine for numbers to quote.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import math
import os
import sys
import time
import warnings
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common  # noqa: E402

import jaxmorph as jm  # noqa: E402
from jaxmorph.ground_truth import optimum, score  # noqa: E402
from jaxmorph.methods.core import keys_from_seeds, n_steps_for_budget  # noqa: E402

TASKS = ("ellipse", "rectangle")
RL_METHODS = ("sac", "ddpg", "ppo")
#: Registered methods benchmarked under more than one config: name -> [(label, overrides)].
VARIANTS = {"gradient": [("gradient", {}), ("gradient/adam", {"optimizer": "adam"})]}
TOLS = (1e-4, 1e-6)
QUICK_BUDGET = 360  # --quick caps every budget at this many evaluations
POPSIZE, SIGMA0 = 12, 0.4  # CMA-ES popsize and initial step size (action units) for every CMA-ES
PEERS = ("cma", "evosax")
INTERLEAVED = 4  # rounds per --repeats of the alternating ours-vs-evosax timing


@dataclasses.dataclass
class Run:
    """One method (ours or a peer) on one task, S seeds."""

    label: str
    budget: int  # evaluations per seed
    generations: int  # steps of the run (for time per generation); 0: not meaningful
    evals: dict  # tol -> (S,) evaluations to gap <= tol, inf where never reached
    final_gap: np.ndarray  # (S,) optimum - best reward at the end
    first_s: float  # the first (compiling) call
    run_s: float  # the best of the repeated calls
    call: Callable | None = dataclasses.field(default=None, repr=False)  # r -> one run, seeds r*S..

    def med(self, tol: float) -> float:
        return float(np.median(self.evals[tol]))

    def max(self, tol: float) -> float:
        return float(np.max(self.evals[tol]))

    def hits(self, tol: float) -> str:
        e = self.evals[tol]
        return f"{int(np.sum(np.isfinite(e)))}/{e.size}"

    @property
    def ms_per_gen(self) -> float:
        return 1e3 * self.run_s / self.generations if self.generations else math.nan


def _inf_misses(e) -> np.ndarray:
    e = np.asarray(e, np.float64)
    return np.where(e > 0, e, np.inf)


def evals_to_gap(curve: np.ndarray, opt: float, tol: float) -> np.ndarray:
    """As :meth:`jaxmorph.Result.evals_to_gap` (1-based; -1: never), for a peer's curve ``(S, n)``."""
    hit = (float(opt) - np.asarray(curve, np.float64)) <= tol
    return np.where(hit.any(axis=1), np.argmax(hit, axis=1) + 1, -1)


def final_gaps(prob, opt: float, best_actions) -> np.ndarray:
    """``opt - reward`` of each seed's best action, re-scored in float64 (``opt`` is the float64
    optimum): a float32 reward can sit a rounding error above it. Differences at float64 rounding
    level (at most 1e-12) are zero; a design that beats the ground truth by more stops the script."""
    gap = float(opt) - score(prob, np.asarray(best_actions))
    if np.any(gap < -1e-12):
        raise SystemExit(f"a design beats the ground truth by {-gap.min():.1e}: the ground truth is wrong")
    return np.maximum(gap, 0.0)


def best_of_evals(actions, rewards) -> np.ndarray:
    """Each seed's best action ``(S, dim)`` from all its evaluations ``(S, n, dim)``, ``(S, n)``."""
    r = np.where(np.isnan(rewards), -np.inf, np.asarray(rewards, np.float64))
    return np.asarray(actions)[np.arange(len(r)), np.argmax(r, axis=1)]


def run_from_curve(label, curve, opt, generations, first_s, run_s, call=None, *, prob, best_actions) -> Run:
    curve = np.asarray(curve, np.float64)
    return Run(
        label=label,
        budget=curve.shape[1],
        generations=generations,
        evals={t: _inf_misses(evals_to_gap(curve, opt, t)) for t in TOLS},
        final_gap=final_gaps(prob, opt, best_actions),
        first_s=first_s,
        run_s=run_s,
        call=call,
    )


# --------------------------------------------------------------------------------------------
# ours


def plan(name: str, overrides: dict, budget: int | None, quick: bool):
    """``(overrides, budget)`` for one of our methods, or ``None`` when it has no budget to run.

    The paper budget unless ``--budget``; ``--quick`` caps it. Grid search is resized to a full
    grid of at most that many points (a partial grid would be a different method), and BO's
    buffer to the budget.
    """
    method = jm.get_method(name, **overrides)
    target = method.default_budget if budget is None else budget
    if target is None:
        return None
    if quick:
        target = min(target, QUICK_BUDGET)
    if target == method.default_budget:
        return overrides, target
    overrides = dict(overrides)
    if name == "grid":
        side = math.isqrt(target)
        side -= 1 - side % 2  # odd, so the centre of the box is on the grid
        overrides["points"] = side * side
        target = side * side
    elif name == "bo":
        overrides["n_iter"] = target - method.init_evals
    return overrides, target


def run_ours(label, name, overrides, prob, opt, n_seeds, budget, repeats) -> Run:
    """Our method on ``prob``: seeds 0..S-1 (compiles), then ``repeats`` calls with other seeds."""

    def call(r):
        return jm.optimize(name, prob, seeds=np.arange(r * n_seeds, (r + 1) * n_seeds), budget=budget, **overrides)

    first, best, res = _common.first_and_best(call, repeats)
    method = jm.get_method(name, **overrides)
    generations = n_steps_for_budget(method, budget) + (1 if method.init_evals else 0)
    return Run(
        label=label,
        budget=res.n_evals,
        generations=generations,
        evals={t: _inf_misses(res.evals_to_gap(opt, t)) for t in TOLS},
        final_gap=final_gaps(prob, opt, res.best_action),
        first_s=first,
        run_s=best,
        call=call,
    )


# --------------------------------------------------------------------------------------------
# peers


def run_pycma(prob, opt, n_seeds, budget, repeats) -> Run:
    """pycma's CMA-ES, S seeds in lockstep, one jitted reward call per generation."""
    import cma

    dtype = np.dtype(jnp.result_type(float))
    gens = budget // POPSIZE
    f = jax.jit(lambda p, a: p(a))
    jax.block_until_ready(f(prob, jnp.zeros((n_seeds * POPSIZE, prob.dim), dtype)))  # compile

    def call(r):
        opts = {"popsize": POPSIZE, "bounds": [-1, 1], "verbose": -9}
        # pycma's seed 0 means "random": use seed + 1
        ess = [
            cma.CMAEvolutionStrategy(np.zeros(prob.dim), SIGMA0, dict(opts, seed=int(s) + 1))
            for s in range(r * n_seeds, (r + 1) * n_seeds)
        ]
        rewards = np.empty((n_seeds, gens * POPSIZE))
        actions = np.empty((n_seeds, gens * POPSIZE, prob.dim))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for g in range(gens):
                xs = [es.ask() for es in ess]
                a = jnp.asarray(np.asarray(xs, dtype).reshape(-1, prob.dim))
                rw = np.asarray(f(prob, a), np.float64).reshape(n_seeds, POPSIZE)
                for es, x, rr in zip(ess, xs, rw):
                    es.tell(x, list(-rr))  # pycma minimises
                rewards[:, g * POPSIZE : (g + 1) * POPSIZE] = rw
                actions[:, g * POPSIZE : (g + 1) * POPSIZE] = np.asarray(xs)
        return rewards, actions

    first, best, (rewards, actions) = _common.first_and_best(call, repeats)
    curve = np.maximum.accumulate(np.where(np.isnan(rewards), -np.inf, rewards), axis=1)
    return run_from_curve(f"pycma {_common.version('cma')} CMA-ES", curve, opt, gens, first, best,
                          prob=prob, best_actions=best_of_evals(actions, rewards))


def _evosax_tell(algo, key, x, fitness, state, params):
    """``tell`` across evosax >= 0.2 signatures (with or without ``key``; state or (state, metrics))."""
    if "key" in inspect.signature(algo.tell).parameters:
        out = algo.tell(key, x, fitness, state, params)
    else:
        out = algo.tell(x, fitness, state, params)
    return out[0] if isinstance(out, tuple) else out


def _time_jitted(fn, prob, n_seeds, repeats):
    def call(r):
        return fn(prob, keys_from_seeds(np.arange(r * n_seeds, (r + 1) * n_seeds)))

    first, best, (actions, rewards) = _common.first_and_best(call, repeats)
    rewards = np.asarray(rewards, np.float64)
    curve = np.maximum.accumulate(np.where(np.isnan(rewards), -np.inf, rewards), axis=1)
    return first, best, curve, call, best_of_evals(actions, rewards)


def run_evosax_cmaes(prob, opt, n_seeds, budget, repeats) -> Run:
    """evosax's CMA_ES, jitted: scan over generations, vmap over seeds (as ours)."""
    from evosax.algorithms import CMA_ES

    dim, dtype = prob.dim, jnp.result_type(float)
    gens = budget // POPSIZE
    es = CMA_ES(population_size=POPSIZE, solution=jnp.zeros((dim,), dtype))
    params = es.default_params.replace(std_init=jnp.asarray(SIGMA0, dtype))

    def one(problem, key):
        k_init, k_loop = jax.random.split(key)
        state = es.init(k_init, jnp.zeros((dim,), dtype), params)

        def body(state, k):
            k_ask, k_tell = jax.random.split(k)
            x, state = es.ask(k_ask, state, params)
            x = jnp.clip(x, -1.0, 1.0)
            r = problem(x)
            state = _evosax_tell(es, k_tell, x, -r, state, params)  # evosax minimises
            return state, (x, r)

        _, (x, r) = jax.lax.scan(body, state, jax.random.split(k_loop, gens))
        return x.reshape(-1, dim), r.reshape(-1)

    fn = jax.jit(lambda problem, keys: jax.vmap(lambda k: one(problem, k))(keys))
    first, best, curve, call, best_a = _time_jitted(fn, prob, n_seeds, repeats)
    return run_from_curve(f"evosax {_common.version('evosax')} CMA_ES", curve, opt, gens, first, best, call,
                          prob=prob, best_actions=best_a)


def run_evosax_pso(prob, opt, n_seeds, budget, repeats) -> Run:
    """evosax's PSO with the paper's settings (as ours), jitted like ours."""
    from evosax.algorithms import PSO

    cfg = jm.get_method("pso").config
    n_p, dim, dtype = cfg.n_particles, prob.dim, jnp.result_type(float)
    iters = (budget - n_p) // n_p
    pso = PSO(population_size=n_p, solution=jnp.zeros((dim,), dtype))
    params = pso.default_params.replace(inertia_coeff=cfg.inertia, cognitive_coeff=cfg.c1, social_coeff=cfg.c2)

    def one(problem, key):
        k_x, k_v, k_init, k_loop = jax.random.split(key, 4)
        x0 = jax.random.uniform(k_x, (n_p, dim), dtype, -1.0, 1.0)
        v_max = cfg.init_velocity / problem.space.units_per_action(dtype)
        v0 = jax.random.uniform(k_v, (n_p, dim), dtype, -1.0, 1.0) * v_max
        r0 = problem(x0)
        state = pso.init(k_init, x0, -r0, params)
        # the paper's initial velocities; personal bests = the initial swarm (0.3.x does this
        # already; some 0.2.x releases left them NaN until the first tell)
        state = state.replace(velocity=v0)
        if hasattr(state, "population_best"):
            state = state.replace(population_best=x0, fitness_best=jnp.where(jnp.isnan(r0), jnp.inf, -r0))

        def body(state, k):
            k_ask, k_tell = jax.random.split(k)
            x, state = pso.ask(k_ask, state, params)
            x = jnp.clip(x, -1.0, 1.0)
            r = problem(x)
            state = _evosax_tell(pso, k_tell, x, -r, state, params)
            return state, (x, r)

        _, (x, r) = jax.lax.scan(body, state, jax.random.split(k_loop, iters))
        return jnp.concatenate([x0, x.reshape(-1, dim)]), jnp.concatenate([r0, r.reshape(-1)])

    fn = jax.jit(lambda problem, keys: jax.vmap(lambda k: one(problem, k))(keys))
    first, best, curve, call, best_a = _time_jitted(fn, prob, n_seeds, repeats)
    return run_from_curve(f"evosax {_common.version('evosax')} PSO", curve, opt, iters + 1, first, best, call,
                          prob=prob, best_actions=best_a)


# --------------------------------------------------------------------------------------------
# report


def _evals_cols(run: Run) -> str:
    return " | ".join(
        f"{_common.fmt_count(run.med(t), run.budget):>6} {_common.fmt_count(run.max(t), run.budget):>6} {run.hits(t):>5}"
        for t in TOLS
    )


def print_ours(runs, n_seeds) -> None:
    tol_head = " | ".join(f"{'evals to gap<=' + format(t, '.0e'):^19}" for t in TOLS)
    sub = " | ".join(f"{'med':>6} {'max':>6} {'hits':>5}" for _ in TOLS)
    print(f"{'':<14} {'':>6} | {tol_head} | {'final gap (BEST)':^17} | wall time, {n_seeds} seeds in one call (s)")
    print(f"{'method':<14} {'budget':>6} | {sub} | {'med':>8} {'max':>8} | {'compile':>7} {'run':>7} {'to 1e-4':>7} {'to 1e-6':>7}")
    for run in runs:
        to = [run.run_s * run.med(t) / run.budget for t in TOLS]
        to_s = " ".join(f"{x:>7.3f}" if np.isfinite(x) else f"{'-':>7}" for x in to)
        print(
            f"{run.label:<14} {run.budget:>6} | {_evals_cols(run)} | "
            f"{_common.fmt_gap(np.median(run.final_gap)):>8} {_common.fmt_gap(np.max(run.final_gap)):>8} | "
            f"{run.first_s - run.run_s:>7.2f} {run.run_s:>7.3f} {to_s}"
        )


def print_peers(pairs, n_seeds) -> None:
    tol_head = " | ".join(f"{'evals to gap<=' + format(t, '.0e'):^19}" for t in TOLS)
    sub = " | ".join(f"{'med':>6} {'max':>6} {'hits':>5}" for _ in TOLS)
    ratio_head = "evals ours/peer " + " ".join(f"{t:.0e}" for t in TOLS)
    print(f"{'':<22} {'':<6} {'':>6} | {tol_head} | {'final gap':>9} | {'ms/gen, ' + str(n_seeds) + ' seeds':^22} | {ratio_head}")
    print(f"{'peer':<22} {'vs':<6} {'budget':>6} | {sub} | {'med':>9} | {'peer':>7} {'ours':>7} {'o/p':>6} |")
    for peer, ours in pairs:
        ev_ratio = "   ".join(f"{_common.fmt_ratio(ours.med(t), peer.med(t)):>5}" for t in TOLS)
        print(
            f"{peer.label:<22} {ours.label:<6} {peer.budget:>6} | {_evals_cols(peer)} | "
            f"{_common.fmt_gap(np.median(peer.final_gap)):>9} | "
            f"{peer.ms_per_gen:>7.3f} {ours.ms_per_gen:>7.3f} {_common.fmt_ratio(ours.ms_per_gen, peer.ms_per_gen):>6} | "
            f"{ev_ratio}"
        )


def print_targets(task, pairs) -> None:
    for peer, ours in pairs:
        if ours.label != "cmaes":
            continue
        if peer.label.startswith("pycma"):
            parts = []
            for t in TOLS:
                o, p = ours.med(t), peer.med(t)
                ok = "yes" if o <= p else "NO"
                parts.append(f"{t:.0e} {ok} ({_common.fmt_count(o, ours.budget)} vs {_common.fmt_count(p, peer.budget)})")
            print(f"  target [{task}] our cmaes median evaluations <= {peer.label}: " + "; ".join(parts))
        else:
            ok = "yes" if ours.ms_per_gen <= peer.ms_per_gen else "NO"
            print(
                f"  target [{task}] our cmaes at least as fast per generation as {peer.label}: {ok} "
                f"({ours.ms_per_gen:.3f} vs {peer.ms_per_gen:.3f} ms)"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds per run (default 5)")
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    ap.add_argument("--quick", action="store_true", help=f"cap every budget at {QUICK_BUDGET} and time once")
    ap.add_argument("--x64", action="store_true", help="everything in float64 (default float32)")
    ap.add_argument("--budget", type=int, default=None, help="evaluations per seed for every method (default: paper's)")
    ap.add_argument("--methods", nargs="+", default=None, help="our methods to run (default: all but RL)")
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats after the first call (default 3; --quick 1)")
    ap.add_argument("--no-peers", action="store_true", help="skip pycma and evosax")
    args = ap.parse_args()
    if args.seeds < 1:
        ap.error(f"--seeds must be >= 1, got {args.seeds}")
    if args.budget is not None and args.budget < 1:
        ap.error(f"--budget must be >= 1, got {args.budget}")
    if args.x64:
        jax.config.update("jax_enable_x64", True)
    repeats = args.repeats if args.repeats is not None else (1 if args.quick else 3)

    names = [m for m in jm.available() if m not in RL_METHODS]
    if args.methods:
        unknown = sorted(set(args.methods) - set(jm.available()))
        if unknown:
            ap.error(f"unknown method(s) {unknown}; available: {', '.join(jm.available())}")
        names = [m for m in names if m in args.methods] + [m for m in args.methods if m in RL_METHODS]
    peers = [] if args.no_peers else [p for p in PEERS if _common.version(p)]
    missing = [] if args.no_peers else [p for p in PEERS if not _common.version(p)]

    print(_common.header(PEERS))
    if missing:
        print(f"(skipping peers not installed: {', '.join(missing)}; pip install 'jaxmorph[peers]')")
    mode = "quick" if args.quick else ("budget " + str(args.budget) if args.budget else "paper budgets")
    print(f"{args.seeds} seeds per run, {mode}, {repeats} timed repeat(s); gaps vs jaxmorph.ground_truth.optimum")
    t_total = time.perf_counter()

    for task in args.tasks:
        prob = jm.problems.paper(task)
        t0 = time.perf_counter()
        gt = optimum(prob, x64=True)  # float64 always: every final gap is re-scored in float64
        opt = gt.reward
        print(
            f"\n== {task}: optimum reward {opt:.7f} at L1={gt.design[0]:.5f} L2={gt.design[1]:.5f} "
            f"(ground truth, {gt.n_evals} evaluations, {time.perf_counter() - t0:.1f} s)"
        )
        ours = {}
        for name in names:
            for label, ov in VARIANTS.get(name, [(name, {})]):
                p = plan(name, ov, args.budget, args.quick)
                if p is None:
                    print(f"{label:<14} skipped: no default budget (pass --budget)")
                    continue
                ours[label] = run_ours(label, name, p[0], prob, opt, args.seeds, p[1], repeats)
        print_ours(list(ours.values()), args.seeds)

        if not peers:
            continue
        # the peers' reference runs of ours, if not run above (--methods)
        for name in ("cmaes", "pso"):
            if name not in ours:
                ov, b = plan(name, {}, args.budget, args.quick)
                ours[name] = run_ours(name, name, ov, prob, opt, args.seeds, b, repeats)
        pairs = []
        if "evosax" in peers:
            for run_peer, name in ((run_evosax_cmaes, "cmaes"), (run_evosax_pso, "pso")):
                peer = run_peer(prob, opt, args.seeds, ours[name].budget, repeats)
                # head to head: both compiled, timed in alternation (same load), best of each; the
                # pycma row below reuses this timing of ours
                t_ours, t_peer = _common.interleaved_best([ours[name].call, peer.call], INTERLEAVED * repeats)
                ours[name] = dataclasses.replace(ours[name], run_s=t_ours)
                pairs.append((dataclasses.replace(peer, run_s=t_peer), ours[name]))
        if "cma" in peers:
            pairs.insert(0, (run_pycma(prob, opt, args.seeds, ours["cmaes"].budget, repeats), ours["cmaes"]))
        print(f"-- peers on {task} (same jitted reward, one batched call per generation)")
        print_peers(pairs, args.seeds)
        print_targets(task, pairs)

    print(f"\ntotal {time.perf_counter() - t_total:.0f} s")


if __name__ == "__main__":
    main()

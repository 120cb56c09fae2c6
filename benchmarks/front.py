"""Pareto fronts on the paper's ellipse: jaxmorph's NSGA-II (10 seeds in one call) against pymoo's.

Run:  python benchmarks/front.py [--seeds 10] [--budget 2000] [--quick] [--figure docs/figures/front_ellipse.png]
      python benchmarks/front.py --circle-accuracy

``--circle-accuracy`` prints instead how far each front method's points fall short of the centred
circle's closed-form front ``(R/2) sqrt(S^2 - R^2)`` (R = 0.3, N = 16; seeds 0 and 1; relative to
the front's largest manipulability) for NSGA-II (with its polish, the default, and without it at
several budgets and populations), for the
Chebyshev batches, and for pymoo's NSGA-II at two budgets.

Two objectives of the paper's ellipse (N = 720) over its 2R box: dexterity ``w_bar - D_unr``
(mean manipulability, less the paper's penalty for unreachable samples), to maximise, and the total
length ``L1 + L2``, to minimise. Both NSGA-IIs use 40 individuals and the same budget of
evaluations per seed and the same operators (SBX eta 20, polynomial mutation eta 20); ours without
its final polish (``polish=0``) for the comparison, and with it (the default) beside; pymoo's
evaluates our jitted objectives (float32, batched per generation), so the comparison is of the
optimisers' loops, not of the reward. Our fronts are re-scored in float64, pymoo's kept as our
float32 objective scored them (a difference of float32 rounding); each front's exact hypervolume is
taken against one reference point. Printed: the median hypervolume over the seeds
and the wall times (ours: one compiled call for all seeds, the fastest of 5, compile shown apart;
pymoo: its seeds one after another), how long pymoo takes to reach our median hypervolume, if it
does, and the time each side takes to reach pymoo's median hypervolume at the budget (ours: the
smallest budget whose call reaches it, compiled before it is timed: found in tenths of the full
budget, then one generation of 40 evaluations at a time below it, as pymoo's side is timed to the
generation).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import header  # noqa: E402

import jaxmorph as jm  # noqa: E402
from jaxmorph import pareto  # noqa: E402
from jaxmorph.methods import front as fr  # noqa: E402

REFERENCE = (0.0, 1.3)  # dexterity 0, total length 1.3 m (past the box's 1.2 m)


def problem():
    return jm.problems.paper("ellipse", objectives=[("dexterity", "max", {"w_bar": 1.0, "unreach_penalty": -1.0}),
                                                    ("length", "min", {"r_max": 1.0})])


def timed_front(prob, seeds: int, budget: int, repeats: int = 5, **kw):
    """Our compiled call's result and its fastest wall time over ``repeats`` calls (a call of
    tens of milliseconds varies by as much from one call to the next)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fr.optimize_front("nsga2", prob, seeds=tuple(range(seeds)), budget=budget, reference=REFERENCE, **kw)
        times.append(time.perf_counter() - t0)
    return res, min(times)


def pymoo_problem(prob):
    """``prob``'s objectives as a pymoo problem (minimised), evaluated by our jitted objectives."""
    from pymoo.core.problem import Problem as PymooProblem

    signs = np.asarray(prob.objective_signs)
    objective = jax.jit(prob.objective_values)

    class Objectives(PymooProblem):
        def __init__(self):
            super().__init__(n_var=prob.dim, n_obj=len(signs), xl=-1.0, xu=1.0)

        def _evaluate(self, x, out, *a, **k):
            out["F"] = -np.asarray(objective(jnp.asarray(x, jnp.float32)), np.float64) * signs

    return Objectives


def accuracy(objectives, r: float) -> tuple[float, float, float, int]:
    """Max and median shortfall of front points ``(w_bar, S)`` below ``(r/2) sqrt(S^2 - r^2)`` at
    ``S > r``, relative to the front's largest manipulability; the largest distance of a point to
    that curve (manipulability in units of the curve's largest, length in units of its span, ``S``
    in ``[r, 1.2]``; on a grid of 1e-6 m); and the number of points with ``S > r``."""
    s, w = objectives[:, 1], objectives[:, 0]
    true = (r / 2) * np.sqrt(np.maximum(s**2 - r**2, 0))
    rel = np.abs(w - true)[s > r] / true.max()
    top, span = (r / 2) * np.sqrt(1.2**2 - r**2), 1.2 - r
    dist = []
    for si, wi in zip(s[s > r], w[s > r]):
        grid = np.linspace(max(r, si - 0.02), si + 0.02, 40001)
        curve = (r / 2) * np.sqrt(np.maximum(grid**2 - r**2, 0))
        dist.append(np.hypot((wi - curve) / top, (si - grid) / span).min())
    return float(rel.max()), float(np.median(rel)), float(max(dist)), int(rel.size)


def shortfall(objectives, r: float) -> str:
    """:func:`accuracy`, printed."""
    worst, median, dist, n = accuracy(objectives, r)
    return f"{worst:.1e} / {median:.1e}, distance {dist:.1e} ({n} points)"


def circle_accuracy() -> None:
    """How far the front methods' points lie below the circle's closed-form front."""
    r = 0.3
    prob = jm.Problem(jm.Circle(r), jm.ArmSpace(), kind="raw", n_points=16,
                      objectives=[("w_bar", "max"), ("r_max", "min")], name="circle")
    print("shortfall below (R/2) sqrt(S^2 - R^2) at each point's total length S > R, relative to the front's "
          "largest manipulability, max / median of each seed (seeds 0 and 1), and each seed's largest distance "
          "to the curve (in units of its largest manipulability and of its span of lengths)")
    plain = dict(polish=0)
    runs = [("nsga2", 2000, {}), ("nsga2", 2000, plain), ("nsga2", 20000, plain), ("nsga2", 100000, plain),
            ("nsga2", 20000, dict(pop_size=100, polish=0)), ("nsga2", 40000, dict(pop_size=200, polish=0)),
            ("chebyshev", 2000, dict(n_weights=8)),
            ("chebyshev", 2000, dict(inner="gradient"))]
    for method, budget, kw in runs:
        res = fr.optimize_front(method, prob, seeds=(0, 1), budget=budget, **kw)
        label = f"{method} {budget} {kw or ''}"
        print(f"  {label:<44} " + "   ".join(shortfall(f.objectives, r) for f in res.fronts), flush=True)
    res = fr.optimize_front("nsga2", prob, seeds=tuple(range(10)), budget=2000)
    worst = max(res.fronts, key=lambda f: accuracy(f.objectives, r)[0])
    dist = max(accuracy(f.objectives, r)[2] for f in res.fronts)
    print(f"  {'nsga2 2000 (default), seeds 0-9':<44} worst seed {shortfall(worst.objectives, r)}; "
          f"largest distance over the seeds {dist:.1e}", flush=True)
    # pymoo's NSGA-II (pop 40) on the same jitted objectives, for two of the budgets
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    signs = np.asarray(prob.objective_signs)
    circle = pymoo_problem(prob)
    for budget in (2000, 20000):
        cells = [shortfall(-minimize(circle(), NSGA2(pop_size=40), ("n_gen", budget // 40), seed=seed,
                                     verbose=False).F * signs, r) for seed in (0, 1)]
        print(f"  {'pymoo NSGA2 ' + str(budget):<44} " + "   ".join(cells), flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--budget", type=int, default=2000)
    ap.add_argument("--quick", action="store_true", help="3 seeds, budget 1200")
    ap.add_argument("--figure", default=None, help="write the first seed's front here (PNG)")
    ap.add_argument("--circle-accuracy", action="store_true", help="the methods' distance to the circle's front")
    args = ap.parse_args(argv)
    if args.circle_accuracy:
        print(header())
        circle_accuracy()
        return
    seeds, budget = (3, 1200) if args.quick else (args.seeds, args.budget)
    print(header())
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize
    import pymoo

    prob = problem()
    signs = np.asarray(prob.objective_signs)
    print(f"pymoo {pymoo.__version__}; {seeds} seeds x {budget} evaluations; reference point {REFERENCE}")
    # like for like with pymoo: plain NSGA-II (polish=0); then the default, NSGA-II and its polish
    t0 = time.perf_counter()
    fr.optimize_front("nsga2", prob, seeds=tuple(range(seeds)), budget=budget, reference=REFERENCE, polish=0)
    t_first = time.perf_counter() - t0
    res, t_ours = timed_front(prob, seeds, budget, polish=0)
    ours_hv = res.hypervolumes
    t0 = time.perf_counter()
    fr.optimize_front("nsga2", prob, seeds=tuple(range(seeds)), budget=budget, reference=REFERENCE)
    t_first_pol = time.perf_counter() - t0
    res_pol, t_pol = timed_front(prob, seeds, budget)
    pol_hv = res_pol.hypervolumes

    Ellipse = pymoo_problem(prob)
    Ellipse()._evaluate(np.zeros((40, 3)), {})  # compile our objective before timing pymoo
    gens = budget // 40
    peer_f, peer_t, reach_t, peer_hist = [], [], [], []
    target = float(np.median(ours_hv))
    for s in range(seeds):
        history = []

        def callback(algorithm, history=history, t_start=[None]):
            if t_start[0] is None:
                t_start[0] = time.perf_counter()
            history.append((time.perf_counter(), -algorithm.opt.get("F") * signs))

        t0 = time.perf_counter()
        out = minimize(Ellipse(), NSGA2(pop_size=40), ("n_gen", gens), seed=s, verbose=False, callback=callback)
        peer_t.append(time.perf_counter() - t0)
        peer_f.append(-np.asarray(out.F, np.float64) * signs)
        peer_hist.append([(t - t0, pareto.hypervolume(f_gen, signs, REFERENCE)) for t, f_gen in history])
        for t, hv in peer_hist[-1]:  # the first generation whose front reaches our median hypervolume
            if hv >= target:
                reach_t.append(t)
                break
    peer_hv = []
    for f in peer_f:  # pymoo's final fronts, as our float32 objective scored them
        keep = pareto.nondominated(f, signs)
        peer_hv.append(pareto.hypervolume(f[keep], signs, REFERENCE))
    peer_hv = np.asarray(peer_hv)
    print(f"\n{'':<28} {'median HV':>10} {'min HV':>10} {'max HV':>10} {'wall [s]':>10}")
    print(f"{'jaxmorph nsga2, polish=0':<28} {np.median(ours_hv):10.6f} {ours_hv.min():10.6f} {ours_hv.max():10.6f} "
          f"{t_ours:10.3f}   (one call; the first incl. compile {t_first:.2f} s)")
    print(f"{'jaxmorph nsga2 (default)':<28} {np.median(pol_hv):10.6f} {pol_hv.min():10.6f} {pol_hv.max():10.6f} "
          f"{t_pol:10.3f}   (one call; the first incl. compile {t_first_pol:.2f} s; polish={fr.NSGA2Config().polish})")
    print(f"{'pymoo NSGA2 (seed by seed)':<28} {np.median(peer_hv):10.6f} {peer_hv.min():10.6f} {peer_hv.max():10.6f} "
          f"{sum(peer_t):10.3f}")
    print(f"pymoo's wall time / ours (same budget, {seeds} seeds): {sum(peer_t) / t_ours:.1f}x")
    if len(reach_t) == seeds:
        print(f"pymoo reached our median hypervolume {target:.6f} in {sum(reach_t):.3f} s over the seeds "
              f"({sum(reach_t) / t_ours:.1f}x ours)")
    else:
        print(f"pymoo reached our median hypervolume {target:.6f} in {len(reach_t)} of {seeds} seeds within the budget")
    print(f"median hypervolume, ours - pymoo's: {np.median(ours_hv) - np.median(peer_hv):+.2e}")
    # Time to the same hypervolume, both sides measured: the level is pymoo's median at the budget.
    # pymoo: per seed, the time of its first generation whose front reaches it (its whole run where
    # none does), summed over the seeds. Ours: the call (compiled beforehand) with the smallest
    # budget of a ladder whose median hypervolume over the seeds reaches it.
    level = float(np.median(peer_hv))
    peer_reach = sum(next((t for t, hv in h if hv >= level), t_run) for h, t_run in zip(peer_hist, peer_t))

    def reaches(b):  # our call at budget b (compiled first): its wall time, if it reaches the level
        fr.optimize_front("nsga2", prob, seeds=tuple(range(seeds)), budget=b, reference=REFERENCE, polish=0)
        r, t_b = timed_front(prob, seeds, b, polish=0)
        return t_b if np.median(r.hypervolumes) >= level else None

    ours_reach = None
    for b in [budget * i // 10 for i in range(1, 11)]:
        if b >= 80 and (t_b := reaches(b)) is not None:
            ours_reach = (b, t_b)
            break
    # then down one generation (40 evaluations) at a time while it still reaches it: pymoo's side
    # is timed to the generation, ours likewise (a run of fewer generations is the start of a
    # longer one: the generations' keys are split from the seed's key independently of their count)
    while ours_reach is not None and ours_reach[0] - 40 >= 80 and (t_b := reaches(ours_reach[0] - 40)) is not None:
        ours_reach = (ours_reach[0] - 40, t_b)
    if ours_reach is None:
        print(f"time to pymoo's median hypervolume {level:.6f}: ours does not reach it within the budget")
    else:
        print(f"time to pymoo's median hypervolume {level:.6f} (its median at the budget), {seeds} seeds: "
              f"pymoo {peer_reach:.3f} s, ours {ours_reach[1]:.4f} s (budget {ours_reach[0]}): "
              f"{peer_reach / ours_reach[1]:.1f}x")
    if args.figure:
        pareto.plot_front(res_pol.fronts[0], prob, path=args.figure)
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()

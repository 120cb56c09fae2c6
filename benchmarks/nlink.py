"""n-link planar arms: reward throughput against n, and CMA-ES / SAC on 3-link arms.

Run:  python benchmarks/nlink.py [--batch 256] [--ns 2 3 4 5 6 7 8] [--seeds 5] [--skip-methods]

1. Reward evaluations per second of the n-link r_hyb (paper ellipse, N = 720, DLS IK with the
   default :class:`jaxmorph.arms.IKConfig`) for n = 2..8, on a batch of random designs; compile time
   is shown separately (first call minus the best cached call). The closed-form 2R reward on the
   same batch is the reference row.
2. CMA-ES (paper budget, 720 evaluations) and SAC (5,000 episodes) on the 3-link ellipse
   (a = 0.40, b = 0.25) and rectangle (w = 0.70, h = 0.40), several seeds in one jit call each.
   There is no dense-grid ground truth in 3-D; the reference is the best 3-link reward found by any
   run, including a long CMA-ES run (5,000 evaluations). The best 3-link design is compared with the
   2-link optimum (``jaxmorph.ground_truth.optimum`` of the paper problem), and re-scored with an IK
   solve 5x longer to show that its reward is not an artefact of the IK's iteration budget.
3. Why an n-link cell has no radius fast path: on a rotation-invariant 3-link problem (base at the
   origin, free joints, no obstacles: the paper ellipse, N = 72), the cell pipeline solves every
   sample in path order and :class:`jaxmorph.arms.NLinkSpace` the symmetry-compressed radii; the
   IK resolves the arm's redundancy by warm-starting from the previous sample, so the two reach
   other postures, and their ``w_bar`` differ far beyond float32 rounding (coverage agrees).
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
from _common import first_and_best, header  # noqa: E402

import jaxmorph as jm  # noqa: E402
from jaxmorph import arms  # noqa: E402
from jaxmorph.ground_truth import optimum  # noqa: E402

LONG_IK = arms.IKConfig(iters=40, first_iters=200, polish=8)


def load() -> str:
    try:
        return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "load average n/a"


def throughput(ns, batch, repeats):
    print(f"\n## Reward throughput (ellipse, N = 720, r_hyb, batch {batch}, float32)\n")
    print("| arm | evals/s | compile [s] | per design [ms] |")
    print("|---|---|---|---|")
    rng = np.random.default_rng(0)
    rows = [("2R closed form", jm.problems.paper("ellipse"), 3)] + [
        (f"n = {n} (DLS IK)", arms.problem("ellipse", n=n), n) for n in ns
    ]
    for label, prob, dim in rows:
        f = jax.jit(lambda a, p=prob: p(a))
        acts = [jnp.asarray(rng.uniform(-1, 1, (batch, dim)), jnp.float32) for _ in range(repeats + 1)]
        first, best, _ = first_and_best(lambda i: f(acts[i]), repeats)
        print(f"| {label} | {batch / best:.3g} | {first - best:.1f} | {1e3 * best / batch:.3f} |", flush=True)
    print(f"\n({load()})")


def methods(names, n_seeds):
    seeds = tuple(range(n_seeds))
    print(f"\n## 3-link arms: CMA-ES and SAC ({n_seeds} seeds, BEST = best design evaluated)\n")
    for name in names:
        gt = optimum(jm.problems.paper(name))
        prob = arms.problem(name, n=3)
        runs = {}
        for label, method, kw in (
            ("CMA-ES (720 evals)", "cmaes", {}),
            ("SAC (5,000 episodes, the paper's settings)", "sac", {"preset": "paper"}),
            ("CMA-ES long (5,000 evals, reference)", "cmaes", {"budget": 5000}),
        ):
            t0 = time.perf_counter()
            res = jm.optimize(method, prob, seeds=seeds, **kw)
            jax.block_until_ready(res.best_reward)
            runs[label] = (res, time.perf_counter() - t0)
        ref = max(float(np.max(r.best_reward)) for r, _ in runs.values())
        print(f"### {name} ({prob.n_points} samples)\n")
        print("| run | wall [s] | BEST reward, median (min..max) | gap to the 3-link reference, median (max) | GREEDY median |")
        print("|---|---|---|---|---|")
        for label, (res, wall) in runs.items():
            b = np.asarray(res.best_reward)
            gap = ref - b
            print(
                f"| {label} | {wall:.1f} | {np.median(b):.6f} ({b.min():.6f}..{b.max():.6f}) | "
                f"{np.median(gap):.1e} ({gap.max():.1e}) | {np.median(np.asarray(res.greedy_reward)):.6f} |"
            )
        best_res = max(runs.values(), key=lambda rw: float(np.max(rw[0].best_reward)))[0]
        i = int(np.argmax(best_res.best_reward))
        design = np.asarray(best_res.best_design[i])
        t = prob.terms(jnp.asarray(best_res.best_action[i]))
        long_prob = arms.problem(name, n=3, ik=LONG_IK)
        r_long = float(long_prob(jnp.asarray(best_res.best_action[i])))
        print(
            f"\nbest 3-link design L = ({', '.join(f'{x:.4f}' for x in design)}) m, reward {ref:.6f} "
            f"(coverage {float(t.coverage):.4f}, wn_bar {float(t.wn_bar):.4f}, band {float(t.band_penalty):.2e}, "
            f"sum L {design.sum():.4f}); with the 5x longer IK: {r_long:.6f}"
        )
        print(
            f"2-link optimum (ground truth, float32 grid + zoom): L = ({gt.design[0]:.4f}, {gt.design[1]:.4f}) m, "
            f"reward {gt.reward:.6f}; 3-link minus 2-link: {ref - gt.reward:+.4f}\n",
            flush=True,
        )
    print(f"({load()})")


def pipelines(n_designs: int = 64) -> None:
    """Section 3: the cell's every-sample solve against the compressed radii, 3 links."""
    task = jm.Ellipse(0.40, 0.25)
    free = ((0.05, 0.60),) * 3
    cell = jm.Problem(task, jm.ArmSpace(lengths=free), n_points=72)
    compressed = jm.Problem(task, jm.NLinkSpace(3), n_points=72)
    a = jnp.asarray(np.random.default_rng(0).uniform(-0.8, 0.8, (n_designs, 3)), jnp.float32)
    same = np.array_equal(np.asarray(jax.jit(cell.design)(a))[:, :3], np.asarray(jax.jit(compressed.design)(a)))
    tc, tn = jax.jit(cell.terms)(a), jax.jit(compressed.terms)(a)
    print(f"\n3-link ellipse, {n_designs} random designs (the same lengths in both: {same}), N = 72: "
          "every sample solved in path order (cell) against the compressed radii (NLinkSpace)")
    for f in ("coverage", "w_bar"):
        x, y = np.asarray(getattr(tc, f)), np.asarray(getattr(tn, f))
        rel = np.abs(x - y) / np.maximum(np.abs(y), 1e-9)
        print(f"  {f:<9} relative difference: max {rel.max():.2e}, median {np.median(rel):.2e}, "
              f"{int((rel > 1e-5).sum())} of {n_designs} above 1e-5")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--ns", type=int, nargs="+", default=[2, 3, 4, 5, 6, 7, 8])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--tasks", nargs="+", default=["ellipse", "rectangle"])
    ap.add_argument("--skip-methods", action="store_true")
    ap.add_argument("--skip-throughput", action="store_true")
    args = ap.parse_args()
    print(header())
    print(f"jax {jax.__version__}, devices {jax.devices()}; {load()}")
    if not args.skip_throughput:
        throughput(args.ns, args.batch, args.repeats)
    if not args.skip_methods:
        methods(args.tasks, args.seeds)
    pipelines()


if __name__ == "__main__":
    main()

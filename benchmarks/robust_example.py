"""The worked example of docs/robust.md: the paper's ellipse when the links are not exact.

Run:  python benchmarks/robust_example.py [--sigmas-mm 1 10 20] [--figures docs/figures]

1. The nominal optimum of the paper's ellipse (``jaxmorph.ground_truth.optimum``, float64) and its
   reach margins against the ellipse's band [0.25, 0.40] m.
2. For each tolerance sigma (the same on both links): the nominal optimum's nominal, expected and
   CVaR(10%) r_hyb and its yield, by 4096 built arms (seed 1).
3. The robust design: the dense-grid optimum of the CVaR(10%) of r_hyb over 64 built arms (common
   random numbers, seed 0), scored like the nominal one on the independent 4096-arm sample.
4. ``robust_yield.png``: the yield of both designs against sigma.

The numbers printed are the ones quoted in docs/robust.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import header  # noqa: E402

import jaxmorph as jm  # noqa: E402
from jaxmorph import ground_truth  # noqa: E402
from jaxmorph.robust import RobustProblem, Tolerances, robust_terms, sensitivity  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SEARCH = dict(x64=True, resolution=101, n_starts=2, tol=1e-6)  # the robust design's grid search


def score(prob, design, sigma):
    rp = RobustProblem(prob, Tolerances(lengths=sigma), statistic="cvar", alpha=0.1, n_samples=4096, seed=1)
    return robust_terms(design, rp, of="design")


def line(label, design, out):
    return (f"  {label:<8} L = ({design[0]:.5f}, {design[1]:.5f})  nominal {out['nominal']:.5f}  "
            f"mean {out['mean']:.5f} +- {out['mean_se']:.1e}  CVaR10 {out['cvar']:.5f} +- {out['cvar_se']:.1e}  "
            f"yield {out['yield']:.4f} +- {out['yield_se']:.4f}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigmas-mm", type=float, nargs="+", default=[1.0, 10.0, 20.0],
                    help="length tolerances (standard deviations, mm) to design for")
    ap.add_argument("--figures", default=str(ROOT / "docs" / "figures"), help="folder of robust_yield.png")
    args = ap.parse_args(argv)
    print(header())
    t0 = time.perf_counter()
    prob = jm.problems.paper("ellipse")
    gt = ground_truth.optimum(prob, x64=True)
    nom = np.asarray(gt.design, np.float64)
    r_min, r_max = abs(nom[0] - nom[1]), nom[0] + nom[1]
    print(f"nominal optimum L = ({nom[0]:.5f}, {nom[1]:.5f}), r_hyb {gt.reward:.5f}; annulus [{r_min:.5f}, "
          f"{r_max:.5f}] against the band [0.25, 0.40]: inner margin {0.25 - r_min:.5f} m, outer {r_max - 0.40:.5f} m")
    sens = sensitivity(nom, prob)["reward"]
    print(f"d r_hyb / dL = ({sens['L1']:.2e}, {sens['L2']:.2e}) per m: a smooth optimum, so the expected loss is "
          "second order in sigma")
    sweep = np.array(sorted(set([0.5, 1, 2, 5, 10, 15, 20, 25, 30, 40] + list(args.sigmas_mm)))) * 1e-3
    rows = {}
    for s_mm in args.sigmas_mm:
        sigma = s_mm * 1e-3
        t = time.perf_counter()
        rp = RobustProblem(prob, Tolerances(lengths=sigma), statistic="cvar", alpha=0.1, n_samples=64, seed=0)
        rob = np.asarray(ground_truth.optimum(rp, **SEARCH).design, np.float64)
        rob = prob.space.canonical(rob)
        print(f"sigma = {s_mm:g} mm (both links; robust search {time.perf_counter() - t:.1f} s):")
        print(line("nominal", nom, score(prob, nom, sigma)))
        print(line("robust", rob, score(prob, rob, sigma)))
        rows[s_mm] = rob
    if args.figures:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.6))
        ax.plot(sweep * 1e3, [score(prob, nom, s)["yield"] for s in sweep], "o-", label="nominal optimum")
        for s_mm, rob in rows.items():
            ax.plot(sweep * 1e3, [score(prob, rob, s)["yield"] for s in sweep], ".--",
                    label=f"CVaR design for {s_mm:g} mm")
        ax.set_xlabel("length tolerance sigma [mm] (both links)")
        ax.set_ylabel("yield (coverage stays 1)")
        ax.set_title("paper ellipse: yield of built arms (4096 per point)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        out = Path(args.figures)
        out.mkdir(parents=True, exist_ok=True)
        fig.savefig(out / "robust_yield.png", dpi=110)
        print(f"wrote {out / 'robust_yield.png'}")
    print(f"total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()

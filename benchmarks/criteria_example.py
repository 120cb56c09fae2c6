"""The worked example of docs/criteria.md: one ellipse, three criteria, three designs.

Run:  python benchmarks/criteria_example.py [--figures docs/figures] [--quick]

The paper's ellipse (a = 0.40 m, b = 0.25 m, N = 720) is optimised three ways over (L1, L2):

1. mean manipulability: the paper's ``r_hyb``;
2. the worst point's conditioning: ``min 1/kappa - 4 D_unr - D_len``;
3. least peak torque with a 1 kg payload, the arm in a vertical plane, one cycle in 2 s:
   ``-max_i peak |tau_i| - 4 D_unr``;

each by the dense-grid ground truth (float64) and by CMA-ES (3 seeds, float32 search, float64
re-scoring, the gap to the ground truth printed). Then every design is scored under all three
criteria (the trade-off table of docs/criteria.md) and the three arms are drawn side by side
(``criteria_designs.png``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import header  # noqa: E402

import jaxmorph as jm  # noqa: E402
from jaxmorph import ground_truth  # noqa: E402
from jaxmorph.cell import postures  # noqa: E402
from jaxmorph.reward import reward_from_terms  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SEARCH = dict(x64=True)  # the ground truth's default settings (401 x 401 grid, 8 zooms to 1e-10)


def problems() -> dict:
    """The three problems: one task, the same criteria and dynamics terms, three rewards."""
    base = jm.Problem(
        jm.Ellipse(0.40, 0.25), jm.BoxSpace(), n_points=720,
        criteria=(jm.Criterion("inverse_condition", "min"),),
        dynamics=jm.Dynamics(jm.MassModel(payload=1.0, gravity=9.81), period=2.0),
    )
    return {
        "mean manipulability": base.replace(kind="hybrid", name="manipulability"),
        "worst-point 1/kappa": base.replace(
            kind={"inverse_condition_min": 1.0, "unreach_penalty": -4.0, "length_penalty": -1.0}, name="conditioning"),
        "least peak torque": base.replace(kind={"peak_torque": -1.0, "unreach_penalty": -4.0}, name="torque"),
    }


COLUMNS = (("wn_bar", "mean |sin θ2|"), ("w_bar", "mean w [m²]"), ("inverse_condition_min", "min 1/κ"),
           ("peak_torque_1", "peak τ1 [N m]"), ("peak_torque_2", "peak τ2 [N m]"), ("peak_speed_1", "peak q̇1 [rad/s]"),
           ("coverage", "coverage"))


def scores(problem, designs) -> dict:
    """Every term of the table for full designs ``(k, 3)``, float64."""
    from jaxmorph.criteria import term

    with jax.enable_x64(True):
        t = jax.jit(lambda p, a: p.terms(a))(problem, problem.space.from_design(jnp.asarray(designs, jnp.float64)))
        return {k: np.asarray(term(t, k)) for k, _ in COLUMNS}


def figure(rows, path) -> None:
    from jaxmorph.report import _plt, _save

    plt = _plt()
    fig, axes = plt.subplots(1, len(rows), figsize=(4.2 * len(rows), 4.4), sharex=True, sharey=True)
    task = jm.Ellipse(0.40, 0.25)
    pts = np.asarray(task.sample(720), np.float64)
    for ax, (label, design, s) in zip(axes, rows):
        full = np.array([design[0], design[1], 0, 0, 0, 0, 0], np.float64)
        with jax.enable_x64(True):
            _, joints = postures(jnp.asarray(full), jnp.asarray(pts))
        joints = np.asarray(joints)
        ring = np.concatenate([pts, pts[:1]])
        ax.plot(ring[:, 0], ring[:, 1], color="tab:green", lw=1.5, label="task")
        t = np.linspace(0, 2 * np.pi, 361)
        for r in (abs(design[0] - design[1]), design[0] + design[1]):
            ax.plot(r * np.cos(t), r * np.sin(t), "--", color="0.5", lw=0.8)
        for i in np.linspace(0, 720, 8, endpoint=False).astype(int):
            ax.plot(joints[i, :, 0], joints[i, :, 1], "-o", color="tab:blue", lw=3, ms=3, alpha=0.55)
        ax.plot(0, 0, "ks", ms=6)
        ax.set_aspect("equal")
        ax.set_title(f"{label}\nL1 = {design[0]:.4f} m, L2 = {design[1]:.4f} m\n"
                     f"mean |sin θ2| {s['wn_bar']:.3f}, min 1/κ {s['inverse_condition_min']:.3f}, "
                     f"peak τ {max(s['peak_torque_1'], s['peak_torque_2']):.2f} N m", fontsize=8)
        ax.set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    fig.tight_layout()
    _save(fig, path)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figures", default=str(ROOT / "docs" / "figures"), help="folder of the PNG")
    ap.add_argument("--quick", action="store_true", help="a coarser ground truth and a smaller CMA-ES budget")
    args = ap.parse_args(argv)
    print(header())
    search = dict(SEARCH, resolution=101, n_starts=2, tol=1e-5) if args.quick else SEARCH
    budget = 400 if args.quick else 1500
    probs = problems()
    rows = []
    print(f"ground truth: dense grid + zoom, float64 ({search}); CMA-ES: seeds 0 1 2, {budget} evaluations each, "
          "re-scored in float64")
    for label, prob in probs.items():
        t0 = time.perf_counter()
        # r_hyb is symmetric in the links: its optimum is taken as the paper's problem gives it (L1 >= L2),
        # since the other order scores differently under the other criteria
        plain = jm.problems.paper("ellipse") if prob.kind == "hybrid" else prob
        gt = ground_truth.optimum(plain, **search)
        t_gt = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = jm.optimize("cmaes", prob, seeds=(0, 1, 2), budget=budget)
        t_cma = time.perf_counter() - t0
        best = ground_truth.score(prob, np.asarray(res.best_action, np.float64))
        gaps = gt.reward - best
        if np.any(gaps < 0):
            print(f"  ({label}: CMA-ES above the ground truth by up to {-gaps.min():.1e}: the grid search missed a "
                  "narrow optimum; gaps shown as 0*)")
        print(f"{label:<20} optimum L = ({gt.design[0]:.5f}, {gt.design[1]:.5f}) m, reward {gt.reward:.6f} "
              f"({gt.n_evals} evaluations, {t_gt:.1f} s); CMA-ES gaps {' '.join(f'{max(g, 0.0):.1e}' + ('*' if g < 0 else '') for g in gaps)} "
              f"({t_cma:.1f} s incl. compile)")
        rows.append((label, gt.design))
    print("\neach optimum scored under every criterion (float64):")
    head = f"{'optimised for':<20} {'L1 [m]':>8} {'L2 [m]':>8} " + " ".join(f"{c:>16}" for _, c in COLUMNS)
    print(head)
    scored = []
    any_problem = next(iter(probs.values()))
    for label, design in rows:
        s = {k: float(v[0]) for k, v in scores(any_problem, design[None]).items()}
        scored.append((label, design, s))
        print(f"{label:<20} {design[0]:8.5f} {design[1]:8.5f} " + " ".join(f"{s[k]:16.4f}" for k, _ in COLUMNS))
    for label, prob in probs.items():  # each design's value of each reward, for the docs' reading of the table
        with jax.enable_x64(True):
            values = [float(reward_from_terms(jax.jit(lambda p, a: p.terms(a))(
                prob, prob.space.from_design(jnp.asarray(d, jnp.float64))), prob.kind)) for _, d in rows]
        print(f"reward '{label}' of the three designs: " + ", ".join(f"{v:.4f}" for v in values))
    out = Path(args.figures) / "criteria_designs.png"
    figure(scored, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

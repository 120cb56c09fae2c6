"""Cell reward throughput: the general per-point pipeline against the radius fast path, and the
2R reward with joint limits and three obstacles against a vectorised NumPy implementation.

Run:  python benchmarks/cell_throughput.py [--batch 1024] [--repeats 5]

Three jitted rewards on the paper's ellipse (r_hyb, N = 720), at one batch of designs:

* ``fast``: ``ArmSpace()`` (rotation invariant: the task's symmetry-compressed radii are scored);
* ``points``: the same arm with ``pipeline="points"`` (every sample solved: IK in the base frame,
  postures, limits, collisions) -- the cost of the general pipeline on the unconstrained problem;
* ``cell``: joint limits on both joints, a capsule radius, a post, a polygon and a floor.

The peer for ``cell`` is a straightforward vectorised NumPy implementation of the same checks
(written below: closed-form IK, limits modulo a turn, capsule-to-shape distances, the hybrid
reward), in float64 and float32, on all designs at once. Both compute the same rewards (checked
before timing). Ratios are printed beside each other; compile time is shown separately.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxmorph as jm
from _common import header
from reward_throughput import timeit

LIMITS = [(-2.6, 2.6), (-2.9, -0.15)]
DISC = ((0.25, 0.32), 0.06)
POLY = np.array([(-0.45, -0.05), (-0.3, -0.12), (-0.22, 0.02), (-0.35, 0.1)])
FLOOR = ((0.0, -0.3), (0.0, 1.0))
RADIUS, CLEARANCE = 0.01, 0.005


def problems():
    paper = jm.problems.paper("ellipse")
    scene = jm.Scene((jm.Disc(*DISC), jm.Polygon(POLY), jm.HalfPlane(*FLOOR)), clearance=CLEARANCE)
    return {
        "fast": paper.replace(space=jm.ArmSpace()),
        "points": paper.replace(space=jm.ArmSpace(pipeline="points")),
        "cell": paper.replace(space=jm.ArmSpace(limits=LIMITS, radius=RADIUS, scene=scene)),
    }


# ----------------------------------------------------------------------------------------------
# The NumPy peer (designs (B, 2) link lengths; base at the origin, elbow up)


def _cross(o, p, q):
    return (p[..., 0] - o[..., 0]) * (q[..., 1] - o[..., 1]) - (p[..., 1] - o[..., 1]) * (q[..., 0] - o[..., 0])


def _point_seg(p, a, b):
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-30), 0, 1)
    d = p - (a + t[..., None] * ab)
    return np.sqrt(np.sum(d * d, -1))


def _seg_polygon_gap(a, b, v):
    w = np.roll(v, -1, 0)
    A, B = a[..., None, :], b[..., None, :]
    d = np.minimum(np.minimum(_point_seg(A, v, w), _point_seg(B, v, w)), np.minimum(_point_seg(v, A, B), _point_seg(w, A, B)))
    inside = np.all(_cross(v, w, A) >= 0, -1)
    crossing = np.any((_cross(A, B, v) * _cross(A, B, w) <= 0) & (_cross(v, w, A) * _cross(v, w, B) <= 0), -1)
    return np.where(inside | crossing, 0.0, np.min(d, -1))


def _within(q, lo, hi):
    w = lo + np.mod(q - lo, 2 * np.pi)
    return w <= hi


def numpy_cell_reward(lengths, pts, band, dtype):
    l1, l2 = lengths[:, :1].astype(dtype), lengths[:, 1:].astype(dtype)
    x, y = pts[:, 0].astype(dtype), pts[:, 1].astype(dtype)
    r2 = x * x + y * y
    gin, gout = r2 - (l1 - l2) ** 2, (l1 + l2) ** 2 - r2
    eps = np.finfo(dtype).eps
    rmin, rmax = np.abs(l1 - l2), l1 + l2
    reach = (gin >= -4 * eps * rmin * (rmin + rmax)) & (gout >= -4 * eps * rmax * rmax)
    den = 2 * l1 * l2
    s = np.sqrt(np.clip(gin * gout, 0, None)) / den
    c = np.clip((r2 - l1 * l1 - l2 * l2) / den, -1, 1)
    t2 = -np.arctan2(s, c)
    t1 = np.arctan2(y, x) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    ok = _within(t1, *LIMITS[0]) & _within(t2, *LIMITS[1])
    elbow = np.stack([l1 * np.cos(t1), l1 * np.sin(t1)], -1)
    tip = elbow + np.stack([l2 * np.cos(t1 + t2), l2 * np.sin(t1 + t2)], -1)
    base = np.zeros_like(elbow)
    need = RADIUS + CLEARANCE
    free = np.ones_like(ok)
    n = np.asarray(FLOOR[1], dtype) / np.linalg.norm(FLOOR[1])
    for a, b in ((base, elbow), (elbow, tip)):
        free &= _point_seg(np.asarray(DISC[0], dtype), a, b) - DISC[1] >= need
        free &= _seg_polygon_gap(a, b, POLY.astype(dtype)) >= need
        free &= np.minimum((a - FLOOR[0]) @ n, (b - FLOOR[0]) @ n) >= need
    feas = reach & ok & free
    n_feas = feas.sum(-1)
    wn = np.sum(s * feas, -1) / np.maximum(n_feas, 1)
    cov = n_feas / pts.shape[0]
    l1, l2 = l1[:, 0], l2[:, 0]
    lo, hi = band
    b_pen = 5.0 * np.maximum(lo - np.abs(l1 - l2), 0) ** 2 + 5.0 * np.maximum(l1 + l2 - hi, 0) ** 2
    return wn - b_pen - 5.0 * (1 - cov) - 0.5 * (l1 + l2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(header(["numpy"]))
    probs = problems()
    rng = np.random.default_rng(0)
    actions = jnp.asarray(rng.uniform(-1, 1, (args.batch, 2)), jnp.float32)
    evaluate = jax.jit(lambda p, a: p(a))
    rows, per_s = [], {}
    for name, prob in probs.items():
        start = time.perf_counter()
        evaluate(prob, actions).block_until_ready()
        compile_s = time.perf_counter() - start
        sec = timeit(lambda: evaluate(prob, actions).block_until_ready(), args.repeats)
        per_s[name] = args.batch / sec
        rows.append((name, compile_s, sec))
    lengths = np.asarray(probs["cell"].design(actions))[:, :2].astype(np.float64)
    pts = np.asarray(jm.Ellipse(0.40, 0.25).sample(720), np.float64)
    band = tuple(float(x) for x in jm.Ellipse(0.40, 0.25).band())
    ours = np.asarray(evaluate(probs["cell"], actions), np.float64)
    ref = numpy_cell_reward(lengths, pts, band, np.float64)
    # float32 against float64: samples a rounding away from a limit or a contact may flip
    mism = np.abs(ours - ref) > 1e-4
    assert mism.mean() < 0.02, f"{mism.mean():.3%} of the rewards differ from NumPy's"
    for dt in (np.float64, np.float32):
        sec = timeit(lambda: numpy_cell_reward(lengths, pts, band, dt), max(2, args.repeats // 2))
        per_s[f"numpy {np.dtype(dt).name}"] = args.batch / sec
        rows.append((f"numpy {np.dtype(dt).name} (cell)", float("nan"), sec))
    print(f"\nbatch {args.batch}, N = 720, paper ellipse; {np.mean(~mism):.1%} of the cell rewards equal NumPy's to 1e-4")
    print(f"{'reward':<24} {'compile [s]':>11} {'per call [ms]':>14} {'designs/s':>12}")
    for name, comp, sec in rows:
        print(f"{name:<24} {comp:>11.2f} {sec * 1e3:>14.3f} {args.batch / sec:>12.3g}")
    best_np = max(per_s["numpy float64"], per_s["numpy float32"])
    print(f"\npoints pipeline cost / fast path cost: {per_s['fast'] / per_s['points']:.2f}x")
    print(f"cell reward, jaxmorph / faster NumPy: {per_s['cell'] / best_np:.1f}x")


if __name__ == "__main__":
    main()

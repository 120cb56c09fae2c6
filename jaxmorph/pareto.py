"""Pareto fronts on the host: non-dominated filtering, exact hypervolume for two and three
objectives, the knee point, and a figure of a front with the designs of a few of its points.

Conventions. Objective vectors ``(k, m)`` come with their senses ``signs`` (``+1`` maximise, ``-1``
minimise, one per objective). Internally every objective is turned into one to minimise,
``g = -sign * f``, and the reference point likewise; a point counts towards the hypervolume only
where it is strictly better than the reference in every objective.

**Hypervolume** (:func:`hypervolume`), exact:

* ``m = 2``: sort the non-dominated points by the first objective; the dominated region is a
  staircase, its area ``sum_i (x_{i+1} - x_i) (r_y - y_i)`` with ``x_{k+1} = r_x``;
* ``m = 3``: sweep the third objective upwards; between consecutive levels the dominated region's
  cross-section is the 2-D hypervolume of the points at or below the level, so
  ``HV = sum_k (z_{k+1} - z_k) HV_2(points with z <= z_k)`` (``z_{k+1} = r_z``), ``O(k^2 log k)``.

It is checked against inclusion–exclusion over every subset of small point sets (exact) in the
tests. More objectives are refused (no exact algorithm here).

**Knee point** (:func:`knee`): with each objective scaled to [0, 1] over the front (0 the best),
the point farthest from the hyperplane through the ``m`` extreme points (the best point of each
objective), on the side of the ideal point; where the extremes do not span a hyperplane (a front of
fewer than ``m`` distinct extremes), the point nearest the ideal point.
"""

from __future__ import annotations

import numpy as np

from jaxmorph import _checks

__all__ = ["nondominated", "hypervolume", "knee", "plot_front"]


def _minimised(objectives, signs):
    f = np.asarray(objectives, np.float64)
    if f.ndim != 2:
        raise ValueError(f"objectives must have shape (k, m), got {f.shape}")
    s = np.asarray(signs, np.float64)
    if s.shape != (f.shape[1],) or not np.all(np.isin(s, (-1.0, 1.0))):
        raise ValueError(f"signs must hold +1 (maximise) or -1 (minimise) per objective ({f.shape[1]}), got {signs!r}")
    return -s * f


#: Up to this many finite rows, :func:`nondominated` compares every pair at once; beyond, row by row.
_PAIRWISE = 1024


def _pairwise_keep(h):
    """The non-dominated mask of finite minimised rows ``h`` ``(..., k, m)``, every pair at once
    (``(..., k, k)`` comparisons per objective; of identical rows the first is kept)."""
    le = lt = same = None  # le[j, i]: row j is nowhere worse than row i; lt: better somewhere; same: equal
    for c in range(h.shape[-1]):  # one objective at a time: (..., k, k) comparisons
        a, b = h[..., :, None, c], h[..., None, :, c]
        le_c, lt_c, eq_c = a <= b, a < b, a == b
        le, lt, same = (le_c, lt_c, eq_c) if le is None else (le & le_c, lt | lt_c, same & eq_c)
    dominated = np.any(le & lt, -2)
    repeated = np.any(np.triu(same, 1), -2)  # equal to an earlier row
    return ~(dominated | repeated)


def _nondominated_stack(objectives, signs) -> np.ndarray:
    """:func:`nondominated` of each ``(k, m)`` slice of ``objectives`` ``(S, k, m)``: ``(S, k)``,
    in one pass over all slices where every row is finite."""
    f = np.asarray(objectives, np.float64)
    g = _minimised(f.reshape(-1, f.shape[-1]), signs).reshape(f.shape)
    if 0 < f.shape[1] <= _PAIRWISE and f.shape[0] * f.shape[1] ** 2 <= _PAIRWISE ** 2 and np.all(np.isfinite(g)):
        return _pairwise_keep(g)
    return np.stack([nondominated(x, signs) for x in f]).reshape(f.shape[:2])


def nondominated(objectives, signs) -> np.ndarray:
    """A boolean mask ``(k,)`` of the non-dominated rows of ``objectives`` ``(k, m)`` (rows with a
    NaN are dominated; of identical rows the first is kept)."""
    g = _minimised(objectives, signs)
    ok = np.all(np.isfinite(g), 1)
    keep = ok.copy()
    if 0 < ok.sum() <= _PAIRWISE:  # every pair at once: (k, k, m) comparisons
        keep[np.flatnonzero(ok)] = _pairwise_keep(g[ok])
        return keep
    for i in np.flatnonzero(ok):
        if not keep[i]:
            continue
        le = np.all(g[ok] <= g[i], 1)
        lt = np.any(g[ok] < g[i], 1)
        idx = np.flatnonzero(ok)
        if np.any(le & lt):
            keep[i] = False
            continue
        same = idx[np.all(g[ok] == g[i], 1)]
        keep[same[same > i]] = False
    return keep


def _hv2(g, ref):
    """Area dominated by minimised points ``g`` ``(k, 2)`` below ``ref``."""
    g = g[np.all(g < ref, 1)]
    if len(g) == 0:
        return 0.0
    g = g[np.lexsort((g[:, 1], g[:, 0]))]
    best_y = np.minimum.accumulate(np.minimum(g[:, 1], ref[1]))  # the staircase's height at each step
    xs = np.append(g[:, 0], ref[0])
    # summed left to right (cumsum is sequential), as a loop over the steps would
    return float(np.cumsum((xs[1:] - xs[:-1]) * (ref[1] - best_y))[-1])


def hypervolume(objectives, signs, reference) -> float:
    """The exact hypervolume of ``objectives`` ``(k, m)``, ``m`` in (2, 3), against ``reference``
    ``(m,)`` (in the objectives' own units and senses; module doc)."""
    g = _minimised(objectives, signs)
    m = g.shape[1]
    if m not in (2, 3):
        raise ValueError(f"the hypervolume is exact for 2 or 3 objectives, got {m}")
    ref = -np.asarray(signs, np.float64) * np.asarray(reference, np.float64)
    if ref.shape != (m,) or not np.all(np.isfinite(ref)):
        raise ValueError(f"reference must be {m} finite numbers, got {reference!r}")
    return _hypervolume_min(g, ref)


def _hypervolume_min(g, ref) -> float:
    """:func:`hypervolume` of minimised rows ``g`` ``(k, 2 or 3)`` below the minimised finite
    reference ``ref`` (checked by the caller)."""
    g = g[np.all(np.isfinite(g), 1) & np.all(g < ref, 1)]
    if g.shape[1] == 2:
        return _hv2(g, ref)
    if len(g) == 0:
        return 0.0
    levels = np.unique(g[:, 2])
    total = 0.0
    for k, z in enumerate(levels):
        top = levels[k + 1] if k + 1 < len(levels) else ref[2]
        total += (top - z) * _hv2(g[g[:, 2] <= z][:, :2], ref[:2])
    return float(total)


def knee(objectives, signs) -> int:
    """The index of the knee point of a front ``objectives`` ``(k, m)`` (module doc)."""
    g = _minimised(objectives, signs)
    if len(g) == 0:
        raise ValueError("knee: the front is empty")
    return _knee_min(g)


def _knee_min(g) -> int:
    """:func:`knee` of a non-empty front of minimised rows ``g`` ``(k, m)``."""
    lo, hi = g.min(0), g.max(0)
    u = (g - lo) / np.where(hi > lo, hi - lo, 1.0)
    m = u.shape[1]
    extremes = u[np.argmin(u, 0)]  # row i: the best point of objective i
    # the hyperplane n . x = 1 through the extremes, when they span one: the ranks of
    # ``extremes - extremes[0]`` (m - 1) and of ``extremes`` (m), both from one batched SVD with
    # numpy.linalg.matrix_rank's tolerance
    if m == 2 and np.array_equal(extremes, [[0.0, 1.0], [1.0, 0.0]]):  # a front of 2 objectives
        normal = np.ones(2)  # the line u0 + u1 = 1, what the general case below solves for exactly
    else:
        sv = np.linalg.svd(np.stack([extremes - extremes[0], extremes]), compute_uv=False)
        rank = np.sum(sv > sv.max(-1, keepdims=True) * m * np.finfo(np.float64).eps, -1)
        normal = np.linalg.solve(extremes, np.ones(m)) if rank[0] == m - 1 and rank[1] == m else None
    if normal is not None:
        dist = (1.0 - u @ normal) / np.linalg.norm(normal)  # > 0: on the ideal point's side
        return int(np.argmax(dist))
    return int(np.argmin(np.linalg.norm(u, axis=1)))


def plot_front(front, problem, path=None, n_arms: int = 3):
    """A matplotlib Figure of one seed's front: for two objectives the curve, for three a scatter
    of each pair; the knee marked, and the arms of ``n_arms`` front points (its two ends and the
    knee, for a 2R design space) drawn beside it.

    Args:
      front: a :class:`~jaxmorph.methods.front.Front` (one seed's front).
      problem: the problem it was found for (its ``objectives`` name the axes).
      path: where to write the PNG (atomically), if given.
    """
    from jaxmorph._io import _plt, _save

    _checks.check_int("n_arms", n_arms, minimum=0)
    plt = _plt()
    names = [name for name, _, _ in problem.objectives]
    f = np.asarray(front.objectives)
    m = f.shape[1]
    order = np.argsort(f[:, 0])
    picks = []
    if len(f):
        picks = list(dict.fromkeys([int(order[0]), int(front.knee), int(order[-1])]))[:n_arms]
    pairs = [(0, 1)] if m == 2 else [(0, 1), (0, 2), (1, 2)]
    draw_arms = n_arms > 0 and np.asarray(front.designs).shape[-1] in (3, 7) and len(picks)
    cols = len(pairs) + (len(picks) if draw_arms else 0)
    fig, axes = plt.subplots(1, cols, figsize=(3.8 * cols, 3.6))
    axes = np.atleast_1d(axes)
    for ax, (a, b) in zip(axes, pairs):
        if m == 2:
            ax.plot(f[order, a], f[order, b], "-o", ms=3, color="tab:blue", label="front")
        else:
            ax.scatter(f[:, a], f[:, b], s=10, color="tab:blue", label="front")
        for k, i in enumerate(picks):
            ax.annotate(chr(ord("A") + k), (f[i, a], f[i, b]), textcoords="offset points", xytext=(4, 4))
        if len(f):
            ax.plot(f[front.knee, a], f[front.knee, b], "*", ms=12, color="tab:red", label="knee")
        ax.set_xlabel(f"{names[a]} ({problem.objectives[a][1]})")
        ax.set_ylabel(f"{names[b]} ({problem.objectives[b][1]})")
        ax.legend(fontsize=7)
    if draw_arms:
        _draw_arms(axes[len(pairs):], front, problem, picks)
    fig.tight_layout()
    if path is not None:
        _save(fig, path, crop=True)
    return fig


def _draw_arms(axes, front, problem, picks):
    import jax
    import jax.numpy as jnp

    from jaxmorph.cell import postures

    pts = np.asarray(problem.task.sample(problem.n_points), np.float64)
    for k, (ax, i) in enumerate(zip(axes, picks)):
        d = np.asarray(front.designs[i], np.float64)
        full = np.concatenate([d[:2], np.zeros(5)]) if d.shape[0] == 3 else d
        with jax.enable_x64(True):
            _, joints = postures(jnp.asarray(full), jnp.asarray(pts))
        joints = np.asarray(joints)
        ring = np.concatenate([pts, pts[:1]])
        ax.plot(ring[:, 0], ring[:, 1], color="tab:green", lw=1)
        for j in np.linspace(0, len(pts), 6, endpoint=False).astype(int):
            ax.plot(joints[j, :, 0], joints[j, :, 1], "-o", color="tab:blue", lw=2.5, ms=2.5, alpha=0.6)
        ax.plot(full[2], full[3], "ks", ms=5)
        ax.set_aspect("equal")
        ax.set_title(f"{chr(ord('A') + k)}: L1 = {full[0]:.3f}, L2 = {full[1]:.3f} m", fontsize=8)

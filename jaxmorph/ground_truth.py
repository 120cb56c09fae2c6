"""Ground truth: the true optimum of a low-dimensional problem, by dense grid and zoom refinement.

The reward of a 2R design depends only on (L1, L2) (the action's theta2 is redundant), so every
paper problem is at most 2-D and its optimum is cheap to find exactly:

1. evaluate a dense grid over the (at most two) effective action coordinates;
2. take the ``n_starts`` best distinct grid cells and, for each, repeatedly evaluate a finer grid on
   a window of +-2 cells around the incumbent, shrinking the cell by ``zoom`` each round, until the
   cell is below ``tol``;
3. return the best point found.

Zooming on grids (not a local gradient method) is robust to the reward's kinks (band penalty) and
jumps (coverage), which is what makes it a trustworthy reference. Every method is scored by its gap
``optimum.reward - reward``.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph.problem import Problem

__all__ = ["GroundTruth", "optimum"]


class GroundTruth(NamedTuple):
    """The optimum of a problem: action ``(dim,)``, canonical design ``(3,)`` (L1 >= L2), reward."""

    action: np.ndarray
    design: np.ndarray
    reward: float
    n_evals: int


@partial(jax.jit, static_argnums=(2,))
def _evaluate(problem, points, dims):
    """Rewards at actions whose ``dims`` coordinates are ``points`` (the others 0). Compiled once
    per problem structure and block shape; the problem itself is traced data."""
    a = jnp.zeros((points.shape[0], problem.dim), points.dtype).at[:, dims].set(points)
    return problem(a)


def _grid(center, half, m):
    axes = [np.linspace(c - h, c + h, m) for c, h in zip(center, half)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.reshape(-1) for g in mesh], axis=-1)


def optimum(
    problem: Problem,
    resolution: int | None = None,
    n_starts: int = 8,
    zoom: int = 8,
    window: int = 17,
    tol: float = 1e-10,
    x64: bool = False,
    chunk: int = 65536,
) -> GroundTruth:
    """The optimum of ``problem`` over its action box, to ``tol`` in action units.

    Args:
      problem: a :class:`~jaxmorph.problem.Problem` with at most two effective action coordinates
        (its space's :attr:`~jaxmorph.spaces.Space.effective_dims`).
      resolution: points per axis of the initial grid (default 4001 in 1-D, 401 in 2-D).
      n_starts: number of best distinct grid cells refined.
      zoom: cell shrink factor per refinement round.
      window: points per axis of each refinement grid (odd).
      tol: stop refining when the cell is below this (action units; the box is [-1, 1]).
      x64: evaluate in float64 (recommended for references quoted to 1e-6 and below).
      chunk: designs per compiled evaluation (bounds memory).

    Returns:
      :class:`GroundTruth`.
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jaxmorph.Problem, got {type(problem).__name__}")
    dims = problem.space.effective_dims
    if len(dims) > 2:
        raise ValueError(f"ground truth by dense grid supports at most 2 effective dimensions, got {len(dims)}")
    k = len(dims)
    resolution = (4001 if k == 1 else 401) if resolution is None else resolution
    _checks.check_int("resolution", resolution, minimum=3)
    _checks.check_int("n_starts", n_starts, minimum=1)
    _checks.check_int("zoom", zoom, minimum=2)
    _checks.check_int("window", window, minimum=5)
    _checks.check_positive_finite("tol", tol)

    with jax.enable_x64(x64):
        prob = problem
        dtype = np.float64 if x64 else np.float32

        def evaluate(points):
            return _evaluate(prob, points, dims)

        n_evals = 0

        def f(points):
            nonlocal n_evals
            out = []
            for i in range(0, len(points), chunk):
                block = points[i : i + chunk]
                pad = chunk - len(block) if len(points) > chunk else 0
                padded = np.concatenate([block, np.zeros((pad, k))]) if pad else block
                out.append(np.asarray(evaluate(jnp.asarray(padded, dtype)))[: len(block)])
            n_evals += len(points)
            r = np.concatenate(out).astype(np.float64)
            return np.where(np.isnan(r), -np.inf, r)

        cell = 2.0 / (resolution - 1)
        pts = _grid(np.zeros(k), np.ones(k), resolution)
        vals = f(pts)
        order = np.argsort(-vals)
        starts: list[np.ndarray] = []
        for i in order:  # best distinct cells (at least 3 cells apart)
            if all(np.max(np.abs(pts[i] - s)) > 3 * cell for s in starts):
                starts.append(pts[i])
            if len(starts) == n_starts:
                break
        best_x, best_v = pts[order[0]], vals[order[0]]
        for s in starts:
            x, v, h = s, f(s[None])[0], cell
            while h > tol:
                half = np.minimum(2 * h, 1.0)
                cand = np.clip(_grid(x, np.full(k, half), window), -1.0, 1.0)
                cv = f(cand)
                j = int(np.argmax(cv))
                if cv[j] >= v:
                    x, v = cand[j], cv[j]
                h = h / zoom
            if v > best_v:
                best_x, best_v = x, v
        action = np.zeros(problem.dim)
        action[list(dims)] = best_x
        design = np.array(prob.design(jnp.asarray(action, dtype)), np.float64)
        if design[1] > design[0]:
            design[[0, 1]] = design[[1, 0]]
        return GroundTruth(action=action, design=design, reward=float(best_v), n_evals=n_evals)

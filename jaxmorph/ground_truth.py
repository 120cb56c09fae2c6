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

A problem's optimum is a fixed number, so :func:`optimum` computes it once: the float64 optima of
the paper's three problems at the default settings ship with the package (``tests/test_ground_truth.py``
recomputes them and checks them to a few ulp, since float64 sums round differently on different
CPUs), and any other result is kept for the rest of the process, keyed by the problem's structure,
its values and the settings. :func:`score` is the float64
reward of a handful of actions in one small compiled program.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks, runtime
from jaxmorph.problem import Problem, check_single_task, paper

__all__ = ["GroundTruth", "optimum", "score"]


class GroundTruth(NamedTuple):
    """The optimum of a problem: action ``(dim,)``, design (as the space's
    :meth:`~jaxmorph.spaces.Space.canonical` shows it: L1 >= L2 for the 2R spaces), reward, the
    evaluations its search took, and where it came from: ``"searched"`` (just now),
    ``"stored"`` (a paper problem's optimum shipped with the package), ``"reused"`` (found
    earlier in this process) or ``"cached"`` (found by an earlier process and kept in the cache
    directory of :func:`jaxmorph.enable_cache`, bit for bit)."""

    action: np.ndarray
    design: np.ndarray
    reward: float
    n_evals: int
    source: str = "searched"


@partial(runtime.jit_for, static_argnums=(2,))
def _evaluate(problem, points, dims):
    """Rewards at actions whose ``dims`` coordinates are ``points`` (the others 0). Compiled once
    per problem structure and block shape; the problem itself is traced data."""
    a = jnp.zeros((points.shape[0], problem.dim), points.dtype).at[:, dims].set(points)
    return problem(a)


@runtime.jit_for
def _score(problem, actions):
    return problem(actions)


@runtime.jit_for
def _design(problem, action):
    return problem.design(action)


def score(problem: Problem, actions) -> np.ndarray:
    """Float64 rewards of ``problem`` at ``actions`` ``(..., dim)``: the action is mapped to its
    design in float64 too (so the circle's phi design stays on ``L1^2 + L2^2 = R^2``, which a
    float32 design misses by an ulp, enough to score above 1). How every returned design is scored
    against :func:`optimum` (one compile per problem structure and action shape)."""
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jaxmorph.Problem, got {type(problem).__name__}")
    with jax.enable_x64(True):
        a = jnp.asarray(np.asarray(actions, np.float64))
        if a.ndim == 0 or a.shape[-1] != problem.dim:
            raise ValueError(f"actions must have shape (..., {problem.dim}), got {tuple(a.shape)}")
        from jaxmorph import cache

        return np.asarray(cache.stored_call("score", _score, None, (problem, a)), np.float64)


def _fingerprint(problem: Problem):
    """What determines a problem's optimum: its pytree structure (classes and static fields) and
    its leaves' values; ``None`` for a traced problem (nothing to reuse)."""
    leaves, treedef = jax.tree_util.tree_flatten(problem)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return None
    values = tuple((np.shape(x), np.asarray(x, np.float64).tobytes()) for x in leaves)
    return type(problem), treedef, values


# The float64 optima of the paper's problems at optimum()'s default settings, bit for bit (float.hex):
# action, canonical design, reward and evaluations, as optimum(paper(name), x64=True, reuse=False)
# gives them on the machine they were found on. tests/test_ground_truth.py recomputes each and compares
# them to a few ulp (another CPU may round a sum differently, and may then keep the mirror image
# (L2, L1) of the action, which scores within an ulp of it; the canonical design is the same).
_PAPER_OPTIMA = {
    "circle": (("0x0.0p+0",), ("0x1.21a1851ff630bp-2", "0x1.21a1851ff630ap-2", "0x1.921fb54442d18p+0"),
               "0x1.fffffffffffffp-1", 5097),
    "ellipse": (("-0x1.6f007eb51eb85p-1", "-0x1.5fc2480a3d700p-5", "0x0.0p+0"),
                ("0x1.40b55252d9168p-2", "0x1.05e5db0591687p-3", "0x1.921fb54442d18p+0"),
                "0x1.4c2057656a611p-1", 181617),
    "rectangle": (("-0x1.11014387ae148p-3", "-0x1.45401d75c28f5p-1", "0x0.0p+0"),
                  ("0x1.274306b6f1a9fp-2", "0x1.33d312cb43958p-3", "0x1.921fb54442d18p+0"),
                  "0x1.4484faf724feap-1", 181617),
}
_KNOWN: dict = {}  # (fingerprint, settings) -> GroundTruth: every optimum found in this process
_KNOWN_MAX = 256


def _known(key):
    if key not in _KNOWN and key[1][5]:  # float64: the paper's problems may be stored
        for name, (action, design, reward, n_evals) in _PAPER_OPTIMA.items():
            prob = paper(name)
            if key == (_fingerprint(prob), _stored_settings(len(prob.space.effective_dims))):
                _KNOWN[key] = GroundTruth(
                    np.array([float.fromhex(v) for v in action]), np.array([float.fromhex(v) for v in design]),
                    float.fromhex(reward), n_evals, "stored")
    gt = _KNOWN.get(key)
    # copies: a caller may write into the arrays it is given
    return None if gt is None else gt._replace(action=gt.action.copy(), design=gt.design.copy())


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
    x64: bool = True,
    chunk: int = 65536,
    reuse: bool = True,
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
      x64: evaluate in float64 (the default: a float32 reward rounds at about 1e-7, so a float32
        search is a reference only to that; ``False`` searches faster on CPU).
      chunk: designs per compiled evaluation (bounds memory).
      reuse: return the stored optimum of a paper problem, or one found earlier for an equal
        problem with the same settings, in this process or (with :func:`jaxmorph.enable_cache`,
        as the command line has it) in an earlier one, instead of searching again (the same
        numbers).

    Returns:
      :class:`GroundTruth`.
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jaxmorph.Problem, got {type(problem).__name__}")
    check_single_task(problem, "optimum()")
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
    _checks.check_int("chunk", chunk)
    if not isinstance(reuse, bool):
        raise TypeError(f"reuse must be True or False, got {reuse!r}")
    fp = _fingerprint(problem) if reuse else None
    settings = (resolution, n_starts, zoom, window, float(tol), bool(x64), chunk)
    key = None if fp is None else (fp, settings)
    if key is not None and (gt := _known(key)) is not None:
        return gt
    from jaxmorph import cache

    kept = cache.load_optimum(problem, settings) if key is not None else None
    if kept is not None:  # found by an earlier process, kept in the cache directory
        gt = GroundTruth(np.array([float.fromhex(v) for v in kept["action"]]),
                         np.array([float.fromhex(v) for v in kept["design"]]),
                         float.fromhex(kept["reward"]), int(kept["n_evals"]), "cached")
    else:
        gt = _search(problem, dims, resolution, n_starts, zoom, window, tol, x64, chunk)
        if key is not None:
            cache.keep_optimum(problem, settings, {
                "action": [float(v).hex() for v in gt.action], "design": [float(v).hex() for v in gt.design],
                "reward": float(gt.reward).hex(), "n_evals": int(gt.n_evals)})
    if key is not None:
        if len(_KNOWN) >= _KNOWN_MAX:
            _KNOWN.pop(next(iter(_KNOWN)))
        _KNOWN[key] = gt._replace(action=gt.action.copy(), design=gt.design.copy(), source="reused")
    return gt


def _stored_settings(k: int) -> tuple:
    """The settings the paper's optima are stored for: optimum()'s defaults in float64 (``k``
    effective dimensions)."""
    return (4001 if k == 1 else 401, 8, 8, 17, 1e-10, True, 65536)


def _search(problem, dims, resolution, n_starts, zoom, window, tol, x64, chunk) -> GroundTruth:
    k = len(dims)
    with jax.enable_x64(x64):
        dtype = np.float64 if x64 else np.float32
        n_evals = 0

        small = window**k  # a zoom round's candidates; one point is padded to as many

        def f(points):
            nonlocal n_evals
            out = []
            for i in range(0, len(points), chunk):
                block = points[i : i + chunk]
                # padded to one of two shapes (the grid's blocks, a zoom round's): two compiles
                size = chunk if len(points) > chunk else max(len(block), small)
                pad = size - len(block)
                padded = np.concatenate([block, np.zeros((pad, k))]) if pad else block
                out.append(np.asarray(_evaluate(problem, jnp.asarray(padded, dtype), dims))[: len(block)])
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
        design = _design(problem, jnp.asarray(action, dtype))
        # swapping the links is a symmetry of the paper's terms only, not of criteria or torques
        design = problem.space.canonical(design) if not (problem.criteria or problem.dynamics) else np.array(
            design, np.float64)
        return GroundTruth(action=action, design=design, reward=float(best_v), n_evals=n_evals)

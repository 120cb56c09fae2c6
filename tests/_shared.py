"""Test helpers shared by several test modules (imported as ``from _shared import ...``)."""

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

import jaxmorph as jm
from jaxmorph.problem import Problem

# ----------------------------------------------------------------------------------------------
# Independent ground truth: a dense (L1, L2) grid with zoom refinement, in float64.

_F64 = {}
_CHUNK = 1 << 13  # designs per compiled evaluation: every grid is padded to it (one compile)


def reward64(name, actions):
    """Float64 rewards of paper problem ``name`` at ``actions`` ``(k, 3)``."""
    with jax.enable_x64(True):
        if name not in _F64:
            prob = jm.problems.paper(name)
            _F64[name] = jax.jit(lambda a: prob(a))
        a = np.asarray(actions, np.float64).reshape(-1, 3)
        pad = -len(a) % _CHUNK
        a = np.concatenate([a, np.zeros((pad, 3))])
        r = np.concatenate([np.asarray(_F64[name](jnp.asarray(c))) for c in np.split(a, len(a) // _CHUNK)])
        return r[: len(r) - pad]


def dense_grid_optimum(name):
    """Best float64 reward of paper problem ``name`` over its (L1, L2) plane, to ~1e-9 in action.

    A 2 mm grid over the half L1 >= L2 of the box (the reward is symmetric), then six zooms of a
    61 x 61 grid on +-3 cells around the incumbent, each at a tenth of the previous spacing.
    """
    space = jm.problems.paper(name).space
    h = 2 * 2e-3 / float(space.high[0] - space.low[0])  # 2 mm, in action units
    ax = np.arange(-1.0, 1.0 + h / 2, h)
    u1, u2 = np.meshgrid(ax, ax, indexing="ij")
    keep = u1 >= u2
    pts, best_r = np.stack([u1[keep], u2[keep]], -1), -np.inf
    for _ in range(7):
        r = reward64(name, np.c_[pts, np.zeros(len(pts))])
        i = int(np.argmax(r))
        best_r, center = max(best_r, float(r[i])), pts[i]
        axes = [np.clip(np.linspace(c - 3 * h, c + 3 * h, 61), -1, 1) for c in center]
        pts = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], -1)
        h = h / 10
    return best_r


# ----------------------------------------------------------------------------------------------
# A problem that counts its evaluations at run time.


class CountingProblem(Problem):
    """A problem that records, at run time, every batch of actions it is called on (a host
    callback, so it also fires inside jit, scan, vmap and value_and_grad)."""

    log: ClassVar[list] = []

    def __call__(self, action):
        jax.debug.callback(lambda a: CountingProblem.log.append(np.array(a)), action)
        return super().__call__(action)

    @classmethod
    def calls(cls) -> np.ndarray:
        """Every action evaluated so far, one row each (callbacks are unordered)."""
        jax.effects_barrier()
        return np.concatenate([a.reshape(-1, a.shape[-1]) for a in cls.log])


def _counting(p):
    return CountingProblem(p.task, p.space, p.kind, p.n_points, p.weights, p.temperature, p.name)

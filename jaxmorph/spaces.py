"""Design spaces: maps between an optimiser's action in ``[-1, 1]^d`` and a design (L1, L2, theta2).

* :class:`BoxSpace` is the paper's tanh box (Section 4.3, Table 7): each action component in
  ``[-1, 1]`` (the output of a tanh) is mapped linearly to its physical range, by default
  ``L1, L2 in [0.05, 0.60] m`` and ``theta2 in [0, pi]``.
* :class:`PhiSpace` is the circle benchmark's one-parameter space (Section 5.1):
  ``phi(u) = pi/4 + (pi/4 - eps) u``, ``L1 = R cos phi``, ``L2 = R sin phi``, ``theta2 = 90 deg``.

Both are pytrees and pure: ``to_design`` works under jit, vmap and grad.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph._pytree import Struct
from jaxmorph.reward import design_terms

__all__ = ["Space", "BoxSpace", "PhiSpace"]


class Space(Struct):
    """Base class: ``dim`` action components, each in ``[-1, 1]``."""

    dim: int = 0

    def to_design(self, action: jax.Array) -> jax.Array:
        raise NotImplementedError

    def from_design(self, design: jax.Array) -> jax.Array:
        raise NotImplementedError

    def terms(self, design, task, weights, temperature, r2, weight):
        """Reward terms of ``design`` (the 2R kernel; :class:`~jaxmorph.arms.NLinkSpace` overrides it)."""
        return design_terms(design, task, weights, temperature, r2, weight)

    def _check_action(self, action):
        if jnp.shape(action)[-1:] != (self.dim,):
            raise ValueError(
                f"action must have shape (..., {self.dim}) for {type(self).__name__}, got shape {jnp.shape(action)}"
            )
        return jnp.asarray(action)


class BoxSpace(Space):
    """The tanh box: ``design = low + (action + 1) / 2 * (high - low)``, component-wise."""

    _fields = ("low", "high")
    dim = 3

    def __init__(self, low=(0.05, 0.05, 0.0), high=(0.60, 0.60, np.pi)):
        if _checks.is_concrete((low, high)):
            lo = _checks.as_float_array("low", low)
            hi = _checks.as_float_array("high", high)
            if lo.shape != (3,) or hi.shape != (3,):
                raise ValueError(f"low and high must have shape (3,), got {lo.shape} and {hi.shape}")
            _checks.check_finite("low", lo)
            _checks.check_finite("high", hi)
            if not np.all(hi > lo):
                raise ValueError(f"high must exceed low component-wise, got low={lo.tolist()}, high={hi.tolist()}")
            if not np.all(lo[:2] > 0):
                raise ValueError(f"link-length bounds must be > 0, got low={lo.tolist()}")
        self._set(low=np.asarray(low, np.float64), high=np.asarray(high, np.float64))

    def to_design(self, action):
        a = self._check_action(action)
        return self.low + 0.5 * (a + 1.0) * (self.high - self.low)

    def from_design(self, design):
        d = jnp.asarray(design)
        return 2.0 * (d - self.low) / (self.high - self.low) - 1.0


class PhiSpace(Space):
    """The circle's phi space with radius ``radius`` and margin ``eps`` (radians)."""

    _fields = ("radius", "eps")
    dim = 1

    def __init__(self, radius=0.40, eps=1e-3):
        _checks.check_positive_finite("radius", radius)
        _checks.check_positive_finite("eps", eps)
        if _checks.is_concrete(eps) and not float(eps) < np.pi / 4:
            raise ValueError(f"eps must be < pi/4, got {eps!r}")
        self._set(radius=np.asarray(radius, np.float64), eps=np.asarray(eps, np.float64))

    def phi(self, action):
        a = self._check_action(action)
        return jnp.pi / 4 + (jnp.pi / 4 - self.eps) * a[..., 0]

    def to_design(self, action):
        phi = self.phi(action)
        return jnp.stack(
            [self.radius * jnp.cos(phi), self.radius * jnp.sin(phi), jnp.full_like(phi, jnp.pi / 2)],
            axis=-1,
        )

    def from_design(self, design):
        d = jnp.asarray(design)
        phi = jnp.arctan2(d[..., 1], d[..., 0])
        return ((phi - jnp.pi / 4) / (jnp.pi / 4 - self.eps))[..., None]

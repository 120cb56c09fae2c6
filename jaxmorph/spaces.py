"""Design spaces: maps between an optimiser's action in ``[-1, 1]^d`` and a design (L1, L2, theta2).

* :class:`BoxSpace` is the paper's tanh box (Section 4.3, Table 7): each action component in
  ``[-1, 1]`` (the output of a tanh) is mapped linearly to its physical range, by default
  ``L1, L2 in [0.05, 0.60] m`` and ``theta2 in [0, pi]``.
* :class:`PhiSpace` is the circle benchmark's one-parameter space (Section 5.1):
  ``phi(u) = pi/4 + (pi/4 - eps) u``, ``L1 = R cos phi``, ``L2 = R sin phi``, ``theta2 = 90 deg``.

Both are pytrees and pure: ``to_design`` works under jit, vmap and grad.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph.reward import design_terms

__all__ = ["Space", "BoxSpace", "PhiSpace", "PAPER_LENGTHSCALE_PHI"]

#: The paper's Bayesian-optimisation length scale (Table B.1), in radians of the circle's phi.
PAPER_LENGTHSCALE_PHI = 0.12


def _f64(x: Any) -> Any:
    """Host numbers as float64 NumPy arrays; JAX arrays, tracers and placeholders as they are."""
    return np.asarray(x, np.float64) if _checks.is_concrete(x) else x


class Space:
    """Base class: ``dim`` action components, each in ``[-1, 1]``.

    Subclasses are pytree dataclasses (``@jaxmorph.struct.dataclass``: their numeric fields are pytree leaves). Besides
    the maps between actions and designs, a space says what a method needs to know about it, with
    defaults that suit any space: :attr:`effective_dims`, :meth:`units_per_action` and
    :meth:`length_scale`.
    """

    dim: ClassVar[int] = 0

    def to_design(self, action: jax.Array) -> jax.Array:
        raise NotImplementedError

    def from_design(self, design: jax.Array) -> jax.Array:
        raise NotImplementedError

    def terms(self, design, task, weights, temperature, r2, weight):
        """Reward terms of ``design`` (the 2R kernel; :class:`~jaxmorph.arms.NLinkSpace` overrides it)."""
        return design_terms(design, task, weights, temperature, r2, weight)

    def problem_terms(self, design, problem):
        """Reward terms of designs ``(..., d)`` for ``problem`` (its task, sample count, weights,
        temperature; the default scores the task's squared radii with :meth:`terms`)."""
        r2, weight = problem.task.radii_sq(problem.n_points)
        return self.terms(design, problem.task, problem.weights, problem.temperature, r2, weight)

    #: Whether the space can score :class:`~jaxmorph.criteria.Criterion` and dynamics terms.
    supports_criteria: ClassVar[bool] = False
    #: The arm's number of links.
    n_links: ClassVar[int] = 2

    @property
    def term_names(self) -> tuple[str, ...]:
        """The names of the reward terms :meth:`problem_terms` returns (criteria aside)."""
        from jaxmorph.reward import Terms

        return tuple(f for f in Terms._fields if f != "criteria")

    def canonical(self, design):
        """The design a report shows for ``design`` ``(d,)``, a float64 NumPy array: for the 2R
        spaces the links ordered ``L1 >= L2`` (the reward is symmetric in them)."""
        design = np.array(design, np.float64)
        if design[1] > design[0]:
            design[[0, 1]] = design[[1, 0]]
        return design

    @property
    def effective_dims(self) -> tuple[int, ...]:
        """The action coordinates the reward depends on (default: all of them). Grid search and
        Bayesian optimisation search only these and hold the others at 0."""
        return tuple(range(self.dim))

    def units_per_action(self, dtype) -> jax.Array:
        """Physical units of each design parameter per action unit, shape ``(dim,)`` (the
        derivative of the design parameter with respect to its action). Default: 1 (the design
        is in action units)."""
        return jnp.ones((self.dim,), dtype)

    def length_scale(self):
        """A length scale in action units for a model of the reward (Bayesian optimisation's RBF
        kernel): the paper's 0.12 rad of phi as the same fraction of each coordinate's range as on
        the circle's phi space with ``eps = 1e-3``, ``0.12 / (pi/4 - 1e-3)`` = 0.15298."""
        return PAPER_LENGTHSCALE_PHI / (math.pi / 4 - 1e-3)

    def _check_action(self, action):
        if jnp.shape(action)[-1:] != (self.dim,):
            raise ValueError(
                f"action must have shape (..., {self.dim}) for {type(self).__name__}, got shape {jnp.shape(action)}"
            )
        return jnp.asarray(action)


@struct.dataclass(eq=False)
class BoxSpace(Space):
    """The tanh box: ``design = low + (action + 1) / 2 * (high - low)``, component-wise.

    The reward of a 2R design does not depend on theta2 (see :mod:`jaxmorph.reward`), so the
    effective coordinates are the two link lengths.
    """

    low: Any = (0.05, 0.05, 0.0)
    high: Any = (0.60, 0.60, np.pi)
    dim: ClassVar[int] = 3

    def __post_init__(self):
        low, high = self.low, self.high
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
        object.__setattr__(self, "low", _f64(low))
        object.__setattr__(self, "high", _f64(high))

    supports_criteria: ClassVar[bool] = True  # through the general 2R pipeline (Problem.terms)

    @property
    def effective_dims(self) -> tuple[int, ...]:
        return (0, 1)

    def units_per_action(self, dtype):
        """Half the range of each component: ``(high - low) / 2``."""
        return 0.5 * (jnp.asarray(self.high, dtype) - jnp.asarray(self.low, dtype))

    def to_design(self, action):
        a = self._check_action(action)
        return self.low + 0.5 * (a + 1.0) * (self.high - self.low)

    def from_design(self, design):
        d = jnp.asarray(design)
        return 2.0 * (d - self.low) / (self.high - self.low) - 1.0


@struct.dataclass(eq=False)
class PhiSpace(Space):
    """The circle's phi space with radius ``radius`` and margin ``eps`` (radians)."""

    radius: Any = 0.40
    eps: Any = 1e-3
    dim: ClassVar[int] = 1

    def __post_init__(self):
        _checks.check_positive_finite("radius", self.radius)
        _checks.check_positive_finite("eps", self.eps)
        if _checks.is_concrete(self.eps) and not float(self.eps) < np.pi / 4:
            raise ValueError(f"eps must be < pi/4, got {self.eps!r}")
        object.__setattr__(self, "radius", _f64(self.radius))
        object.__setattr__(self, "eps", _f64(self.eps))

    def units_per_action(self, dtype):
        """Radians of phi per action unit, ``pi/4 - eps``."""
        return jnp.reshape(jnp.pi / 4 - jnp.asarray(self.eps, dtype), (1,))

    def length_scale(self):
        """The paper's 0.12 rad of phi in action units, ``0.12 / (pi/4 - eps)`` (0.15298 for
        ``eps = 1e-3``)."""
        return PAPER_LENGTHSCALE_PHI / (jnp.pi / 4 - self.eps)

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

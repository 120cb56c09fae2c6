"""Particle swarm optimisation (global-best PSO, Kennedy & Eberhart 1995), fully jitted.

Each particle ``i`` keeps a position ``x_i``, a velocity ``v_i`` and its personal best ``p_i``; the
swarm keeps the global best ``g``. One iteration, with fresh ``r1, r2 ~ U[0, 1]`` per particle
and coordinate::

    v <- w v + c1 r1 (p - x) + c2 r2 (g - x)
    x <- clip(x + v, -1, 1)

then the swarm is evaluated and ``p`` and ``g`` updated (synchronously, after the whole swarm).

Paper settings (Appendix B): 30 particles, 120 iterations, ``w = 0.72``, ``c1 = c2 = 1.49``,
positions uniform in the bounds, velocities ``U[-0.05, 0.05]``, positions clipped to the bounds.
The initial swarm is evaluated too, so the paper's budget is ``30 + 120 x 30 = 3630``.

**One evaluation site.** ``init`` draws the swarm and evaluates nothing; each ``step`` evaluates
the swarm it holds, updates ``p`` and ``g``, then moves the swarm (the move after the last
evaluation is never evaluated). So the initial swarm is the first step's, and the reward is
compiled once into a run's program, not twice (about a fifth less compile time). The swarm is
evaluated padded to whole panels of the reward's vector-matrix product
(:func:`~jaxmorph.methods.core.evaluate_in_panels`: 32 designs for 30 particles), so a seed's run
is the same bits alone or among other seeds. The
arithmetic and the random numbers are those of the textbook order above: step ``i``'s move uses
the driver's key ``i``, as iteration ``i + 1`` did (a split key's first ``n`` keys do not depend on
how many are split).

**Units.** Positions live in the action box ``[-1, 1]^dim``. The paper states the initial velocity
in the units of its parameter (phi in radians), so by default (``velocity_units="physical"``)
``init_velocity`` is in the physical units of the design space and is converted to action units by
dividing by the space's half-range per action unit:

* :class:`~jaxmorph.spaces.PhiSpace`: ``phi = pi/4 + (pi/4 - eps) u``, so 0.05 rad is
  ``0.05 / (pi/4 - eps)`` = 0.0638 action units;
* :class:`~jaxmorph.spaces.BoxSpace`: component ``j`` spans ``(high_j - low_j) / 2`` per action
  unit: 0.05 m is 0.182 action units for ``L1`` and ``L2`` (range 0.55 m) and 0.05 rad is 0.0318
  action units for ``theta2`` (range pi);
* any other space: what its :meth:`~jaxmorph.spaces.Space.units_per_action` says (by default
  no conversion: action units).

``velocity_units="action"`` takes ``init_velocity`` in action units directly.

The recommendation (GREEDY) is the global best ``g``, which is BEST: the method leaves it to the
driver (``recommend=None``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp

from jaxmorph import _checks, _random
from jaxmorph.methods.core import Evals, Method, evaluate_in_panels, keep_best, nan_to_neginf
from jaxmorph.methods.registry import register

__all__ = ["PSOConfig", "PSOState", "build"]

VELOCITY_UNITS = ("physical", "action")


@struct.dataclass
class PSOConfig:
    """PSO settings; the defaults are the paper's (Appendix B). ``inertia``, ``c1``, ``c2`` and
    ``init_velocity`` are pytree leaves (a :func:`~jaxmorph.methods.sweep` can vmap over them);
    the other fields are static.

    Args:
      n_particles: swarm size; each iteration costs ``n_particles`` evaluations.
      iterations: default number of iterations after the initial swarm; the default budget is
        ``n_particles * (iterations + 1)``.
      inertia: ``w``, the inertia weight.
      c1: cognitive coefficient (pull towards the particle's own best).
      c2: social coefficient (pull towards the swarm's best).
      init_velocity: initial velocities are ``U[-init_velocity, init_velocity]`` per coordinate.
      velocity_units: ``"physical"`` (``init_velocity`` in the design space's units: radians of
        phi, metres of link length, radians of theta2) or ``"action"`` (action units).
    """

    n_particles: int = struct.field(pytree_node=False, default=30)
    iterations: int = struct.field(pytree_node=False, default=120)
    inertia: float = 0.72
    c1: float = 1.49
    c2: float = 1.49
    init_velocity: float = 0.05
    velocity_units: str = struct.field(pytree_node=False, default="physical")

    def __post_init__(self):
        _checks.check_int("n_particles", self.n_particles)
        _checks.check_int("iterations", self.iterations)
        for name in ("inertia", "c1", "c2", "init_velocity"):
            value = getattr(self, name)
            if not _checks.is_concrete(value):  # traced (a sweep) or a placeholder (unflatten)
                continue
            _checks.check_real_type(name, value)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        _checks.check_choice("velocity_units", self.velocity_units, VELOCITY_UNITS)


class PSOState(NamedTuple):
    """The swarm (a pytree)."""

    x: jax.Array  #: ``(P, n)`` positions
    v: jax.Array  #: ``(P, n)`` velocities
    p_x: jax.Array  #: ``(P, n)`` personal best positions
    p_r: jax.Array  #: ``(P,)`` personal best rewards
    g_x: jax.Array  #: ``(n,)`` global best position
    g_r: jax.Array  #: ``()`` global best reward


def build(config: PSOConfig) -> Method:
    """The PSO :class:`~jaxmorph.methods.core.Method` for ``config``."""
    n_p = config.n_particles

    def init(key, problem):
        n, dtype = problem.dim, jnp.result_type(float)
        k_x, k_v = _random.split(key)
        x = _random.uniform(k_x, (n_p, n), dtype, minval=-1.0, maxval=1.0)
        v_max = jnp.full((n,), config.init_velocity, dtype)
        if config.velocity_units == "physical":
            v_max = v_max / problem.space.units_per_action(dtype)
        v = _random.uniform(k_v, (n_p, n), dtype, minval=-1.0, maxval=1.0) * v_max
        none = jnp.full((n_p,), -jnp.inf, dtype)  # no personal best yet: the first step sets them
        return PSOState(x, v, x, none, x[0], none[0]), Evals(x[:0], none[:0])

    def step(state, key, problem):
        dtype = state.x.dtype
        # evaluate the swarm as it stands, then update the bests (synchronously)
        rewards = evaluate_in_panels(problem, state.x)  # a seed's rewards whatever the batch
        r = nan_to_neginf(rewards).astype(dtype)
        improved = r > state.p_r
        p_x = jnp.where(improved[:, None], state.x, state.p_x)
        p_r = jnp.where(improved, r, state.p_r)
        g_x, g_r = keep_best(p_x, p_r, state.g_x, state.g_r)  # the best personal best, if better
        # then move it, for the next step to evaluate
        k1, k2 = _random.split(key)
        r1 = _random.uniform(k1, state.x.shape, dtype)
        r2 = _random.uniform(k2, state.x.shape, dtype)
        v = (
            config.inertia * state.v
            + config.c1 * r1 * (p_x - state.x)
            + config.c2 * r2 * (g_x[None, :] - state.x)
        )
        x = jnp.clip(state.x + v, -1.0, 1.0)
        return PSOState(x, v, p_x, p_r, g_x, g_r), Evals(state.x, rewards)

    budget = n_p * (config.iterations + 1)
    # no recommendation of its own: the global best g is the driver's BEST (the same point, found
    # by the same strict improvements), so GREEDY is BEST and needs no evaluation
    return Method("pso", init, step, None, n_p, 0, budget, config)


register("pso", PSOConfig, build)

"""Gradient-based search on the differentiable reward: L-BFGS with a line search, or Adam (optax).

The paper never tries these, but the reward is differentiable almost everywhere (see
:mod:`jaxmorph.reward`), so a quasi-Newton method can climb it directly from the centre of the box
(evaluations to the optimum: docs/benchmarks.md).

Parameterisation. The method works on an unconstrained ``z`` and evaluates ``action = tanh(z)``:
the paper's tanh box, so every iterate is a valid design and no projection is needed (the paper's
optima lie well inside the box; a design exactly on a bound is reached only as ``z -> +-inf``).
``z = 0`` is the centre of the box.

Evaluation counting. One evaluation is one call of ``jax.value_and_grad`` of the reward at one
point (the exact reward at that point comes out of the same call; see ``temperature``). Every
``step`` makes exactly ``n_starts`` evaluations, one per start, and every one of them is a real
call whose action and reward are returned to the driver:

* ``"adam"``: evaluate the gradient at the current iterate, take one optax Adam step.
* ``"lbfgs"``: the line search is written as a state machine so that each step is one trial point.
  A step evaluates ``z + alpha d``; if the Armijo condition
  ``f(z + alpha d) <= f(z) + c1 alpha <grad f(z), d>`` holds (``f = -reward``) the point is
  accepted, the L-BFGS memory is updated with it and a new direction is computed by
  :func:`optax.scale_by_lbfgs` (two-loop recursion; ``alpha`` restarts at 1); otherwise ``alpha``
  shrinks by safeguarded quadratic interpolation (to within ``[0.1, 0.5] x alpha``). ``optax.lbfgs``
  itself is not used because its zoom line search runs a ``while_loop`` of a data-dependent number
  of evaluations inside one update, which cannot fit a step of a fixed number of evaluations.
  Curvature pairs with ``<s, y> <= 0`` (a kink of the band penalty, a coverage jump) are not stored:
  the memory is reset and the next direction is the scaled steepest ascent. ``init`` evaluates the
  starting points (``n_starts`` evaluations).

Non-smoothness. The reward is piecewise smooth: the band penalty has kinks where ``r_min = b`` or
``r_max = a`` and the exact coverage jumps as ``r_min`` or ``r_max`` cross a sample radius (its
gradient is zero elsewhere). ``temperature`` (metres) replaces the coverage indicator by its
sigmoid relaxation *for the gradient and the line search only*; the rewards reported to the driver
(BEST, the curve, GREEDY) are always the exact reward of the problem given, computed at the same
point in the same evaluation. The relaxation helps from starts far from the optimum (an arm that
is too short sees no gradient towards more coverage), and biases the converged point by a term
that vanishes with ``temperature`` (it is negligible when the optimum has full coverage with a
margin of many temperatures, as on the paper's problems). The default is ``None``: the exact
reward, no bias on any task (what a temperature changes from random starts: docs/methods.md). The
theta2 coordinate of the box never enters the reward: its gradient is exactly zero and it stays at
its start.

Precision. In float32 the reward is resolved to about 1e-7 (an ulp near the optimum), which bounds
the gap as measured in float32; after convergence the line search keeps evaluating (and
rejecting) points near the optimum.

Recommendation (GREEDY): none of its own, so the driver's BEST, the best point evaluated (by the
exact reward) over all starts.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import optax

from jaxmorph import _checks, _random
from jaxmorph.methods.core import Evals, Method
from jaxmorph.methods.registry import register

__all__ = ["GradientConfig", "build", "OPTIMIZERS", "STARTS"]

OPTIMIZERS = ("lbfgs", "adam")
STARTS = ("center", "random")

#: Random starts are drawn uniformly from the box shrunk by this factor (so atanh stays finite).
_START_SHRINK = 0.95


@struct.dataclass
class GradientConfig:
    """Settings of gradient-based search. ``learning_rate``, ``armijo`` and ``temperature`` are
    pytree leaves (a :func:`~jaxmorph.methods.sweep` can vmap over them); the other fields are
    static.

    Args:
      optimizer: ``"lbfgs"`` (L-BFGS with an Armijo backtracking line search, default) or
        ``"adam"`` (optax Adam with a fixed learning rate).
      n_starts: independent starts, vmapped; each step makes one evaluation per start.
      start: ``"center"``: the first start is the centre of the box (action 0) and any further
        starts are random; ``"random"``: every start is random. Random starts are uniform on
        ``[-0.95, 0.95]^dim`` (drawn from the key; the margin keeps ``atanh`` finite).
      budget: default evaluations per seed (all starts together).
      learning_rate: Adam's step size in ``z`` units (Adam only).
      memory_size: L-BFGS memory (pairs kept).
      armijo: the sufficient-increase constant ``c1`` of the line search, in ``(0, 1)``.
      temperature: ``None`` (exact reward everywhere) or a positive coverage-relaxation temperature
        in metres used for the gradient and the line search (see the module docstring).
    """

    optimizer: str = struct.field(pytree_node=False, default="lbfgs")
    n_starts: int = struct.field(pytree_node=False, default=1)
    start: str = struct.field(pytree_node=False, default="center")
    budget: int = struct.field(pytree_node=False, default=60)
    learning_rate: float = 0.05
    memory_size: int = struct.field(pytree_node=False, default=10)
    armijo: float = 1e-4
    temperature: float | None = None

    def __post_init__(self):
        _checks.check_choice("optimizer", self.optimizer, OPTIMIZERS)
        _checks.check_choice("start", self.start, STARTS)
        _checks.check_int("n_starts", self.n_starts)
        _checks.check_int("budget", self.budget)
        _checks.check_int("memory_size", self.memory_size)
        _checks.check_positive_finite("learning_rate", self.learning_rate)
        _checks.check_positive_finite("armijo", self.armijo)
        if _checks.is_concrete(self.armijo) and not float(self.armijo) < 1.0:
            raise ValueError(f"armijo must be in (0, 1), got {self.armijo!r}")
        if self.temperature is not None:
            _checks.check_positive_finite("temperature", self.temperature)


class _Point(NamedTuple):
    """One reward-and-gradient evaluation at ``z``."""

    action: jax.Array  # tanh(z)
    reward: jax.Array  # the exact reward (reported to the driver)
    loss: jax.Array  # the minimised objective: minus the (possibly relaxed) reward
    grad: jax.Array  # d loss / d z


def _evaluator(config: GradientConfig, problem):
    """``z -> _Point``: one call of value_and_grad (plus the exact reward at the same point)."""
    smooth = problem if config.temperature is None else problem.replace(temperature=config.temperature)

    def loss_fn(z):
        return -smooth(jnp.tanh(z))

    def evaluate(z):
        loss, grad = jax.value_and_grad(loss_fn)(z)
        action = jnp.tanh(z)
        reward = -loss if config.temperature is None else problem(action)
        return _Point(action, reward, loss, grad)

    return evaluate


def _starts(config: GradientConfig, key, dim: int, dtype):
    u = _random.uniform(key, (config.n_starts, dim), dtype, -_START_SHRINK, _START_SHRINK)
    if config.start == "center":
        u = u.at[0].set(0.0)
    return jnp.arctanh(u)


# ----------------------------------------------------------------------------------------------
# L-BFGS: one trial point of the line search per step
# ----------------------------------------------------------------------------------------------


class _LBFGSState(NamedTuple):
    z: jax.Array  # accepted iterate
    loss: jax.Array
    grad: jax.Array
    direction: jax.Array  # descent direction of the loss at z
    alpha: jax.Array  # next trial step
    memory: Any  # optax ScaleByLBFGSState


def _lbfgs_fns(config: GradientConfig):
    lbfgs = optax.scale_by_lbfgs(memory_size=config.memory_size)

    def fresh(grad, z):
        """The memory right after a reset at ``(z, grad)`` and its (scaled steepest) direction.

        Equal to ``lbfgs.update(grad, lbfgs.init(z), z)``: with an empty memory optax returns
        ``grad * min(1, 1 / |grad|)``.
        """
        memory = lbfgs.init(z)._replace(count=jnp.ones((), jnp.int32), params=z, updates=grad)
        return -grad * jnp.minimum(1.0, 1.0 / jnp.linalg.norm(grad)), memory

    def direction(grad, memory, z):
        """A descent direction at ``z`` and the memory updated with ``(z, grad)``."""
        d, memory = lbfgs.update(grad, memory, z)
        d = -d
        # Guard: fall back to the scaled steepest descent if rounding broke descent.
        ok = jnp.all(jnp.isfinite(d)) & (jnp.vdot(d, grad) < 0)
        d_f, memory_f = fresh(grad, z)
        return jnp.where(ok, d, d_f), jax.tree.map(lambda a, b: jnp.where(ok, a, b), memory, memory_f)

    def init(p: _Point, z) -> _LBFGSState:
        d, memory = fresh(p.grad, z)
        return _LBFGSState(z, p.loss, p.grad, d, jnp.ones((), z.dtype), memory)

    def tell(s: _LBFGSState, zt, p: _Point) -> _LBFGSState:
        slope = jnp.vdot(s.grad, s.direction)  # < 0
        accept = jnp.isfinite(p.loss) & (p.loss <= s.loss + config.armijo * s.alpha * slope)

        # Rejected: shrink alpha by safeguarded quadratic interpolation of the loss along d.
        denom = 2.0 * (p.loss - s.loss - slope * s.alpha)
        a_q = -slope * s.alpha**2 / jnp.where(denom > 0, denom, 1.0)
        a_q = jnp.where((denom > 0) & jnp.isfinite(a_q), a_q, 0.1 * s.alpha)
        alpha_rej = jnp.clip(a_q, 0.1 * s.alpha, 0.5 * s.alpha)
        # A line search that shrinks to nothing restarts from the scaled steepest descent.
        eps = jnp.finfo(zt.dtype).eps
        reset = ~accept & (
            alpha_rej * jnp.linalg.norm(s.direction) < 1e3 * eps * (1.0 + jnp.linalg.norm(s.z))
        )

        # Accepted: store the pair (z_t - z, g_t - g) if its curvature is positive (else reset the
        # memory) and compute the next direction at z_t. Reset: a fresh memory at the current z.
        sy = jnp.vdot(zt - s.z, p.grad - s.grad)
        zn = jnp.where(accept, zt, s.z)
        gn = jnp.where(accept, p.grad, s.grad)
        keep = accept & (sy > 0)
        memory_in = jax.tree.map(lambda a, b: jnp.where(keep, a, b), s.memory, lbfgs.init(zn))
        d_new, memory_new = direction(gn, memory_in, zn)

        moved = accept | reset
        one = jnp.ones((), zt.dtype)
        return _LBFGSState(
            z=zn,
            loss=jnp.where(accept, p.loss, s.loss),
            grad=gn,
            direction=jnp.where(moved, d_new, s.direction),
            alpha=jnp.where(moved, one, alpha_rej),
            memory=jax.tree.map(lambda a, b: jnp.where(moved, a, b), memory_new, s.memory),
        )

    return init, tell


# ----------------------------------------------------------------------------------------------
# The method
# ----------------------------------------------------------------------------------------------


def build(config: GradientConfig) -> Method:
    """The :class:`~jaxmorph.methods.core.Method` for ``config``."""
    lb_init, lb_tell = _lbfgs_fns(config)
    adam = optax.adam(config.learning_rate)

    def init(key, problem):
        dtype = jnp.result_type(float)
        z0 = _starts(config, key, problem.dim, dtype)
        if config.optimizer == "adam":
            state = {"z": z0, "opt": jax.vmap(adam.init)(z0)}
            return state, Evals(jnp.zeros((0, problem.dim), dtype), jnp.zeros((0,), dtype))
        p = jax.vmap(_evaluator(config, problem))(z0)
        return jax.vmap(lb_init)(p, z0), Evals(p.action, p.reward)

    def step(state, key, problem):
        evaluate = _evaluator(config, problem)
        if config.optimizer == "adam":

            def one(z, opt):
                p = evaluate(z)
                updates, opt = adam.update(p.grad, opt, z)
                return p, optax.apply_updates(z, updates), opt

            p, z, opt = jax.vmap(one)(state["z"], state["opt"])
            return {"z": z, "opt": opt}, Evals(p.action, p.reward)

        def one(s):
            zt = s.z + s.alpha * s.direction  # the line search's trial point
            p = evaluate(zt)
            return lb_tell(s, zt, p), p

        opt, p = jax.vmap(one)(state)
        return opt, Evals(p.action, p.reward)

    init_evals = config.n_starts if config.optimizer == "lbfgs" else 0
    return Method(
        name="gradient",
        init=init,
        step=step,
        evals_per_step=config.n_starts,
        init_evals=init_evals,
        default_budget=config.budget,
        config=config,
    )


register("gradient", GradientConfig, build)

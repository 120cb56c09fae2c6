"""Learning a designer: a network from task parameters to a design, trained through the reward.

The reward is differentiable in the design (:mod:`jaxmorph.reward`), so a network ``f_theta`` from
a task's parameters to a design can be trained by gradient ascent on the reward itself, averaged
over tasks drawn from a distribution::

    theta* = argmax_theta  E_{task ~ family} [ reward(task, f_theta(task)) ]

No critic, no policy gradient: every step draws ``batch`` fresh tasks, evaluates the reward of the
network's designs on them and follows ``d reward / d theta`` by the chain rule through the reward.
Once trained, the **designer** answers a new task with one forward pass: zero reward evaluations.

The pieces:

* a **family** (:class:`EllipseFamily`, :class:`RectangleFamily`, :class:`CircleFamily`) is a
  distribution over tasks: each size parameter and each centre coordinate uniform on its own range
  (a range ``(v, v)`` or a bare number holds it fixed). ``family.sample(key, n)`` draws a task pool
  (a batched task, :mod:`jaxmorph.contextual`); ``family.features(task)`` maps a task's parameters
  to ``[-1, 1]`` over the family's ranges, the network's input;
* :class:`OrderedSpace`: the paper's box with the L1 <-> L2 symmetry quotiented out
  (``L1 >= L2``). The reward is symmetric in the links, so every task has two mirror optima; a
  smooth network over a family must pick one mirror everywhere, and a network that picks L1 > L2
  in one part of the family and L1 < L2 in another proposes L1 ~ L2 on the seam between them. In
  the ordered space each task has one optimum. The default space;
* :func:`amortize` trains the network and returns an :class:`Amortized`: the :class:`Designer`
  (a pytree: its parameters, the family and the space; ``designer(task)`` is a pure function,
  jit- and vmap-able, of a task or a task pool), the training curve and the evaluations spent;
* :func:`warm_lbfgs`: the library's L-BFGS (:mod:`jaxmorph.methods.gradient`, the same line search
  and the same evaluation count) started from any action, e.g. a designer's answer.

Training. The network's outputs are clipped to the space's ``[-1, 1]`` actions, so every design
is valid and a design on a bound is reached exactly (the gradient passes straight through the clip,
and a small restoring term keeps an output near the bound it exceeds); ``output="tanh"`` maps them
by ``tanh`` instead (a sigmoid into each design bound, which reaches a bound only in the limit). Adam with a warm-up and a cosine decay
of the learning rate to ``lr * final_lr_ratio``, in the active precision (float32 by default);
then an optional fine-tuning phase at a small constant learning rate on larger batches, which
removes the jitter that sampling noise leaves in the weights. The designer's answers are scored
in float64 (:func:`jaxmorph.ground_truth.score`) against each task's own optimum.

Where the optimum moves discontinuously across a family (two regimes of design whose rewards cross),
gradient ascent only moves each task's answer locally: the designer measured in ``docs/amortize.md``
follows one regime across the whole family, exact where that regime is the best and short of the
optimum by the regimes' difference where the other one is.
"""

from __future__ import annotations

import time
from functools import partial
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph import _struct as struct
from jaxmorph.kinematics import MAX_LENGTH, MIN_LENGTH
from jaxmorph.problem import Problem
from jaxmorph.reward import REWARD_KINDS, Weights
from jaxmorph.spaces import BoxSpace, Space, _f64
from jaxmorph.tasks import Circle, Ellipse, Rectangle, Task

__all__ = [
    "Family", "EllipseFamily", "RectangleFamily", "CircleFamily", "OrderedSpace", "Designer", "Amortized",
    "amortize", "loss", "warm_lbfgs", "evals_to_gap", "SPACES", "OUTPUTS",
]

#: Names accepted by :func:`amortize`'s ``space``.
SPACES = ("ordered", "box")


# ----------------------------------------------------------------------------------------------
# Families: distributions over tasks
# ----------------------------------------------------------------------------------------------
def _range(owner: str, name: str, value, positive: bool) -> tuple[float, float]:
    """``value`` as a checked ``(low, high)``: a bare number is ``(v, v)``."""
    arr = np.asarray(value, dtype=object)
    if arr.ndim == 0:
        value = (value, value)
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: {name} must be a number or (low, high), got {value!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
        raise ValueError(f"{owner}: {name} must be (low, high) with finite low <= high, got {value!r}")
    if positive and not (MIN_LENGTH <= lo and hi <= MAX_LENGTH):
        raise ValueError(f"{owner}: {name} must lie in [{MIN_LENGTH:g}, {MAX_LENGTH:g}] m (a task size), got "
                         f"{value!r}")
    return lo, hi


class Family:
    """Base class of task families: each of ``params`` uniform on its range, independently.

    Subclasses name their task class and its size fields; every family also has ``center_x`` and
    ``center_y`` ranges (default ``0``: a task centred at the base, whose symmetric radii the reward
    compresses). Families are static pytree dataclasses (hashable; no leaves).
    """

    task_class: ClassVar[type] = Task
    size_fields: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self):
        owner = type(self).__name__
        for name in self.size_fields:
            object.__setattr__(self, name, _range(owner, name, getattr(self, name), positive=True))
        for name in ("center_x", "center_y"):
            object.__setattr__(self, name, _range(owner, name, getattr(self, name), positive=False))

    @property
    def params(self) -> tuple[str, ...]:
        """Names of the parameters, in the order of :meth:`features`."""
        return self.size_fields + ("center_x", "center_y")

    @property
    def ranges(self) -> dict[str, tuple[float, float]]:
        """``{parameter: (low, high)}``."""
        return {name: getattr(self, name) for name in self.params}

    @property
    def centred(self) -> bool:
        """Whether every task of the family is centred at the base."""
        return self.center_x == (0.0, 0.0) and self.center_y == (0.0, 0.0)

    def task(self, values) -> Task:
        """The task(s) of parameter values ``(..., len(params))`` (in :attr:`params` order)."""
        values = jnp.asarray(values)
        if values.shape[-1:] != (len(self.params),):
            raise ValueError(f"values must have shape (..., {len(self.params)}) for {self.params}, got "
                             f"{values.shape}")
        k = len(self.size_fields)
        sizes = {name: values[..., i] for i, name in enumerate(self.size_fields)}
        center = None if self.centred else values[..., k:k + 2]
        return self.task_class(**sizes, center=center)

    def sample(self, key: jax.Array, n: int) -> Task:
        """A pool of ``n`` tasks (batch shape ``(n,)``), every parameter uniform on its range."""
        n = _checks.check_int("n", n)
        lo, hi = (jnp.asarray(v, jnp.result_type(float)) for v in zip(*self.ranges.values()))
        u = jax.random.uniform(key, (n, len(self.params)), lo.dtype)
        return self.task(lo + u * (hi - lo))

    def values(self, task: Task) -> jax.Array:
        """The parameter values ``(..., len(params))`` of task(s) ``task``."""
        if not isinstance(task, self.task_class):
            raise TypeError(f"{type(self).__name__} describes {self.task_class.__name__} tasks, got a "
                            f"{type(task).__name__}")
        shape = tuple(task.batch_shape)
        cols = [jnp.broadcast_to(jnp.asarray(getattr(task, f)), shape) for f in self.size_fields]
        dtype = jnp.result_type(*cols)
        c = jnp.zeros(shape + (2,), dtype) if task.center is None else jnp.broadcast_to(task.center, shape + (2,))
        return jnp.concatenate([jnp.stack(cols, -1).astype(dtype), jnp.asarray(c, dtype)], -1)

    def features(self, task: Task) -> jax.Array:
        """The network's input: each parameter mapped linearly from its range to ``[-1, 1]``
        (a fixed parameter to 0), shape ``batch_shape + (len(params),)``."""
        v = self.values(task)
        lo, hi = (np.asarray(x, np.float64) for x in zip(*self.ranges.values()))
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        scale = np.where(half > 0, 1.0 / np.where(half > 0, half, 1.0), 0.0)
        return (v - mid.astype(v.dtype)) * scale.astype(v.dtype)


def _family(cls):
    cls = struct.dataclass(cls, eq=True)
    return cls


@_family
class EllipseFamily(Family):
    """Ellipses with ``a``, ``b`` (metres) and centre coordinates uniform on their ranges.

    Default: the contextual benchmark's ``a in [0.30, 0.50]``, ``b in [0.15, 0.30]``, centred.
    """

    a: Any = struct.field(pytree_node=False, default=(0.30, 0.50))
    b: Any = struct.field(pytree_node=False, default=(0.15, 0.30))
    center_x: Any = struct.field(pytree_node=False, default=0.0)
    center_y: Any = struct.field(pytree_node=False, default=0.0)
    task_class: ClassVar[type] = Ellipse
    size_fields: ClassVar[tuple[str, ...]] = ("a", "b")


@_family
class RectangleFamily(Family):
    """Rectangles with ``width``, ``height`` (metres) and centre coordinates uniform on their ranges.

    Default: around the paper's 0.70 x 0.40 m rectangle, ``width in [0.55, 0.85]``,
    ``height in [0.30, 0.50]``, centred.
    """

    width: Any = struct.field(pytree_node=False, default=(0.55, 0.85))
    height: Any = struct.field(pytree_node=False, default=(0.30, 0.50))
    center_x: Any = struct.field(pytree_node=False, default=0.0)
    center_y: Any = struct.field(pytree_node=False, default=0.0)
    task_class: ClassVar[type] = Rectangle
    size_fields: ClassVar[tuple[str, ...]] = ("width", "height")


@_family
class CircleFamily(Family):
    """Circles with ``radius`` (metres) and centre coordinates uniform on their ranges.

    Default: ``radius in [0.30, 0.50]`` around the paper's 0.40 m, centred.
    """

    radius: Any = struct.field(pytree_node=False, default=(0.30, 0.50))
    center_x: Any = struct.field(pytree_node=False, default=0.0)
    center_y: Any = struct.field(pytree_node=False, default=0.0)
    task_class: ClassVar[type] = Circle
    size_fields: ClassVar[tuple[str, ...]] = ("radius",)


# ----------------------------------------------------------------------------------------------
# The ordered space: the paper's box with L1 >= L2
# ----------------------------------------------------------------------------------------------
@struct.dataclass(eq=False)
class OrderedSpace(Space):
    """The box ``[low, high]^2 x [0, pi]`` of two link lengths and theta2, with ``L1 >= L2``:

    ``L1 = low + (u0 + 1)/2 (high - low)``, ``L2 = low + (u1 + 1)/2 (L1 - low)``,
    ``theta2 = (u2 + 1)/2 pi``. The same designs as :class:`~jaxmorph.spaces.BoxSpace` up to the
    link swap (a symmetry of the paper's reward), so the same optimum value, but one optimum per
    task. ``from_design`` orders the links first.
    """

    low: Any = 0.05
    high: Any = 0.60
    dim: ClassVar[int] = 3

    def __post_init__(self):
        if _checks.is_concrete((self.low, self.high)):
            _checks.check_positive_finite("low", self.low)
            _checks.check_positive_finite("high", self.high)
            if not float(self.high) > float(self.low):
                raise ValueError(f"high must exceed low, got low={self.low!r}, high={self.high!r}")
        object.__setattr__(self, "low", _f64(self.low))
        object.__setattr__(self, "high", _f64(self.high))

    @property
    def effective_dims(self) -> tuple[int, ...]:
        return (0, 1)

    def units_per_action(self, dtype):
        half = 0.5 * (jnp.asarray(self.high, dtype) - jnp.asarray(self.low, dtype))
        return jnp.stack([half, half, jnp.asarray(jnp.pi / 2, dtype)])

    def to_design(self, action):
        a = self._check_action(action)
        hi = self.low + 0.5 * (a[..., 0] + 1.0) * (self.high - self.low)
        lo = self.low + 0.5 * (a[..., 1] + 1.0) * (hi - self.low)
        return jnp.stack([hi, lo, 0.5 * (a[..., 2] + 1.0) * jnp.pi], axis=-1)

    def from_design(self, design):
        d = jnp.asarray(design)
        l1, l2 = jnp.maximum(d[..., 0], d[..., 1]), jnp.minimum(d[..., 0], d[..., 1])
        u0 = 2.0 * (l1 - self.low) / (self.high - self.low) - 1.0
        u1 = 2.0 * (l2 - self.low) / jnp.where(l1 > self.low, l1 - self.low, 1.0) - 1.0
        return jnp.stack([u0, u1, 2.0 * d[..., 2] / jnp.pi - 1.0], axis=-1)


#: Output maps from the network's outputs to actions: ``"clip"`` (clipped to ``[-1, 1]``; designs on
#: a bound are reached exactly) and ``"tanh"`` (a sigmoid into the bounds; a bound only in the limit).
OUTPUTS = ("clip", "tanh")


def _output_map(output, o):
    return jnp.clip(o, -1.0, 1.0) if output == "clip" else jnp.tanh(o)


def _train_action(output, o):
    """The action of outputs ``o`` for training and the restoring term's excess ``o - clip(o)``.

    ``"clip"``: the forward value is ``clip(o, -1, 1)``, the gradient the identity (the reward's
    gradient at the clipped action passed straight to ``o``, a first-order continuation of the reward
    beyond the bound); with the quadratic restoring term on the excess, a task whose optimum lies on a
    bound puts its output a little beyond it, so its design is exactly on the bound while the other
    coordinates get the exact gradient of the reward there.
    """
    if output == "tanh":
        return jnp.tanh(o), jnp.zeros_like(o)
    c = jnp.clip(o, -1.0, 1.0)
    return o + jax.lax.stop_gradient(c - o), o - jax.lax.stop_gradient(c)


def _space(space) -> Space:
    if isinstance(space, Space):
        return space
    _checks.check_choice("space", space, SPACES)
    return OrderedSpace() if space == "ordered" else BoxSpace()


# ----------------------------------------------------------------------------------------------
# The designer
# ----------------------------------------------------------------------------------------------
def _mlp(widths, out):
    import flax.linen as nn

    from jaxmorph.methods.nets import MLP

    return MLP(tuple(widths), out, nn.tanh)


@struct.dataclass(eq=False)
class Designer:
    """A trained designer: ``designer(task)`` is the design ``(..., 3)`` for task(s) ``task``.

    A pytree (its parameters are the leaves; the family, the widths and the space's class are
    structure), so ``jax.jit(lambda d, t: d(t))(designer, tasks)`` compiles once per task shape and
    ``jax.vmap`` maps it over tasks. No reward is evaluated.

    Attributes:
      params: the network's parameters (flax ``{"params": ...}``).
      family: the :class:`Family` it was trained on (its ranges scale the input).
      space: the design space its outputs live in.
      widths: hidden widths of the network.
    """

    params: Any
    space: Space
    family: Family = struct.field(pytree_node=False, default=None)
    widths: tuple = struct.field(pytree_node=False, default=(64, 64))
    output: str = struct.field(pytree_node=False, default="clip")

    def raw(self, task: Task) -> jax.Array:
        """The network's outputs ``(..., space.dim)`` for task(s) ``task`` (before the output map)."""
        x = self.family.features(task)
        x = x.astype(jnp.result_type(float, *jax.tree_util.tree_leaves(self.params)))
        return _mlp(self.widths, self.space.dim).apply(self.params, x)

    def action(self, task: Task) -> jax.Array:
        """The action ``(..., space.dim)`` in ``[-1, 1]`` of :attr:`space` for task(s) ``task``."""
        return _output_map(self.output, self.raw(task))

    def __call__(self, task: Task) -> jax.Array:
        """The design ``(L1, L2, theta2)`` for task(s) ``task``, shape ``batch_shape + (3,)``."""
        return self.space.to_design(self.action(task))

    def box_action(self, task: Task, box: BoxSpace | None = None) -> jax.Array:
        """The design as an action of ``box`` (default the paper's :class:`BoxSpace`), for scoring
        with a paper problem or warm-starting a method there."""
        box = BoxSpace() if box is None else box
        return box.from_design(self(task))


class Amortized(NamedTuple):
    """What :func:`amortize` returns.

    Attributes:
      designer: the trained :class:`Designer`.
      curve: ``(steps + finetune_steps,)`` mean reward of the training batch at each step (the
        network's designs before that step's update).
      n_evals: reward evaluations spent in training (one per task per step; each also gives
        the gradient).
      seconds: wall time of the training (compile included).
    """

    designer: Designer
    curve: np.ndarray
    n_evals: int
    seconds: float


_KIND_ALIASES = {"hyb": "hybrid"}


def _problem(family: Family, space: Space, kind, n_points, weights, temperature) -> Problem:
    kind = _KIND_ALIASES.get(kind, kind) if isinstance(kind, str) else kind
    if isinstance(kind, str):
        _checks.check_choice("kind", kind, REWARD_KINDS + tuple(_KIND_ALIASES))
    task = family.sample(jax.random.PRNGKey(0), 2)
    return Problem(task, space, kind=kind, n_points=n_points, weights=weights, temperature=temperature,
                   name=f"{type(family).__name__}")


def amortize(
    family: Family,
    space: str | Space = "ordered",
    kind="hybrid",
    steps: int = 3000,
    batch: int = 256,
    seed: int = 0,
    widths=(64, 64),
    lr: float = 3e-3,
    final_lr_ratio: float = 1e-2,
    warmup: int = 100,
    finetune_steps: int = 1000,
    finetune_batch: int | None = None,
    finetune_lr: float | None = None,
    n_points: int | None = None,
    weights: Weights | None = None,
    temperature: float | None = None,
    output: str = "clip",
    restore: float = 1.0,
) -> Amortized:
    """Train a designer for ``family`` by gradient ascent on the reward averaged over its tasks.

    Args:
      family: an :class:`EllipseFamily`, :class:`RectangleFamily` or :class:`CircleFamily`.
      space: ``"ordered"`` (:class:`OrderedSpace`, default), ``"box"`` (the paper's
        :class:`~jaxmorph.spaces.BoxSpace`) or a :class:`~jaxmorph.spaces.Space` of the 2R reward.
      kind: the reward kind (:data:`~jaxmorph.reward.REWARD_KINDS`; ``"hyb"`` for ``"hybrid"``) or a
        composed reward, as :class:`~jaxmorph.problem.Problem` takes it.
      steps: Adam steps of the main phase; each draws ``batch`` fresh tasks.
      batch: tasks per step.
      seed: the PRNG seed (initial weights and every task drawn).
      widths: hidden widths of the tanh MLP.
      lr: peak learning rate (after ``warmup`` linear steps), decayed by a cosine to
        ``lr * final_lr_ratio`` at the end of the main phase.
      final_lr_ratio: the last learning rate of the main phase over ``lr``.
      warmup: linear warm-up steps.
      finetune_steps: steps of a fine-tuning phase after the main one, at the constant learning
        rate ``finetune_lr`` (default ``lr * final_lr_ratio``) on ``finetune_batch`` tasks per
        step (default ``4 * batch``).
      n_points, weights, temperature: the reward's settings (:class:`~jaxmorph.problem.Problem`).
        ``temperature`` trains on the smooth coverage relaxation; the designer is then scored on
        the exact reward by whoever uses it.
      output: the map from the network's outputs to actions, ``"clip"`` (default) or ``"tanh"``
        (:data:`OUTPUTS`).
      restore: with ``"clip"``, the weight of the restoring term ``restore / 2 * |o - clip(o)|^2``
        (per task, in reward units) that keeps outputs beyond a bound within
        ``|d reward / d action| / restore`` of it.

    Returns:
      An :class:`Amortized` ``(designer, curve, n_evals, seconds)``.
    """
    if not isinstance(family, Family):
        raise TypeError(f"family must be a jaxmorph.designer Family (EllipseFamily, RectangleFamily, CircleFamily), "
                        f"got {family!r}")
    space = _space(space)
    steps = _checks.check_int("steps", steps)
    batch = _checks.check_int("batch", batch)
    seed = _checks.check_int("seed", seed, minimum=0)
    finetune_steps = _checks.check_int("finetune_steps", finetune_steps, minimum=0)
    finetune_batch = 4 * batch if finetune_batch is None else _checks.check_int("finetune_batch", finetune_batch)
    warmup = _checks.check_int("warmup", warmup, minimum=0)
    widths = tuple(widths)
    if not widths or not all(isinstance(w, (int, np.integer)) and not isinstance(w, bool) and w > 0 for w in widths):
        raise ValueError(f"widths must be a non-empty sequence of positive ints, got {widths!r}")
    _checks.check_positive_finite("lr", lr)
    _checks.check_positive_finite("final_lr_ratio", final_lr_ratio)
    if not float(final_lr_ratio) <= 1.0:
        raise ValueError(f"final_lr_ratio must be in (0, 1], got {final_lr_ratio!r}")
    finetune_lr = float(lr) * float(final_lr_ratio) if finetune_lr is None else finetune_lr
    _checks.check_positive_finite("finetune_lr", finetune_lr)
    _checks.check_choice("output", output, OUTPUTS)
    _checks.check_positive_finite("restore", restore)
    problem = _problem(family, space, kind, n_points, weights, temperature)

    t0 = time.perf_counter()
    k_init, k_main, k_fine = jax.random.split(jax.random.PRNGKey(seed), 3)
    designer = _init(k_init, space, family, widths, output)
    static = dict(family=family, widths=widths, output=output)
    dtype = jnp.result_type(float)
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731  (traced, so new values reuse the program)
    params, curve = _phase(designer.params, k_main, problem, f(restore), f(lr), f(lr * final_lr_ratio),
                           f(min(warmup, steps - 1)), n_steps=steps, n_tasks=batch, **static)
    curves = [curve]
    if finetune_steps:
        params, curve = _phase(params, k_fine, problem, f(restore), f(finetune_lr), f(finetune_lr), f(0),
                               n_steps=finetune_steps, n_tasks=finetune_batch, **static)
        curves.append(curve)
    curve = np.concatenate([np.asarray(c) for c in curves])
    seconds = time.perf_counter() - t0
    n_evals = steps * batch + finetune_steps * finetune_batch
    return Amortized(designer.replace(params=params), curve, n_evals, seconds)


@partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _init(key, space, family, widths, output) -> Designer:
    """A fresh designer: the network's initial weights, the last layer scaled down so that the first
    designs are near the centre of the space."""
    params = _mlp(widths, space.dim).init(key, jnp.zeros((1, len(family.params)), jnp.result_type(float)))
    last = f"Dense_{len(widths)}"
    inner = dict(params["params"])
    inner[last] = {**inner[last], "kernel": 0.01 * inner[last]["kernel"]}
    return Designer({"params": inner}, space, family, widths, output)


@partial(jax.jit, static_argnames=("family", "widths", "output", "n_steps", "n_tasks"))
def _phase(params, key, problem, restore, lr, lr_end, warmup, *, family, widths, output, n_steps, n_tasks):
    """``n_steps`` Adam steps on ``n_tasks`` fresh tasks each; the learning rate rises linearly to
    ``lr`` over ``warmup`` steps, then follows a cosine to ``lr_end`` (constant when they are equal).
    Returns the parameters and the mean batch reward of each step."""
    import optax

    opt = optax.scale_by_adam()

    def rate(t):
        t = t.astype(lr.dtype)
        frac = jnp.clip((t - warmup) / jnp.maximum(n_steps - warmup, 1.0), 0.0, 1.0)
        cosine = lr_end + 0.5 * (lr - lr_end) * (1.0 + jnp.cos(jnp.pi * frac))
        return jnp.where(t < warmup, lr * (t + 1.0) / jnp.maximum(warmup, 1.0), cosine)

    def loss_fn(params, tasks):
        return loss(Designer(params, problem.space, family, widths, output), problem, tasks, restore)

    def body(carry, xs):
        params, opt_state = carry
        t, k = xs
        value, grads = jax.value_and_grad(loss_fn)(params, family.sample(k, n_tasks))
        updates, opt_state = opt.update(grads, opt_state, params)
        params = jax.tree_util.tree_map(lambda p, u: p - rate(t) * u, params, updates)
        return (params, opt_state), -value

    xs = (jnp.arange(n_steps), jax.random.split(key, n_steps))
    (params, _), curve = jax.lax.scan(body, (params, opt.init(params)), xs)
    return params, curve


def loss(designer: Designer, problem: Problem, tasks: Task, restore: float = 1.0) -> jax.Array:
    """The training loss of ``designer`` on a pool ``tasks``: minus the mean reward of its designs,
    each on its own task (``problem``'s reward settings), plus the restoring term of the ``"clip"``
    output map (see :func:`amortize`). Differentiable in ``designer.params``."""
    action, excess = _train_action(designer.output, designer.raw(tasks))
    rewards = problem.replace(task=tasks)(action)
    return -jnp.mean(rewards) + 0.5 * restore * jnp.mean(jnp.sum(excess * excess, -1))


# ----------------------------------------------------------------------------------------------
# Warm-started L-BFGS
# ----------------------------------------------------------------------------------------------
def warm_lbfgs(problem: Problem, action0, n_evals: int, config=None):
    """L-BFGS (:mod:`jaxmorph.methods.gradient`) on ``problem`` from ``action0`` for ``n_evals``
    evaluations; ``action0 = 0`` is what ``jaxmorph.optimize("gradient", problem)`` does.

    The same line search, the same unconstrained ``z`` with ``action = tanh(z)`` and the same count:
    the start is one evaluation and every step one more.

    Args:
      problem: a problem of one task.
      action0: the start, an action ``(dim,)`` in ``(-1, 1)``.
      n_evals: evaluations in all (>= 1).
      config: a :class:`~jaxmorph.methods.gradient.GradientConfig` (default: the method's defaults,
        L-BFGS with one start).

    Returns:
      ``(actions (n_evals, dim), rewards (n_evals,))``: every evaluated point in order.
    """
    from jaxmorph.methods import gradient

    n_evals = _checks.check_int("n_evals", n_evals)
    config = gradient.GradientConfig() if config is None else config
    if config.optimizer != "lbfgs":
        raise ValueError(f"warm_lbfgs needs config.optimizer='lbfgs', got {config.optimizer!r}")
    a0 = jnp.asarray(action0, jnp.result_type(float))
    if a0.shape != (problem.dim,):
        raise ValueError(f"action0 must have shape ({problem.dim},), got {a0.shape}")
    # the problem's numbers as arrays of the active precision (float64 under jax.enable_x64)
    problem = jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, a0.dtype) if jnp.issubdtype(jnp.result_type(x), jnp.floating) else x, problem)
    return _warm_lbfgs_jit(problem, a0, n_evals, config)


def _warm_lbfgs_impl(problem, a0, n_evals, config):
    from jaxmorph.methods import gradient

    evaluate = gradient._evaluator(config, problem)
    init, tell = gradient._lbfgs_fns(config)
    lim = 1.0 - 1e-6 if a0.dtype == jnp.float32 else 1.0 - 1e-12
    z0 = jnp.arctanh(jnp.clip(a0, -lim, lim))
    p0 = evaluate(z0)

    def body(s, _):
        zt = s.z + s.alpha * s.direction
        p = evaluate(zt)
        return tell(s, zt, p), (p.action, p.reward)

    _, (actions, rewards) = jax.lax.scan(body, init(p0, z0), None, n_evals - 1)
    return jnp.concatenate([p0.action[None], actions]), jnp.concatenate([p0.reward[None], rewards])


_warm_lbfgs_jit = jax.jit(_warm_lbfgs_impl, static_argnums=(2, 3))


def evals_to_gap(rewards, optimum: float, tol: float) -> int:
    """Evaluations until the best-so-far of ``rewards`` ``(n,)`` is within ``tol`` of ``optimum``
    (-1: never)."""
    best = np.maximum.accumulate(np.asarray(rewards, np.float64))
    hit = (float(optimum) - best) <= float(tol)
    return int(np.argmax(hit)) + 1 if hit.any() else -1

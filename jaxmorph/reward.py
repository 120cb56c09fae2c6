"""The paper's reward (Section 4.2) as pure, jit-able, vmap-able, differentiable JAX functions.

For a design ``(L1, L2, theta2)`` and ``N`` path samples with radii ``r_k``:

* reachable: ``|L1 - L2| <= r_k <= L1 + L2`` (closed-form elbow-up IK exists), compared with a
  small relative tolerance so points exactly on a band edge count in float32 as in float64;
* ``cov = N_reach / N``; ``w_k = L1 L2 |sin theta2_k|``, ``wn_k = |sin theta2_k|`` with the IK
  elbow angle ``theta2_k``; ``w_bar``, ``wn_bar`` their means over the reachable samples (0 when
  none is reachable);
* ``B = W_in [b - r_min]_+^2 + W_out [r_max - a]_+^2`` against the task band ``[b, a]``;
* ``D_unr = W_unr (1 - cov)``, ``D_len = W_len (L1 + L2)``;
* ``r_raw = w_bar - D_unr - D_len``, ``r_norm = wn_bar - D_unr - D_len``,
  ``r_band = -B - D_unr - D_len``, ``r_hyb = wn_bar - B - D_unr - D_len``.

The third design component, the action's ``theta2``, never enters: under closed-form IK the elbow
angle at each sample is fixed by ``L1``, ``L2`` and ``r_k``. It is accepted for fidelity with the
paper's 3-D action and its gradient is exactly zero.

Numerics. ``sin theta2_k`` is computed as ``sqrt((r_max^2 - r_k^2)(r_k^2 - r_min^2)) / (2 L1 L2)``
behind a safe ``where`` (no ``arccos``), so every gradient is finite, including for unreachable
samples, designs on band edges, ``L1 = L2`` and samples exactly at ``r_min`` or ``r_max``.

Valid designs have link lengths in ``[MIN_LENGTH, MAX_LENGTH]`` = [1e-6 m, 1e6 m] (a micrometre to
a thousand kilometres, the range task sizes must lie in too: every product and square the reward
forms, down to ``L^4``, stays a normal number in float32 there, so the reward and its gradient are
finite) and a finite theta2. Any other design gives NaN inside ``jit``, never a silent number;
:func:`reward_checked` raises instead.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import checkify

from jaxmorph import _checks
from jaxmorph.criteria import PAPER_COMPOSITIONS, compose, composition
from jaxmorph.kinematics import MAX_LENGTH, MIN_LENGTH, annulus_tolerance, safe_sqrt
from jaxmorph.tasks import Task, default_n_points

__all__ = [
    "Weights",
    "Terms",
    "REWARD_KINDS",
    "reward",
    "reward_terms",
    "reward_checked",
    "reward_from_terms",
    "terms_from_radii",
    "design_terms",
]

#: Accepted values of ``kind``. ``"relative"`` is ``w_bar / (E[r^2] / 2)``: the circle benchmark's
#: ``w_norm``, which equals ``sin(2 phi)`` on the circle's one-parameter design space.
REWARD_KINDS = ("raw", "norm", "band", "hybrid", "relative")


@struct.dataclass(eq=False)
class Weights:
    """Reward weights; the defaults are the paper's Table 5. A pytree, so weights can be vmapped.

    Args:
      unr: ``W_unr``, weight of the unreachable fraction.
      inner: ``W_in``, weight of ``[b - r_min]_+^2``.
      outer: ``W_out``, weight of ``[r_max - a]_+^2``.
      length: ``W_len``, weight of ``L1 + L2``.
    """

    unr: Any = 5.0
    inner: Any = 5.0
    outer: Any = 5.0
    length: Any = 0.5

    def __post_init__(self):
        for name in ("unr", "inner", "outer", "length"):
            _checks.check_nonnegative_finite(f"weights.{name}", getattr(self, name))


class Terms(NamedTuple):
    """Named reward terms for each design (all with the broadcast batch shape)."""

    coverage: jax.Array  #: fraction of reachable samples, ``N_reach / N``
    w_bar: jax.Array  #: mean absolute manipulability over reachable samples [m^2]
    wn_bar: jax.Array  #: mean normalised manipulability ``|sin theta2|`` over reachable samples
    band_penalty: jax.Array  #: ``B``
    unreach_penalty: jax.Array  #: ``W_unr (1 - cov)``
    length_penalty: jax.Array  #: ``W_len (L1 + L2)``
    n_reach: jax.Array  #: number of reachable samples (soft count with a temperature)
    r_min: jax.Array  #: inner radius of the reachable annulus, ``|L1 - L2|``
    r_max: jax.Array  #: outer radius, ``L1 + L2``
    mean_sq_radius: jax.Array  #: the task's ``E[r^2]`` (for the ``relative`` reward)
    criteria: dict = {}  #: the problem's :class:`~jaxmorph.criteria.Criterion` terms, by name


def _split_design(design: Any) -> tuple[jax.Array, jax.Array]:
    if not isinstance(design, jax.Array):  # host data: real numbers only, of one rectangular shape
        if not (isinstance(design, np.ndarray) and design.dtype.kind in "iuf"):
            design = _checks.as_float_array("design", design)
    elif not (jnp.issubdtype(design.dtype, jnp.floating) or jnp.issubdtype(design.dtype, jnp.integer)):
        raise TypeError(f"design must hold real numbers, got a JAX array of dtype {design.dtype}")
    shape = jnp.shape(design)
    if len(shape) == 0 or shape[-1] != 3:
        raise ValueError(
            f"design must have shape (..., 3) = (L1, L2, theta2), got shape {tuple(shape)}"
        )
    design = jnp.asarray(design)
    if not jnp.issubdtype(design.dtype, jnp.floating):
        design = design.astype(jnp.result_type(float))
    return design[..., 0], design[..., 1]


def reach_indicator(r2, rmin, rmax, temperature=None, gap_in=None, gap_out=None):
    """Reachability of squared radii ``r2`` for the annulus ``[rmin, rmax]`` (broadcasting).

    Exact (``temperature=None``): ``rmin^2 - tol_in <= r2 <= rmax^2 + tol_out`` with the few-ulp
    tolerances of :func:`~jaxmorph.kinematics.annulus_tolerance`, as a 0/1 float. With a
    temperature ``T`` (metres): ``sigmoid(d_in / T) * sigmoid(d_out / T)`` of the signed distances
    ``r - r_min`` and ``r_max - r`` (from the squared gaps with the same tolerances, so the
    ``T -> 0`` limit is the exact indicator). ``gap_in = r2 - rmin^2`` and ``gap_out = rmax^2 - r2``
    may be passed when already computed. Shared by the 2R and the n-link rewards.
    """
    dtype = jnp.result_type(r2, rmin, rmax)
    gap_in = r2 - rmin * rmin if gap_in is None else gap_in
    gap_out = rmax * rmax - r2 if gap_out is None else gap_out
    tol_in, tol_out = annulus_tolerance(rmin, rmax, dtype)
    if temperature is None:
        return ((gap_in >= -tol_in) & (gap_out >= -tol_out)).astype(dtype)
    r = safe_sqrt(r2)
    t = jnp.asarray(temperature, dtype)
    tiny = jnp.finfo(dtype).tiny
    d_in = (gap_in + tol_in) / jnp.maximum(r + rmin, tiny)
    d_out = (gap_out + tol_out) / jnp.maximum(r + rmax, tiny)
    return jax.nn.sigmoid(d_in / t) * jax.nn.sigmoid(d_out / t)


def penalties(r_min, r_max, band, coverage, weights: "Weights"):
    """``(band_penalty, unreach_penalty, length_penalty)`` of an annulus ``[r_min, r_max]`` against
    the task band ``(lo, hi)`` at a given coverage (the paper's Section 4.2; shared with n links)."""
    lo, hi = band
    band_pen = weights.inner * jnp.maximum(lo - r_min, 0.0) ** 2 + weights.outer * jnp.maximum(
        r_max - hi, 0.0
    ) ** 2
    return band_pen, weights.unr * (1.0 - coverage), weights.length * r_max


def terms_from_radii(
    l1: jax.Array,
    l2: jax.Array,
    r2: jax.Array,
    weight: jax.Array,
    band: tuple[jax.Array, jax.Array],
    weights: Weights,
    mean_sq_radius: jax.Array | float = jnp.nan,
    temperature: jax.Array | float | None = None,
) -> Terms:
    """Reward terms from squared sample radii: the kernel behind :func:`reward_terms`.

    Args:
      l1, l2: link lengths, any shape ``D`` broadcastable with the task batch shape ``T``.
      r2: squared radii ``T + (m,)``; ``weight``: ``(m,)`` multiplicities (sum = N).
      band: ``(b, a)`` with shape ``T``.
      weights: :class:`Weights`.
      temperature: ``None`` for the exact indicator; a positive value (metres) replaces it by
        ``sigmoid((r - r_min)/T) * sigmoid((r_max - r)/T)``, which tends to the exact indicator as
        ``T -> 0`` and gives coverage a useful gradient.
    """
    dtype = jnp.result_type(l1, l2, r2)
    l1 = jnp.asarray(l1, dtype)
    l2 = jnp.asarray(l2, dtype)
    valid = (l1 >= MIN_LENGTH) & (l1 <= MAX_LENGTH) & (l2 >= MIN_LENGTH) & (l2 <= MAX_LENGTH)
    l1e, l2e = l1[..., None], l2[..., None]
    rmax2 = (l1e + l2e) ** 2
    rmin2 = (l1e - l2e) ** 2
    gap_in = r2 - rmin2  # >= 0 inside the inner radius
    gap_out = rmax2 - r2  # >= 0 inside the outer radius
    ind = reach_indicator(r2, jnp.abs(l1e - l2e), l1e + l2e, temperature, gap_in, gap_out)
    # 2 L1 L2 |sin theta2_k| = sqrt((rmax^2 - r^2)(r^2 - rmin^2)); zero outside the annulus.
    two_w = safe_sqrt(gap_in * gap_out)
    n_total = jnp.sum(weight)
    # The two weighted sums over samples as one vector-matrix product ``weight @ X^T`` (X: the stack
    # of both summands; faster on XLA:CPU than row reductions: docs/benchmarks.md). HIGHEST keeps
    # float32 accumulation on GPUs/TPUs, whose default dot precision is lower.
    # With the exact indicator, two_w is already 0 wherever ind is (sqrt of a product <= 0).
    w_terms = two_w if temperature is None else ind * two_w
    stacked = jnp.stack([ind, w_terms], axis=-2)  # batch + (2, m)
    if stacked.shape[-1] <= PAIRWISE_FROM:
        sums = jnp.matmul(
            weight, stacked.reshape(-1, stacked.shape[-1]).T, precision=jax.lax.Precision.HIGHEST
        ).reshape(stacked.shape[:-1])
    else:  # many samples: a dot's running sum would lose the count and the mean in float32
        sums = pairwise_sum(weight * stacked)
    n_reach, w_sum = sums[..., 0], sums[..., 1]
    denom = jnp.maximum(n_reach, 1.0)
    w_bar = 0.5 * w_sum / denom
    wn_bar = w_bar / jnp.where(valid, l1 * l2, 1.0)
    coverage = n_reach / n_total
    r_min = jnp.abs(l1 - l2)
    r_max = l1 + l2
    band_pen, unr, length = penalties(r_min, r_max, band, coverage, weights)
    msr = jnp.broadcast_to(jnp.asarray(mean_sq_radius, dtype), jnp.shape(coverage))
    values = (coverage, w_bar, wn_bar, band_pen, unr, length, n_reach, r_min, r_max)
    return guarded_terms(valid, values, msr, dtype)


def guarded_terms(valid, values, mean_sq_radius, dtype, criteria=None) -> Terms:
    """:class:`Terms` from ``values`` (the fields up to ``r_max``, in order) and ``criteria``
    (a dict), each NaN (of ``dtype``) where ``valid`` is false, and the task's ``mean_sq_radius``
    as given."""
    nan = jnp.asarray(jnp.nan, dtype)
    extra = {k: jnp.where(valid, v, nan) for k, v in (criteria or {}).items()}
    return Terms(*(jnp.where(valid, v, nan) for v in values), mean_sq_radius=mean_sq_radius, criteria=extra)


#: Above this many distinct squared radii, the two sums over samples are pairwise sums (error
#: O(log m) roundings of the result, so a count stays exact to float32's precision at any size)
#: instead of one dot product (whose running sum, in float32, stops counting at 2^24 = 16.7M).
PAIRWISE_FROM = 4096


def pairwise_sum(x: jax.Array) -> jax.Array:
    """Sum over the last axis by pairwise (cascade) summation: zero-padded to a power of two, then
    halved ``log2`` times by adding neighbours. The rounding error grows with ``log2(m)``, not with
    ``m`` as a running sum's does."""
    m = x.shape[-1]
    p = 1 << max(m - 1, 0).bit_length()
    x = jnp.concatenate([x, jnp.zeros(x.shape[:-1] + (p - m,), x.dtype)], axis=-1) if p > m else x
    while x.shape[-1] > 1:
        half = x.reshape(x.shape[:-1] + (x.shape[-1] // 2, 2))
        x = half[..., 0] + half[..., 1]
    return x[..., 0]


def reward_from_terms(terms: Terms, kind: Any = "hybrid") -> jax.Array:
    """Combine named terms into one of :data:`REWARD_KINDS`, or into a composed reward: a tuple of
    ``(term name, weight)`` pairs (:func:`jaxmorph.criteria.composition`), ``sum weight * term``.
    The paper's ``raw``, ``norm``, ``band`` and ``hybrid`` are the compositions of
    :data:`jaxmorph.criteria.PAPER_COMPOSITIONS`."""
    if not isinstance(kind, str):
        return compose(terms, kind)
    _checks.check_choice("reward kind", kind, REWARD_KINDS)
    if kind == "relative":
        return terms.w_bar / (0.5 * terms.mean_sq_radius)
    return compose(terms, PAPER_COMPOSITIONS[kind])


def _resolve(task: Any, n_points: Any, weights: Any, temperature: Any) -> tuple[int | None, Weights]:
    if not isinstance(task, Task):
        raise TypeError(
            f"task must be a jaxmorph task (Circle, Ellipse, Rectangle, Points), got {type(task).__name__}"
        )
    n = default_n_points(task, n_points)
    if weights is None:
        weights = Weights()
    elif not isinstance(weights, Weights):
        raise TypeError(f"weights must be a jaxmorph.Weights or None, got {weights!r}")
    if temperature is not None:
        _checks.check_positive_finite("temperature", temperature)
    return n, weights


def check_relative(task: Task, kind: str) -> None:
    """``kind="relative"`` divides by ``E[r^2] / 2``: refuse a user path whose points all sit at the
    origin (``E[r^2] = 0``; a shape task's sizes are at least :data:`MIN_LENGTH`)."""
    from jaxmorph.tasks import Points

    if kind == "relative" and isinstance(task, Points) and _checks.is_checkable((task.xy, task.weights)):
        xy = np.asarray(task.xy, np.float64)
        w = np.ones(xy.shape[-2]) if task.weights is None else np.asarray(task.weights, np.float64)
        if np.any(np.sum(w * np.sum(xy * xy, axis=-1), axis=-1) == 0):
            raise ValueError("kind='relative' divides by E[r^2] / 2, and every point of this Points path is at "
                             "the origin (E[r^2] = 0): use another reward kind or a path away from the base")


#: Designs per block when a large batch is evaluated against one task, so that the blocks of
#: (designs x samples) temporaries stay in cache (the gain is measured in docs/reward.md).
CHUNK = 1024


def design_terms(design, task, weights, temperature, r2, weight):
    """Terms of designs ``(..., 3)`` on ``task`` given its squared radii: the one place designs meet
    the reward kernel (used by :func:`reward_terms` and :class:`~jaxmorph.problem.Problem`)."""
    l1, l2 = _split_design(design)
    # theta2 never enters the reward, but a design with a non-finite theta2 is invalid too (NaN).
    l1 = jnp.where(jnp.isfinite(jnp.asarray(design)[..., 2]), l1, jnp.nan)
    return terms_from_radii(
        l1, l2, r2, weight, task.band(), weights, task.mean_sq_radius(), temperature
    )


@partial(jax.jit, static_argnames=("n_points",))
def _terms_jit(design, task, n_points, weights, temperature):
    r2, weight = task.radii_sq(n_points)
    design = jnp.asarray(design)
    batch = design.shape[:-1]
    n = int(np.prod(batch)) if batch else 1
    if task.batch_shape != () or n <= 2 * CHUNK:
        return design_terms(design, task, weights, temperature, r2, weight)
    # A large batch against one task: evaluate in blocks of CHUNK designs (padded with a valid
    # design, dropped afterwards) under lax.map, so each block's temporaries stay in cache.
    flat = design.reshape(n, 3)
    pad = (-n) % CHUNK
    flat = jnp.concatenate([flat, jnp.broadcast_to(jnp.asarray([0.1, 0.1, 0.0], flat.dtype), (pad, 3))])
    blocks = jax.lax.map(
        lambda d: design_terms(d, task, weights, temperature, r2, weight),
        flat.reshape(-1, CHUNK, 3),
    )
    return jax.tree_util.tree_map(lambda x: x.reshape(-1)[:n].reshape(batch), blocks)


def reward_terms(
    design: Any,
    task: Task,
    n_points: int | None = None,
    weights: Weights | None = None,
    temperature: float | None = None,
) -> Terms:
    """Named reward terms of ``design`` on ``task``.

    Args:
      design: ``(..., 3)`` = (L1, L2, theta2) in metres and radians, any leading batch shape.
      task: a :class:`~jaxmorph.tasks.Task` (possibly batched: its parameters may be arrays).
      n_points: path samples ``N`` (default: the paper's 720; all points for ``Points``).
      weights: :class:`Weights` (default: the paper's).
      temperature: optional smooth-reachability temperature in metres (see
        :func:`terms_from_radii`).

    Returns:
      :class:`Terms` whose arrays have the broadcast of the design and task batch shapes.
    """
    _split_design(design)
    n, weights = _resolve(task, n_points, weights, temperature)
    return _terms_jit(design, task, n, weights, temperature)


def reward(
    design: Any,
    task: Task,
    kind: str = "hybrid",
    n_points: int | None = None,
    weights: Weights | None = None,
    temperature: float | None = None,
) -> jax.Array:
    """One of the paper's rewards for ``design`` on ``task``, or a composed one.

    Args:
      design: ``(..., 3)`` = (L1, L2, theta2); theta2 is redundant and ignored (see module doc).
      task: the task path (or a batch of them).
      kind: ``"raw"``, ``"norm"``, ``"band"``, ``"hybrid"`` (default) or ``"relative"``, or a
        mapping ``{term name: weight}`` (:mod:`jaxmorph.criteria`).
      n_points, weights, temperature: as in :func:`reward_terms`.

    Returns:
      The reward, with the broadcast of the design and task batch shapes. NaN for a design with a
      non-positive or non-finite link length or a non-finite theta2.

    Works under ``jax.jit``, ``jax.vmap`` and ``jax.grad`` (in design, task and weights).
    """
    if not isinstance(kind, str):
        kind = composition(kind, tuple(f for f in Terms._fields if f != "criteria"))
    else:
        _checks.check_choice("reward kind", kind, REWARD_KINDS)
        check_relative(task, kind)
    _split_design(design)
    n, weights = _resolve(task, n_points, weights, temperature)
    return _reward_jit(design, task, n, weights, temperature, kind)


@partial(jax.jit, static_argnames=("n_points", "kind"))
def _reward_jit(design, task, n_points, weights, temperature, kind):
    # the terms and their combination in one program (called eagerly, the combination's few
    # operations would each be a program of their own)
    return reward_from_terms(_terms_jit(design, task, n_points, weights, temperature), kind)


def _checked(design, task, kind, n_points, weights, temperature):
    l1, l2 = _split_design(design)
    ok = (l1 >= MIN_LENGTH) & (l1 <= MAX_LENGTH) & (l2 >= MIN_LENGTH) & (l2 <= MAX_LENGTH) & jnp.isfinite(design[..., 2])
    flat = jnp.reshape(design, (-1, 3))
    i = jnp.argmin(jnp.reshape(ok, (-1,)))
    checkify.check(
        jnp.all(ok),
        f"design must have finite link lengths L1, L2 in [{MIN_LENGTH:g}, {MAX_LENGTH:g}] m and a finite theta2; "
        "design #{i} is (L1={a}, L2={b}, theta2={c})",
        i=i, a=flat[i, 0], b=flat[i, 1], c=flat[i, 2],
    )
    return reward_from_terms(_terms_jit(design, task, n_points, weights, temperature), kind)


# compiled once per structure (task class, kind, sample count, shapes), like reward itself
_checked_jit = jax.jit(checkify.checkify(_checked), static_argnums=(2, 3))


def reward_checked(
    design: Any, task: Task, kind: str = "hybrid", n_points: int | None = None, weights: Weights | None = None,
    temperature: float | None = None,
) -> jax.Array:
    """Like :func:`reward`, but raises if a design is invalid, even for a traced computation.

    Uses ``jax.experimental.checkify``: the check runs inside the compiled function and the error
    is thrown on return, naming the first offending design. For debugging; :func:`reward` is the
    fast path.
    """
    _split_design(design)  # a host design's type and shape, before JAX converts it
    _checks.check_choice("reward kind", kind, REWARD_KINDS)
    check_relative(task, kind)
    n, weights = _resolve(task, n_points, weights, temperature)
    err, out = _checked_jit(jnp.asarray(design), task, kind, n, weights, temperature)
    err.throw()
    return out

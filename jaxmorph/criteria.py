"""Design criteria: measures of a posture's Jacobian, their aggregation over a task, and rewards
composed from named terms.

**Per-posture measures** of a Jacobian ``J`` of shape ``(..., m, n)``: ``m = 2`` for a position
task (metres per radian), ``m = 3`` for an SE(2) task whose last row is the tool's rotation rate
scaled by a characteristic length (:func:`scale_rotation`), so that every entry is in metres and
the singular values are comparable:

* ``yoshikawa``: ``w = sqrt(det(J J^T))``, the paper's measure. Computed as the norm of the vector
  of ``m x m`` minors of ``J`` (Cauchy–Binet), which is Lipschitz in ``J``: its gradient is bounded,
  also at a singular posture (where it is 0, a subgradient);
* ``inverse_condition``: ``1 / kappa = sigma_min / sigma_max`` in ``[0, 1]`` (1: isotropic);
* ``min_singular``: ``sigma_min``, the smallest tip speed per unit joint-speed norm over directions;
* ``velocity_along``: the tip speed reached along a unit task direction ``u`` (the path tangent)
  per unit joint-speed norm, ``1 / sqrt(u^T (J J^T)^-1 u)`` (0 where ``J`` cannot move along ``u``);
* ``force_along``: its dual, the tip force along ``u`` per unit joint-torque norm,
  ``1 / |J^T u|`` (``inf`` where a force along ``u`` needs no torque: the structure carries it).

The singular values are not taken from a differentiated SVD. For ``m = 2``, with
``J J^T = [[a, b], [b, c]]``, ``t = a + c`` and ``s = |(a - c, 2b)|``, ``sigma_max^2 = (t + s) / 2``,
``sigma_min = w / sigma_max`` and ``1 / kappa = w / sigma_max^2`` (closed forms; ``s`` is a safe norm
whose gradient at repeated singular values is 0, a subgradient). For ``m = 3`` the eigenvalues of
``J J^T`` come from ``eigh`` with the first-order rule ``d lambda_i = v_i^T dA v_i`` as their
derivative (finite at repeated eigenvalues, where ``eigh``'s own derivative is not), and
``sigma_min = w / sqrt(lambda_2 lambda_3)``. ``velocity_along`` is ``w / sqrt(u^T adj(J J^T) u)``.
Every measure has a finite gradient everywhere (tested at exact singularities).

**Aggregations** over the samples of a task, each sample weighted by its multiplicity times its
feasibility (so infeasible samples do not count; a smooth feasibility weighs them partly):

* ``mean`` (the paper's; over a region, the mean of ``1/kappa`` is the global conditioning index);
* ``min``: the worst feasible sample (feasibility >= 1/2);
* ``smooth_min``: ``-T log(mean(exp(-x / T)))`` with a temperature ``T`` in the measure's units,
  between the minimum and the mean, tending to the minimum as ``T -> 0``;
* ``cvar``: the mean of the worst ``alpha`` fraction of the (weighted) samples, with the sample at
  the boundary counted in part, so it is continuous in ``alpha``.

Each is 0 when no sample is feasible, as the paper's means are.

**Composed rewards.** A :class:`~jaxmorph.problem.Problem`'s ``kind`` is one of the paper's names
or a mapping ``{term name: weight}`` over its terms (the space's reward terms and the criteria it
names): the reward is ``sum_i weight_i * term_i``. The paper's ``raw``, ``norm``, ``band`` and
``hybrid`` are such compositions (:data:`PAPER_COMPOSITIONS`) and are evaluated by the same code.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph.kinematics import min_at

__all__ = [
    "AGGREGATES",
    "Criterion",
    "MEASURES",
    "PAPER_COMPOSITIONS",
    "aggregate",
    "compose",
    "composition",
    "force_along",
    "inverse_condition",
    "measure",
    "min_singular",
    "scale_rotation",
    "singular_extremes",
    "velocity_along",
    "yoshikawa",
]

#: The per-posture measures, by name.
MEASURES = ("yoshikawa", "inverse_condition", "min_singular", "velocity_along", "force_along")
#: The aggregations over a task's samples, by name.
AGGREGATES = ("mean", "min", "smooth_min", "cvar")
#: Measures that need the task direction (the path tangent) at each sample.
DIRECTIONAL = ("velocity_along", "force_along")

#: The paper's reward kinds as weighted sums of terms (``relative`` is a ratio, not a sum).
PAPER_COMPOSITIONS = {
    "raw": (("w_bar", 1.0), ("unreach_penalty", -1.0), ("length_penalty", -1.0)),
    "norm": (("wn_bar", 1.0), ("unreach_penalty", -1.0), ("length_penalty", -1.0)),
    "band": (("band_penalty", -1.0), ("unreach_penalty", -1.0), ("length_penalty", -1.0)),
    "hybrid": (("wn_bar", 1.0), ("band_penalty", -1.0), ("unreach_penalty", -1.0), ("length_penalty", -1.0)),
}


# --------------------------------------------------------------------------------------------
# Per-posture measures.
# --------------------------------------------------------------------------------------------


def _safe_norm(x, axis=-1):
    """``|x|`` along ``axis`` with gradient 0 (a subgradient) at ``x = 0`` instead of NaN."""
    sq = jnp.sum(x * x, axis=axis)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def _safe_sqrt(x):
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def _safe_div(num, den):
    ok = den > 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def _rows(j):
    if jnp.ndim(j) < 2:
        raise ValueError(f"J must have shape (..., m, n) with m = 2 or 3 rows, got shape {jnp.shape(j)}")
    m = jnp.shape(j)[-2]
    if m not in (2, 3):
        raise ValueError(f"J must have 2 rows (a position task) or 3 (an SE(2) task), got shape {jnp.shape(j)}")
    if jnp.shape(j)[-1] < m:
        raise ValueError(f"J must have at least as many columns (joints) as rows, got shape {jnp.shape(j)}")
    return m


def _minors(j):
    """The ``m x m`` minors of ``J`` ``(..., m, n)`` over all column choices, ``(..., C(n, m))``."""
    m, n = _rows(j), jnp.shape(j)[-1]
    cols = []
    for c in itertools.combinations(range(n), m):
        if m == 2:
            a, b = c
            cols.append(j[..., 0, a] * j[..., 1, b] - j[..., 0, b] * j[..., 1, a])
        else:
            a, b, d = c
            cols.append(
                j[..., 0, a] * (j[..., 1, b] * j[..., 2, d] - j[..., 1, d] * j[..., 2, b])
                - j[..., 0, b] * (j[..., 1, a] * j[..., 2, d] - j[..., 1, d] * j[..., 2, a])
                + j[..., 0, d] * (j[..., 1, a] * j[..., 2, b] - j[..., 1, b] * j[..., 2, a])
            )
    return jnp.stack(cols, -1)


def yoshikawa(j) -> jax.Array:
    """``sqrt(det(J J^T))`` of Jacobians ``(..., m, n)``, as the norm of their ``m x m`` minors."""
    return _safe_norm(_minors(j))


def _gram(j):
    return j @ jnp.swapaxes(j, -1, -2)


@jax.custom_jvp
def _eigvalsh(a):
    return jnp.linalg.eigvalsh(a)


@_eigvalsh.defjvp
def _eigvalsh_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    w, v = jnp.linalg.eigh(a)
    return w, jnp.einsum("...ji,...jk,...ki->...i", v, da, v)


def singular_extremes(j) -> tuple[jax.Array, jax.Array]:
    """``(sigma_min, sigma_max)`` of Jacobians ``(..., m, n)`` by the safe forms of the module doc."""
    m = _rows(j)
    w = yoshikawa(j)
    g = _gram(j)
    if m == 2:
        a, b, c = g[..., 0, 0], g[..., 0, 1], g[..., 1, 1]
        lam_max = 0.5 * (a + c + _safe_norm(jnp.stack([a - c, 2 * b], -1)))
        smax = _safe_sqrt(lam_max)
        return _safe_div(w, smax), smax
    lam = _eigvalsh(g)
    upper = jnp.maximum(lam[..., 1], 0.0) * jnp.maximum(lam[..., 2], 0.0)
    return _safe_div(w, _safe_sqrt(upper)), _safe_sqrt(lam[..., 2])


def inverse_condition(j) -> jax.Array:
    """``1 / kappa = sigma_min / sigma_max`` of Jacobians ``(..., m, n)`` (0 where ``J = 0``)."""
    smin, smax = singular_extremes(j)
    return _safe_div(smin, smax)


def min_singular(j) -> jax.Array:
    """``sigma_min`` of Jacobians ``(..., m, n)``."""
    return singular_extremes(j)[0]


def _adjugate_form(g, u):
    """``u^T adj(G) u`` for symmetric ``G`` ``(..., m, m)``, ``m`` in (2, 3)."""
    if g.shape[-1] == 2:
        a, b, c = g[..., 0, 0], g[..., 0, 1], g[..., 1, 1]
        x, y = u[..., 0], u[..., 1]
        return c * x * x - 2 * b * x * y + a * y * y

    def cof(i, k):
        r = [t for t in range(3) if t != i]
        s = [t for t in range(3) if t != k]
        return (-1) ** (i + k) * (g[..., r[0], s[0]] * g[..., r[1], s[1]] - g[..., r[0], s[1]] * g[..., r[1], s[0]])

    return sum(u[..., i] * cof(i, k) * u[..., k] for i in range(3) for k in range(3))


def _unit(u, m):
    u = jnp.asarray(u)
    if u.shape[-1:] != (m,):
        raise ValueError(f"u must have a trailing axis of {m} (one entry per row of J), got shape {u.shape}")
    return u / jnp.where(_safe_norm(u) > 0, _safe_norm(u), 1.0)[..., None]


def velocity_along(j, u) -> jax.Array:
    """Tip speed along the direction ``u`` ``(..., m)`` per unit joint-speed norm:
    ``1 / sqrt(u^T (J J^T)^-1 u) = w / sqrt(u^T adj(J J^T) u)``. At a singular posture it is
    ``1 / |J^+ u|`` where ``u`` lies in the range of ``J`` (``u^T adj(J J^T) u = 0``; the gradient
    there is taken as 0) and 0 where it does not (the arm cannot move along ``u``). Near a singular
    posture the value changes steeply with the direction: it is discontinuous there."""
    m = _rows(j)
    u = _unit(u, m)
    g = _gram(j)
    den = _adjugate_form(g, u)
    regular = _safe_div(yoshikawa(j), _safe_sqrt(den))
    return jnp.where(den > 0, regular, jax.lax.stop_gradient(_in_range_speed(g, u)))


def _in_range_speed(g, u):
    """``1 / sqrt(u^T G^+ u)`` for ``u`` in the range of a singular ``G``, 0 for ``u`` off it."""
    if g.shape[-1] == 2:  # rank 1 (or 0): G = lambda v v^T, G^+ = G / lambda^2, u = +-v in the range
        lam = g[..., 0, 0] + g[..., 1, 1]
        ugu = jnp.einsum("...i,...ij,...j->...", u, g, u)
        return _safe_div(lam, _safe_sqrt(ugu)) * (ugu >= (1 - 1e-6) * lam)
    lam, v = jnp.linalg.eigh(g)
    tol = 1e-9 * jnp.maximum(lam[..., -1:], jnp.finfo(g.dtype).tiny)
    keep = lam > tol
    c = jnp.einsum("...ji,...j->...i", v, u)  # u in the eigenvector basis
    inside = jnp.sum(jnp.where(keep, 0.0, c * c), -1) <= 1e-9
    form = jnp.sum(jnp.where(keep, c * c / jnp.where(keep, lam, 1.0), 0.0), -1)
    return jnp.where(inside & jnp.any(keep, -1), 1.0 / _safe_sqrt(jnp.where(form > 0, form, 1.0)), 0.0)


def force_along(j, u) -> jax.Array:
    """Tip force along ``u`` ``(..., m)`` per unit joint-torque norm, ``1 / |J^T u|`` (``inf``
    where ``J^T u = 0``: a force along ``u`` then needs no joint torque)."""
    m = _rows(j)
    u = _unit(u, m)
    n = _safe_norm(jnp.einsum("...mn,...m->...n", j, u))
    return jnp.where(n > 0, 1.0 / jnp.where(n > 0, n, 1.0), jnp.inf)


def scale_rotation(j, length) -> jax.Array:
    """An SE(2) Jacobian ``(..., 3, n)`` (rows: x, y in metres per radian, the tool angle in radians
    per radian) with its rotation row multiplied by the characteristic ``length`` (metres), so that
    its singular values are all speeds in metres per radian."""
    j = jnp.asarray(j)
    if j.shape[-2] != 3:
        raise ValueError(f"J must be an SE(2) Jacobian with 3 rows, got shape {j.shape}")
    return j.at[..., 2, :].multiply(length)


def measure(name: str, j, u=None) -> jax.Array:
    """The measure ``name`` (one of :data:`MEASURES`) of Jacobians ``j``; ``u`` the task direction
    for the directional ones."""
    _checks.check_choice("measure", name, MEASURES)
    if name in DIRECTIONAL:
        if u is None:
            raise ValueError(f"measure {name!r} needs the task direction u")
        return (velocity_along if name == "velocity_along" else force_along)(j, u)
    return {"yoshikawa": yoshikawa, "inverse_condition": inverse_condition, "min_singular": min_singular}[name](j)


# --------------------------------------------------------------------------------------------
# Aggregations over a task's samples.
# --------------------------------------------------------------------------------------------


def aggregate(x, weight, how: str = "mean", alpha: float = 0.1, temperature: float | None = None,
              feasible=None) -> jax.Array:
    """Aggregate per-sample values ``x`` ``(..., k)`` over the samples by ``how`` (one of
    :data:`AGGREGATES`), each sample weighted by ``weight`` (its multiplicity, >= 0) times
    ``feasible`` (its feasibility in [0, 1]; default 1); 0 where no sample counts. ``alpha``: the
    CVaR fraction in (0, 1]; ``temperature``: the smooth minimum's."""
    _checks.check_choice("aggregate", how, AGGREGATES)
    if how == "cvar" and _checks.is_checkable(alpha):
        a = _checks.as_real("alpha", alpha)
        if not 0 < a <= 1:
            raise ValueError(f"alpha must lie in (0, 1], got {alpha!r}")
    if how == "smooth_min" and temperature is not None:
        _checks.check_positive_finite("temperature", temperature)
    x = jnp.asarray(x)
    weight = jnp.broadcast_to(jnp.asarray(weight, jnp.result_type(x, float)), x.shape)
    if feasible is None:
        feasible = jnp.ones_like(weight)
    feasible = jnp.broadcast_to(jnp.asarray(feasible, weight.dtype), x.shape)
    if how == "min":
        counts = (weight > 0) & (feasible >= 0.5)
        low = min_at(jnp.where(counts, x, jnp.inf))
        return jnp.where(jnp.any(counts, -1), low, 0.0)
    weight = weight * feasible
    total = jnp.sum(weight, -1)
    some = total > 0
    if how == "mean":
        return _safe_div(jnp.sum(weight * jnp.where(weight > 0, x, 0.0), -1), total)
    if how == "smooth_min":
        if temperature is None:
            raise ValueError("aggregate 'smooth_min' needs a temperature (in the measure's units)")
        t = temperature
        z = jnp.where(weight > 0, -x / t, 0.0)
        lse = jax.nn.logsumexp(z, axis=-1, b=weight)
        return jnp.where(some, -t * (lse - jnp.log(jnp.where(some, total, 1.0))), 0.0)
    order = jnp.argsort(jnp.where(weight > 0, x, jnp.inf), -1)
    xs = jnp.take_along_axis(jnp.where(weight > 0, x, 0.0), order, -1)
    ws = jnp.take_along_axis(weight, order, -1)
    budget = alpha * total
    before = jnp.cumsum(ws, -1) - ws
    take = jnp.clip(budget[..., None] - before, 0.0, ws)
    return _safe_div(jnp.sum(jnp.where(take > 0, take * xs, 0.0), -1), budget)


@dataclasses.dataclass(frozen=True)
class Criterion:
    """A named term: a per-posture measure aggregated over the task's feasible samples.

    Args:
      measure: one of :data:`MEASURES`.
      aggregate: one of :data:`AGGREGATES` (default ``"mean"``).
      alpha: the CVaR fraction, in (0, 1] (``aggregate="cvar"``).
      temperature: the smooth minimum's temperature, in the measure's units
        (``aggregate="smooth_min"``; required there).
      name: the term's name in the problem's terms (default ``"<measure>_<aggregate>"``).

    Hashable and static: it is part of a problem's structure, not its data.
    """

    measure: str
    aggregate: str = "mean"
    alpha: float = 0.1
    temperature: float | None = None
    name: str | None = None

    def __post_init__(self):
        _checks.check_choice("measure", self.measure, MEASURES)
        _checks.check_choice("aggregate", self.aggregate, AGGREGATES)
        alpha = _checks.as_real("alpha", self.alpha)
        if not 0 < alpha <= 1:
            raise ValueError(f"alpha must lie in (0, 1], got {self.alpha!r}")
        object.__setattr__(self, "alpha", alpha)
        if self.aggregate == "smooth_min" and self.temperature is None:
            raise ValueError("a 'smooth_min' criterion needs a temperature (in the measure's units), got None")
        if self.temperature is not None:
            _checks.check_positive_finite("temperature", self.temperature)
            object.__setattr__(self, "temperature", float(self.temperature))
        name = self.name or f"{self.measure}_{self.aggregate}"
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"name must be an identifier (letters, digits, underscores), got {name!r}")
        object.__setattr__(self, "name", name)

    @property
    def directional(self) -> bool:
        """Whether the measure needs the task direction at each sample."""
        return self.measure in DIRECTIONAL

    def evaluate(self, j, weight, feasible=None, u=None) -> jax.Array:
        """The term for Jacobians ``j`` ``(k, m, n)`` at ``k`` samples with multiplicities and
        feasibilities ``(k,)`` and, for a directional measure, task directions ``u`` ``(k, m)``."""
        return aggregate(measure(self.measure, j, u), weight, self.aggregate, self.alpha, self.temperature, feasible)


def check_criteria(criteria) -> tuple[Criterion, ...]:
    """``criteria`` (a Criterion, a sequence of them, or None) as a tuple with distinct names."""
    if criteria is None:
        return ()
    if isinstance(criteria, Criterion):
        criteria = (criteria,)
    criteria = tuple(criteria)
    for c in criteria:
        if not isinstance(c, Criterion):
            raise TypeError(f"criteria must be jaxmorph.criteria.Criterion objects, got {c!r}")
    names = [c.name for c in criteria]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"criteria must have distinct names, got {dup} more than once")
    return criteria


# --------------------------------------------------------------------------------------------
# Composed rewards.
# --------------------------------------------------------------------------------------------


def composition(kind: Any, available: tuple[str, ...] | None = None):
    """A reward ``kind`` as the library stores it: a paper name as it is, a mapping or sequence of
    ``(term, weight)`` pairs as a tuple of pairs (checked against the term names ``available``)."""
    if isinstance(kind, str):
        return kind
    if not isinstance(kind, (Mapping, list, tuple)):
        raise ValueError(f"reward kind must be a name ('raw', 'norm', 'band', 'hybrid', 'relative') or a mapping "
                         f"{{term: weight}}, got {kind!r}")
    items = list(kind.items()) if isinstance(kind, Mapping) else list(kind)
    if not items:
        raise ValueError("kind: a composed reward needs at least one (term, weight) pair, got none")
    out = []
    for item in items:
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str)):
            raise ValueError(f"kind must be a reward name or a mapping {{term: weight}}, got the entry {item!r}")
        weight = _checks.as_real(f"kind[{item[0]!r}]", item[1])
        if not np.isfinite(weight):
            raise ValueError(f"kind[{item[0]!r}] must be a finite weight, got {item[1]!r}")
        if available is not None and item[0] not in available:
            raise ValueError(f"kind names the term {item[0]!r}, which this problem does not have; its terms are "
                             f"{list(available)}")
        out.append((item[0], weight))
    return tuple(out)


def term(terms, name: str) -> jax.Array:
    """The term ``name`` of ``terms`` (a field, or one of its ``criteria``)."""
    fields = tuple(f for f in getattr(terms, "_fields", ()) if f != "criteria")
    if name in fields:
        return getattr(terms, name)
    extra = getattr(terms, "criteria", None) or {}
    if name in extra:
        return extra[name]
    raise ValueError(f"the terms have no term {name!r}; they have {list(fields) + list(extra)}")


def _tree_sum(items):
    """Sum signed items ``(value, negative)`` by halves (the left half the smaller), each pair as
    ``(+-a) +- b``: the exact expressions of the paper's kinds (``(wn_bar - B) + (-D_unr - D_len)``
    for ``hybrid``), so they keep their bits."""
    if len(items) == 1:
        v, neg = items[0]
        return -v if neg else v
    if len(items) == 2:
        first, (v, neg) = _tree_sum(items[:1]), items[1]
        return first - v if neg else first + v
    k = len(items) // 2
    return _tree_sum(items[:k]) + _tree_sum(items[k:])


def compose(terms, pairs) -> jax.Array:
    """``sum_i weight_i * term_i`` over ``pairs`` of ``(name, weight)``."""
    items = []
    for name, weight in pairs:
        value = term(terms, name)
        items.append((value if abs(weight) == 1.0 else value * abs(weight), weight < 0))
    return _tree_sum(items)

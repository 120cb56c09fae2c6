"""Pareto fronts: NSGA-II and a batch of Chebyshev scalarisations, jitted and vmapped over seeds.

A problem with ``objectives`` (:class:`~jaxmorph.problem.Problem`) has a vector of ``m`` named
criteria, each to maximise or minimise. :func:`optimize_front` runs a front method for every seed
in one compiled call and returns, per seed, the non-dominated designs of its result (NSGA-II's final
population, the Chebyshev batch's solutions), their objective vectors, the hypervolume against a
stated reference point and the knee point (:mod:`jaxmorph.pareto`).

**NSGA-II** (``"nsga2"``; Deb et al. 2002) on the action box ``[-1, 1]^d``: a population of
``pop_size`` (default 40); each generation makes ``pop_size`` children by binary tournaments
(lower rank, then larger crowding distance), simulated binary crossover (probability 0.9 per pair,
each variable with probability 0.5, distribution index ``eta_c = 20``) and polynomial mutation
(probability ``1/d`` per variable, ``eta_m = 20``), both in their bounded forms; parents and
children are ranked by fast non-dominated sorting and the best ``pop_size`` by (rank, crowding
distance) survive. These are the usual defaults (pymoo's too). Then each survivor is polished by
``polish`` (default 20) steps of a sequential quadratic programme on the differentiable objectives,
within the set of points that dominate it (``_polish``; a polished point dominates the one it came
from): NSGA-II's population lies near the front, at a distance set by its spacing (a median 2e-3
of the range on the circle's front at 2,000 evaluations, however large the budget); the polish
moves the points onto it (on the circle, a median below 1e-8 of the range; a few at its steep end
stay up to 1e-4 away), each near where it was. ``polish=0`` is plain NSGA-II. The budget is
``pop_size * (generations + 1)`` evaluations, plus ``pop_size * (polish + 1)`` evaluations of the
objectives with their Jacobian for the polish (``m`` reverse passes each; at most
:data:`MAX_POLISH_OBJECTIVES` objectives).

**Chebyshev batch** (``"chebyshev"``): ``n_weights`` weight vectors ``w`` (a simplex lattice, the
ends included), each a scalar problem, maximise
``-(max_i w_i (z_i - f_i) / s_i + rho sum_i w_i (z_i - f_i) / s_i)`` (augmented Chebyshev, with
``f`` turned to maximisation, ``rho = 1e-3``), solved by an inner method (CMA-ES by default, or
``"gradient"``: L-BFGS on the differentiable reward). The ideal point ``z`` and the scales ``s``
come from ``probe`` uniform random designs evaluated first (``z`` the best of each objective plus
1% of its range, ``s`` its range). All weight vectors are one ``vmap`` axis, like the seeds. The
budget is ``probe + n_weights * (evaluations per weight)``.

MO-CMA-ES and SMS-EMOA are not provided: both need the hypervolume contribution of every point at
every step (SMS-EMOA) or a per-individual step-size adaptation whose bookkeeping does not batch
well; the two methods above cover the use (a whole front, and points at chosen trade-offs).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks, _random, cache, pareto, runtime
from jaxmorph.methods import core, registry
from jaxmorph.problem import Problem

__all__ = ["FRONT_METHODS", "Front", "FrontResult", "NSGA2Config", "ChebyshevConfig", "optimize_front",
           "dominates_matrix", "ranks"]

FRONT_METHODS = ("nsga2", "chebyshev")


@dataclasses.dataclass(frozen=True)
class NSGA2Config:
    pop_size: int = 40
    crossover_prob: float = 0.9
    eta_c: float = 20.0
    mutation_prob: float | None = None  # None: 1 / dim
    eta_m: float = 20.0
    polish: int = 20  # polishing steps per survivor after the last generation (0: plain NSGA-II)


@dataclasses.dataclass(frozen=True)
class ChebyshevConfig:
    n_weights: int = 16
    inner: str = "cmaes"
    probe: int = 64
    rho: float = 1e-3


# --------------------------------------------------------------------------------------------
# Domination and NSGA-II's parts (all objectives maximised: g = sign * f)
# --------------------------------------------------------------------------------------------


def dominates_matrix(g):
    """``D[i, j]``: row ``i`` dominates row ``j`` (maximisation), for ``g`` ``(k, m)``; a row with a
    NaN dominates nothing and is dominated by every finite row."""
    ok = jnp.all(jnp.isfinite(g), -1)
    ge = jnp.all(g[:, None, :] >= g[None, :, :], -1)
    gt = jnp.any(g[:, None, :] > g[None, :, :], -1)
    return (ge & gt & ok[:, None] & ok[None, :]) | (ok[:, None] & ~ok[None, :])


def ranks(g, enough: int | None = None):
    """Non-domination rank (0 = the first front) of each row of ``g`` ``(k, m)``.

    With ``enough``, the fronts are peeled only until at least ``enough`` rows have their rank
    (what NSGA-II's survival needs); the rows of the later fronts get rank ``k``."""
    k = g.shape[0]
    enough = k if enough is None else enough
    dom = dominates_matrix(g)

    def body(carry):
        i, rank, left = carry
        dominated = jnp.any(dom & left[:, None], 0)
        front = left & ~dominated
        return i + 1, jnp.where(front, i, rank), left & ~front

    def more(carry):
        left = carry[2]
        return jnp.any(left) & (k - jnp.sum(left) < enough)

    # peel one front per iteration, until enough rows have their rank (usually few fronts)
    _, rank, _ = jax.lax.while_loop(more, body, (jnp.int32(0), jnp.full((k,), k, jnp.int32), jnp.ones((k,), bool)))
    return rank


def crowding(g, rank):
    """NSGA-II's crowding distance of each row within its front (ends of a front: inf); each
    objective's gap between a row's neighbours in its front is scaled by the objective's range over
    all rows. Neighbours are found by masked minima over all pairs (no sort: faster on a CPU for
    the population sizes of NSGA-II)."""
    k, m = g.shape
    g = jnp.where(jnp.isfinite(g), g, 0.0)
    same = (rank[:, None] == rank[None, :]) & ~jnp.eye(k, dtype=bool)
    idx = jnp.arange(k)
    dist = jnp.zeros((k,), g.dtype)
    for j in range(m):
        v = g[:, j]
        # the neighbour above: the smallest value above v_i (ties broken by index, as a sort would)
        above = same & ((v[None, :] > v[:, None]) | ((v[None, :] == v[:, None]) & (idx[None, :] > idx[:, None])))
        below = same & ((v[None, :] < v[:, None]) | ((v[None, :] == v[:, None]) & (idx[None, :] < idx[:, None])))
        up = jnp.min(jnp.where(above, v[None, :], jnp.inf), 1)
        down = jnp.max(jnp.where(below, v[None, :], -jnp.inf), 1)
        span = jnp.maximum(jnp.max(v) - jnp.min(v), 1e-30)
        dist = dist + jnp.where(jnp.isfinite(up) & jnp.isfinite(down), (up - down) / span, jnp.inf)
    return dist


def _sbx(key, a, b, eta, prob, lo=-1.0, hi=1.0):
    """Bounded simulated binary crossover of parents ``a``, ``b`` ``(d,)`` (Deb and Agrawal)."""
    k1, k2, k3, k4 = _random.split(key, 4)
    d = a.shape[-1]
    y1, y2 = jnp.minimum(a, b), jnp.maximum(a, b)
    diff = jnp.maximum(y2 - y1, 1e-14)
    u = _random.uniform(k1, (d,), a.dtype)

    def betaq(beta):
        alpha = 2.0 - beta ** -(eta + 1.0)
        return jnp.where(u <= 1.0 / alpha, (u * alpha) ** (1.0 / (eta + 1.0)),
                         (1.0 / (2.0 - u * alpha)) ** (1.0 / (eta + 1.0)))

    c1 = 0.5 * ((y1 + y2) - betaq(1.0 + 2.0 * (y1 - lo) / diff) * diff)
    c2 = 0.5 * ((y1 + y2) + betaq(1.0 + 2.0 * (hi - y2) / diff) * diff)
    c1, c2 = jnp.clip(c1, lo, hi), jnp.clip(c2, lo, hi)
    swap = _random.bernoulli(k2, 0.5, (d,))
    c1, c2 = jnp.where(swap, c2, c1), jnp.where(swap, c1, c2)
    var = _random.bernoulli(k3, 0.5, (d,)) & (y2 - y1 > 1e-14)
    pair = _random.bernoulli(k4, prob)
    use = var & pair
    return jnp.where(use, c1, a), jnp.where(use, c2, b)


def _mutate(key, x, eta, prob, lo=-1.0, hi=1.0):
    """Bounded polynomial mutation of ``x`` ``(d,)`` (Deb 2001)."""
    k1, k2 = _random.split(key)
    u = _random.uniform(k1, x.shape, x.dtype)
    d1, d2 = (x - lo) / (hi - lo), (hi - x) / (hi - lo)
    p = 1.0 / (eta + 1.0)
    left = (2 * u + (1 - 2 * u) * (1 - d1) ** (eta + 1)) ** p - 1
    right = 1 - (2 * (1 - u) + 2 * (u - 0.5) * (1 - d2) ** (eta + 1)) ** p
    y = x + jnp.where(u < 0.5, left, right) * (hi - lo)
    return jnp.where(_random.bernoulli(k2, prob, x.shape), jnp.clip(y, lo, hi), x)


def _signed(problem, actions):
    return problem.objective_values(actions) * jnp.asarray(problem.objective_signs, actions.dtype)


def _nsga2(cfg: NSGA2Config, generations: int, problem, key):
    p, d = cfg.pop_size, problem.dim
    pm = (1.0 / d) if cfg.mutation_prob is None else cfg.mutation_prob
    key, k0 = _random.split(key)
    dtype = jnp.result_type(float)
    pop = _random.uniform(k0, (p, d), dtype, -1.0, 1.0)
    g = _signed(problem, pop)

    rank = ranks(g)

    def generation(carry, k):
        pop, g, rank, crowd = carry  # the survivors' ranks and crowding, from their selection
        kt, kc, km = _random.split(k, 3)
        pairs = _random.randint(kt, (2, p, 2), 0, p)  # two tournaments per child pair

        def winner(ij):
            i, j = ij[0], ij[1]
            better = (rank[i] < rank[j]) | ((rank[i] == rank[j]) & (crowd[i] >= crowd[j]))
            return jnp.where(better, i, j)

        mothers = jax.vmap(winner)(pairs[0])
        fathers = jax.vmap(winner)(pairs[1])
        half = p // 2 + p % 2
        c1, c2 = jax.vmap(lambda kk, a, b: _sbx(kk, a, b, cfg.eta_c, cfg.crossover_prob))(
            _random.split(kc, half), pop[mothers[:half]], pop[fathers[:half]])
        kids = jnp.concatenate([c1, c2])[:p]
        kids = jax.vmap(lambda kk, x: _mutate(kk, x, cfg.eta_m, pm))(_random.split(km, p), kids)
        gk = _signed(problem, kids)
        both, gb = jnp.concatenate([pop, kids]), jnp.concatenate([g, gk])
        rb = ranks(gb, enough=p)  # the survivors' fronts; the rows of later ones are never kept
        cb = crowding(gb, rb)
        keep = _survivors(rb, cb, p)
        return (both[keep], gb[keep], rb[keep], cb[keep]), None

    init = (pop, g, rank, crowding(g, rank))
    (pop, g, _, _), _ = jax.lax.scan(generation, init, _random.split(key, generations))
    if cfg.polish:
        pop, g = _polish(problem, pop, g, cfg.polish)
    return pop, g


def _survivors(rank, crowd, p: int):
    """The indices of the first ``p`` rows ordered by rank (ascending), then crowding distance
    (descending), then index: ``jnp.lexsort((-crowd, rank))[:p]``, found by counting for each row
    the rows that come before it (``(k, k)`` comparisons, no sort: a sort of a few dozen rows is
    the slowest op of a generation on a CPU)."""
    k = rank.shape[0]
    idx = jnp.arange(k)
    ri, rj = rank[:, None], rank[None, :]
    ci, cj = crowd[:, None], crowd[None, :]
    before = (rj < ri) | ((rj == ri) & ((cj > ci) | ((cj == ci) & (idx[None, :] < idx[:, None]))))
    place = jnp.sum(before, 1)  # a permutation of 0..k-1 (ties broken by index)
    return jnp.zeros((p,), idx.dtype).at[place].set(idx, mode="drop")


def _best_and_range(g):
    """Each objective's best value over the rows of ``g`` whose objectives are all finite, and its
    range over them (at least 1e-12)."""
    finite = jnp.all(jnp.isfinite(g), -1, keepdims=True)
    best = jnp.max(jnp.where(finite, g, -jnp.inf), 0)
    worst = jnp.min(jnp.where(finite, g, jnp.inf), 0)
    return best, jnp.maximum(best - worst, 1e-12)


#: The polish: a step's length in the action box at the start (its first trial), the factors by
#: which the step grows after a success and shrinks after a failure, and the gain in every
#: objective (in units of its range over the population) that each step's linearisation asks for.
#: On the circle's front, growing by 1.5 rather than 2 left seeds 10-29 as they were and brought
#: the one point of seeds 0-9 that 20 steps left 1.6e-4 from the front to 8e-5.
_FIRST_STEP, _GROW, _SHRINK, _MARGIN = 0.01, 1.5, 0.5, 1e-5
#: The polish's quadratic programme enumerates the 2^m sets of active constraints.
MAX_POLISH_OBJECTIVES = 8


def _cone_step(u, a, eta, margin):
    """The step ``delta`` that maximises ``c . delta - |delta|^2 / (2 eta)``, ``c = sum_i a_i``,
    subject to ``u + a delta >= margin`` (``u`` ``(m,)`` the gains so far, ``a`` ``(m, d)`` their
    Jacobian), exactly: the Karush-Kuhn-Tucker point among the ``2^m`` sets of active constraints
    (for each, ``delta = eta (c + a_S^T lam_S)`` with the active rows at equality; the one whose
    multipliers are non-negative and whose other rows hold, best objective first), and whether one
    qualifies (zero where none does: the linearised constraints are inconsistent)."""
    m = u.shape[0]
    masks = jnp.asarray(np.array([[(k >> j) & 1 for j in range(m)] for k in range(2**m)], bool))
    c = jnp.sum(a, 0)
    # each constraint row scaled to unit length (the same constraints, better conditioned: near a
    # singular design two objectives' gradients can be almost parallel and very unequal in size)
    norm = jnp.linalg.norm(a, axis=1)
    unit = jnp.where(norm > 0, norm, 1.0)
    a, u, margin = a / unit[:, None], u / unit, margin / unit
    gram = a @ a.T
    tol = 1e-6 * (1.0 + jnp.abs(u) + eta * jnp.linalg.norm(c))

    def candidate(mask):
        both = mask[:, None] & mask[None, :]
        lhs = jnp.where(both, eta * gram, 0.0) + jnp.diag(jnp.where(mask, 0.0, 1.0))
        lam = jnp.linalg.solve(lhs, jnp.where(mask, margin - u - eta * (a @ c), 0.0))
        delta = eta * (c + a.T @ lam)
        slack = u + a @ delta - margin
        ok = jnp.all(jnp.isfinite(lam)) & jnp.all(jnp.where(mask, lam >= 0, slack >= -tol))
        return delta, ok, c @ delta - delta @ delta / (2 * eta)

    deltas, ok, value = jax.vmap(candidate)(masks)
    best = jnp.argmax(jnp.where(ok, value, -jnp.inf))
    return jnp.where(jnp.any(ok) & jnp.all(jnp.isfinite(deltas[best])), deltas[best], 0.0), jnp.any(ok)


def _polish(problem, pop, g, steps: int):
    """Each survivor ``x`` moved towards the front within the set of points that dominate it, by
    ``steps`` steps of a sequential quadratic programme on the differentiable objectives (one
    evaluation of the objectives and their Jacobian per step, after one at the start).

    In units ``s`` of each objective's range over the population, with ``f`` turned to maximisation
    and ``u = (f - f(x)) / s`` a point's gains over its start: each step maximises the linearised
    sum of the gains less ``|delta|^2 / (2 eta)``, subject to every linearised gain being at least
    ``1e-5`` (:func:`_cone_step`: the margin keeps the float32 rounding of an objective that cannot
    improve from undoing the step), or at least 0 where no step can (an objective that is flat
    there). A trial point is kept if it dominates the start (no objective worse) and its summed
    gain beats the current point's; ``eta`` then grows by half, else it halves. The first trial
    step is 0.01 long in the action box; the search is in the box itself (``clip(x + delta, -1, 1)``). So
    a point ends at a Pareto-stationary point of the set that dominates its start (where the sum of
    the gains stops rising), or at its start where no step is found. The hypervolume of the
    population never falls.

    Why constraints rather than one smooth scalarisation: near a front whose slope is steep (one
    objective changing fast against the other) the largest equal gain is tiny, below any softness
    a soft minimum can have, and the soft minimum's maximiser then trades one objective for the
    other instead of dominating the start. Returns the points and their objectives (from the same
    evaluations)."""
    m = g.shape[-1]
    _, scale = _best_and_range(g)
    margin = jnp.asarray(_MARGIN, pop.dtype)

    def value_and_jacobian(action):  # the signed objectives and their Jacobian, m reverse passes
        f, vjp = jax.vjp(lambda a: _signed(problem, a), action)
        (jac,) = jax.vmap(vjp)(jnp.eye(m, dtype=action.dtype))
        return f, jac

    def one(x, f0):
        _, j0 = value_and_jacobian(x)
        j0 = jnp.where(jnp.all(jnp.isfinite(j0)), j0, 0.0)  # an invalid start: no step, it stays
        eta0 = _FIRST_STEP / jnp.maximum(jnp.linalg.norm(jnp.sum(j0 / scale[:, None], 0)), 1e-30)

        def step(carry, _):
            a, f, jac, eta = carry
            u = (f - f0) / scale
            scaled = jac / scale[:, None]
            delta, found = _cone_step(u, scaled, eta, margin)
            # where no step gains the margin in every objective (one that is flat here cannot
            # gain at all), one that loses nothing
            delta = jnp.where(found, delta, _cone_step(u, scaled, eta, jnp.zeros_like(margin))[0])
            trial = jnp.clip(a + delta, -1.0, 1.0)
            ft, jt = value_and_jacobian(trial)
            ut = (ft - f0) / scale
            ok = jnp.all(ft >= f0) & (jnp.sum(ut) > jnp.sum(u)) & jnp.all(jnp.isfinite(jt))
            keep = lambda new, old: jnp.where(ok, new, old)  # noqa: E731
            return (keep(trial, a), keep(ft, f), keep(jt, jac), eta * jnp.where(ok, _GROW, _SHRINK)), None

        (a, f, _, _), _ = jax.lax.scan(step, (x, f0, j0, eta0), None, length=steps)
        return a, f

    return jax.vmap(one)(pop, g)


class _Scalarised(Problem):
    """The augmented Chebyshev scalarisation of a problem's objectives, as a reward to maximise."""

    chebyshev: Any = None  # (weights (m,), ideal (m,), scale (m,), rho)

    def __call__(self, action):
        w, z, s, rho = self.chebyshev
        f = _signed(self, action)
        t = w * (z - f) / s
        return -(jnp.max(t, -1) + rho * jnp.sum(t, -1))


def _lattice(m: int, n: int) -> np.ndarray:
    """At least ``n`` weight vectors on the simplex (a lattice with the ends), ``(K, m)``."""
    h = 1
    while True:
        pts = [c for c in np.ndindex(*([h + 1] * m)) if sum(c) == h]
        if len(pts) >= n:
            return np.asarray(pts, np.float64) / h
        h += 1


def _chebyshev(cfg: ChebyshevConfig, inner, inner_steps: int, problem, key):
    m, d = len(problem.objectives), problem.dim
    kp, ks = _random.split(key)
    dtype = jnp.result_type(float)
    probe = _random.uniform(kp, (cfg.probe, d), dtype, -1.0, 1.0)
    gp = _signed(problem, probe)
    best, scale = _best_and_range(gp)
    ideal = best + 0.01 * scale
    weights = jnp.asarray(_lattice(m, cfg.n_weights), dtype)
    weights = jnp.maximum(weights, 1e-6)  # a zero weight would leave its objective free

    def one(w, k):
        sp = _Scalarised(**{f.name: getattr(problem, f.name) for f in dataclasses.fields(Problem)},
                         chebyshev=(w, ideal, scale, jnp.asarray(cfg.rho, dtype)))
        out = core.solve(inner, sp, k, inner_steps)
        return out["best_action"]

    best_actions = jax.vmap(one)(weights, _random.split(ks, weights.shape[0]))
    return best_actions, _signed(problem, best_actions)


# --------------------------------------------------------------------------------------------
# The front door
# --------------------------------------------------------------------------------------------


class Front(NamedTuple):
    """One seed's front: its ``k`` non-dominated points."""

    actions: np.ndarray  #: ``(k, dim)``
    designs: np.ndarray  #: ``(k, design dim)``
    objectives: np.ndarray  #: ``(k, m)`` in the objectives' own units and senses
    hypervolume: float  #: against :attr:`FrontResult.reference`
    knee: int  #: index of the knee point in the arrays above


@dataclasses.dataclass(frozen=True)
class FrontResult:
    """Fronts of every seed (float64 NumPy, each point re-scored in float64)."""

    method: str
    names: tuple  #: the objectives' names
    senses: tuple  #: ``"max"`` / ``"min"`` per objective
    reference: np.ndarray  #: the hypervolume's reference point ``(m,)``
    fronts: tuple  #: one :class:`Front` per seed
    n_evals: int  #: evaluations per seed

    @property
    def hypervolumes(self) -> np.ndarray:
        return np.array([f.hypervolume for f in self.fronts])


@functools.partial(runtime.jit_for, static_argnums=(0, 1, 2))
def _run(method: str, cfg, steps: int, problem, keys):
    if method == "nsga2":
        return jax.vmap(lambda k: _nsga2(cfg, steps, problem, k))(keys)
    inner, inner_steps = steps
    return jax.vmap(lambda k: _chebyshev(cfg, registry.get_method(inner), inner_steps, problem, k))(keys)


@runtime.jit_for
def _score(problem, actions):
    return problem.objective_values(actions), problem.design(actions)


def _reference(problem, objectives) -> np.ndarray:
    """A default reference point: each objective's worst value over every seed's front, moved by
    10% of its range (1 where the range is 0) beyond it."""
    signs = np.asarray(problem.objective_signs)
    g = np.concatenate(objectives) * signs
    lo, hi = np.nanmin(g, 0), np.nanmax(g, 0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return (lo - 0.1 * span) * signs


def optimize_front(method: str, problem: Problem, seeds=(0,), budget: int | None = None, reference=None,
                   **overrides) -> FrontResult:
    """The Pareto front of ``problem``'s ``objectives`` by ``method`` (one of :data:`FRONT_METHODS`),
    every seed in one compiled call.

    Args:
      method: ``"nsga2"`` or ``"chebyshev"`` (module doc).
      problem: a :class:`~jaxmorph.problem.Problem` with at least two ``objectives``.
      seeds: integer seeds.
      budget: evaluations per seed (default 2,000); never exceeded.
      reference: the hypervolume's reference point, in the objectives' units (default: 10% of
        each objective's range beyond its worst value over all seeds' fronts; stated in the result).
      **overrides: fields of :class:`NSGA2Config` or :class:`ChebyshevConfig`.

    Returns:
      :class:`FrontResult`: per seed the non-dominated points of the method's result (NSGA-II's
      final population after the polish, the Chebyshev batch's solutions), their objectives re-scored in float64,
      the hypervolume (exact, ``m`` = 2 or 3) and the knee.
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jaxmorph.Problem, got {type(problem).__name__}")
    if not problem.objectives:
        raise ValueError("problem has no objectives: give Problem(..., objectives=[(name, 'max' | 'min'), ...])")
    _checks.check_choice("method", method, FRONT_METHODS)
    budget = 2000 if budget is None else _checks.check_int("budget", budget)
    cls = NSGA2Config if method == "nsga2" else ChebyshevConfig
    unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise TypeError(f"unknown override(s) {unknown} for {method!r}; accepted: "
                        f"{', '.join(f.name for f in dataclasses.fields(cls))}")
    cfg = cls(**overrides)
    if method == "nsga2":
        _checks.check_int("pop_size", cfg.pop_size, minimum=4)
        _checks.check_int("polish", cfg.polish, minimum=0)
        if cfg.polish and len(problem.objectives) > MAX_POLISH_OBJECTIVES:
            raise ValueError(f"polish={cfg.polish} needs at most {MAX_POLISH_OBJECTIVES} objectives (its quadratic "
                             f"programme enumerates 2^m active sets); this problem has {len(problem.objectives)}: "
                             "pass polish=0")
        polish_evals = cfg.pop_size * (cfg.polish + 1) if cfg.polish else 0
        steps = (budget - polish_evals) // cfg.pop_size - 1
        if steps < 1:
            raise ValueError(f"budget={budget} is too small for NSGA-II with pop_size={cfg.pop_size}"
                             + (f" and polish={cfg.polish}" if cfg.polish else "") + ": it needs at least "
                             f"{2 * cfg.pop_size + polish_evals} evaluations")
        n_evals = cfg.pop_size * (steps + 1) + polish_evals
    else:
        _checks.check_int("n_weights", cfg.n_weights, minimum=2)
        inner = registry.get_method(cfg.inner)
        k = len(_lattice(len(problem.objectives), cfg.n_weights))
        per = (budget - cfg.probe) // k
        inner_steps = (per - inner.init_evals) // inner.evals_per_step
        if inner_steps < 1:
            raise ValueError(f"budget={budget} is too small for {k} weight vectors of {cfg.inner!r} after "
                             f"{cfg.probe} probes")
        steps = (cfg.inner, inner_steps)
        n_evals = cfg.probe + k * (inner.init_evals + inner_steps * inner.evals_per_step)
    keys = core.keys_from_seeds(seeds)
    # through the program store of jaxmorph.cache, when it is on: a later process skips the traces
    seen_a, _ = cache.stored_call("front_run", functools.partial(_run, method, cfg, steps), (method, cfg, steps),
                                  (problem, keys))
    seen_a = np.asarray(seen_a, np.float64)
    n_seeds, n_rows = seen_a.shape[:2]
    with jax.enable_x64(True):  # every seed's points in one call (each row is scored on its own)
        f, d = cache.stored_call("front_score", _score, None,
                                 (problem, seen_a.reshape((n_seeds * n_rows,) + seen_a.shape[2:])))
        f = np.asarray(f, np.float64).reshape(n_seeds, n_rows, -1)
        d = np.asarray(d, np.float64).reshape(n_seeds, n_rows, -1)
    keep = pareto._nondominated_stack(f, problem.objective_signs)
    per_seed = [(seen_a[i][keep[i]], d[i][keep[i]], f[i][keep[i]]) for i in range(n_seeds)]
    ref = _reference(problem, [f for _, _, f in per_seed]) if reference is None else np.asarray(reference, np.float64)
    if ref.shape != (len(problem.objectives),) or not np.all(np.isfinite(ref)):
        raise ValueError(f"reference must be {len(problem.objectives)} finite numbers, got {reference!r}")
    # each seed's hypervolume and knee, on its objectives turned to minimisation once (checked above)
    signs = np.asarray(problem.objective_signs, np.float64)
    fronts = []
    for a, d, f in per_seed:
        g = -signs * f
        hv = pareto._hypervolume_min(g, -signs * ref) if f.shape[1] in (2, 3) else float("nan")
        fronts.append(Front(a, d, f, hv, pareto._knee_min(g) if len(f) else -1))
    return FrontResult(method, tuple(n for n, _, _ in problem.objectives), tuple(s for _, s, _ in problem.objectives),
                       ref, tuple(fronts), n_evals)

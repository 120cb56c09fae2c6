"""Designs that stay good when the parts are not exact: tolerances, robust objectives, sensitivity.

A built arm is never its drawing: link lengths have tolerances, joint zeros are calibrated, the
base is placed by hand. :class:`Tolerances` gives the standard deviations of independent Gaussian
errors of the built arm's parameters around the design; :class:`RobustProblem` is a
:class:`~jaxmorph.problem.Problem` whose reward for an action is a statistic of the nominal
problem's reward over the built arms (so every optimiser runs on it unchanged);
:func:`robust_terms` reports every statistic with its error; :func:`sensitivity` is the gradient
of every term with respect to every physical parameter.

**Which entries are perturbed.** The tolerances apply to the design vector of the space:

* :class:`~jaxmorph.spaces.BoxSpace` and :class:`~jaxmorph.spaces.PhiSpace`: ``L1, L2``
  (``lengths``; ``theta2`` is no parameter of the built arm and is untouched);
* :class:`~jaxmorph.cell.ArmSpace`: all seven entries by kind (``lengths``, ``base`` x and y,
  ``base_angle``, ``offsets``), including entries that are fixed in the space: a fixed base is
  still placed by hand. A perturbed base moves the path relative to the arm, so the built arms are
  scored by the general pipeline (every point solved) even where the nominal uses the fast path;
* :class:`~jaxmorph.arms.NLinkSpace`: the lengths, and the offsets of joints 2..n if the space
  has them.

**Invalid built arms.** The errors are Gaussian, as tolerances are quoted (and as the closed-form
yield of a circle assumes), so a perturbed length can in principle fall below the smallest valid
length (``1e-6`` m), where the nominal reward is NaN. Nothing is clipped (a clipped length would
score an arm that cannot be built as if it could): such a built arm counts as the worst outcome.
It is a failure for the yield, and it makes the mean, CVaR and worst NaN, which every method
treats as an invalid design (``-inf``). With the library's length bounds (>= 5 cm) and millimetre
tolerances this needs a 50-sigma error and never happens in practice.

**Expectations.** ``method="sample"`` uses a fixed sample of ``n_samples`` standard-normal draws
from ``seed`` (NumPy's ``default_rng``), the same for every design (common random numbers): the
robust reward is deterministic, smooth where the nominal is, and differentiable in the design.
Its sampling error is the standard error :func:`robust_terms` returns. ``method="quadrature"``
uses tensor Gauss-Hermite quadrature over the perturbed dimensions (those with a nonzero
tolerance, at most :data:`MAX_QUADRATURE_DIMS`): with ``m`` nodes per dimension it is exact for
polynomials of degree ``<= 2m - 1`` in each parameter, and converges fast for smooth rewards;
the default ``m`` is the largest with ``m^d <= n_samples``. The worst case, CVaR and yield are
defined for either rule (weighted by the quadrature's weights), but a step or a tail is no
polynomial: quadrature is for the mean of a smooth reward.

**Yield** is the probability that coverage stays 1 (every path sample feasible), scored with the
exact feasibility tests even when the problem has a ``temperature``. It is a step function of the
design: its gradient is zero almost everywhere, so it is for scoring and for ranking by a
gradient-free method (grid, CMA-ES, PSO), not for gradients.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks
from jaxmorph import _struct as struct
from jaxmorph.arms import NLinkSpace
from jaxmorph.cell import DESIGN_NAMES, ArmSpace, free_arm_terms
from jaxmorph.criteria import aggregate
from jaxmorph.kinematics import min_at
from jaxmorph.problem import Problem, check_single_task
from jaxmorph.reward import reward_from_terms
from jaxmorph.spaces import BoxSpace, PhiSpace

__all__ = ["Tolerances", "RobustProblem", "robust_terms", "sensitivity", "parameter_names", "STATISTICS",
           "ROBUST_METHODS", "MAX_QUADRATURE_DIMS", "MAX_QUADRATURE_NODES"]

#: The statistics a :class:`RobustProblem` maximises.
STATISTICS = ("mean", "cvar", "worst", "yield")
#: How expectations are computed.
ROBUST_METHODS = ("sample", "quadrature")
#: Gauss-Hermite quadrature is a tensor rule: at most this many perturbed dimensions...
MAX_QUADRATURE_DIMS = 4
#: ...and at most this many nodes in all.
MAX_QUADRATURE_NODES = 4096

_PROBLEM_FIELDS = tuple(f.name for f in dataclasses.fields(Problem))


# ------------------------------------------------------------------------------------------------
# Tolerances and the parameters they apply to.
# ------------------------------------------------------------------------------------------------


@struct.dataclass(eq=False)
class Tolerances:
    """Standard deviations of independent Gaussian errors of a built arm's parameters.

    Args:
      lengths: link lengths [m]; one number for every link or one per link.
      offsets: joint offsets (joint zeros) [rad]; one number or one per offset of the space
        (ArmSpace: joints 1 and 2; NLinkSpace with offsets: joints 2..n).
      base: base position [m]; one number for x and y or ``(sigma_x, sigma_y)`` (ArmSpace).
      base_angle: base rotation [rad] (ArmSpace).

    Each must be finite and >= 0 (ValueError naming the field); whether its length fits the space
    is checked by :class:`RobustProblem` (and :meth:`sigmas`). A pytree: the values are leaves.
    """

    lengths: Any = 0.0
    offsets: Any = 0.0
    base: Any = 0.0
    base_angle: Any = 0.0

    def __post_init__(self):
        for name in ("lengths", "offsets", "base", "base_angle"):
            value = getattr(self, name)
            if not _checks.is_checkable(value):
                continue
            arr = _checks.as_float_array(f"tolerances.{name}", value)
            if arr.ndim > 1 or (name == "base_angle" and arr.size != 1):
                raise ValueError(f"tolerances.{name} must be one number{'' if name == 'base_angle' else ' or a vector'}"
                                 f", got {value!r}")
            if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ValueError(f"tolerances.{name} must be finite and >= 0, got {value!r}")
            if _checks.is_concrete(value):
                object.__setattr__(self, name, np.asarray(arr, np.float64))

    def sigmas(self, space) -> np.ndarray:
        """The standard deviation of every entry of ``space``'s design vector (0 where none
        applies), a float64 NumPy array; ValueError naming the field that does not fit."""
        names, slots = _slots(space)
        out = np.zeros(len(names), np.float64)
        for name, idx in slots.items():
            value = np.asarray(getattr(self, name), np.float64)
            if not idx:
                if np.any(value != 0):
                    raise ValueError(f"tolerances.{name}: a {type(space).__name__} design has no {name} "
                                     "(use an ArmSpace, or NLinkSpace(offsets=True) for offsets)")
                continue
            if value.size not in (1, len(idx)):
                raise ValueError(f"tolerances.{name} must be one number or {len(idx)} (one per entry) for a "
                                 f"{type(space).__name__}, got {value.tolist()}")
            out[list(idx)] = np.broadcast_to(value.reshape(-1), (len(idx),))
        return out


def _slots(space) -> tuple[tuple[str, ...], dict[str, tuple[int, ...]]]:
    """The design entries' names and, by tolerance field, the indices it applies to."""
    if isinstance(space, ArmSpace):
        return DESIGN_NAMES, dict(lengths=(0, 1), base=(2, 3), base_angle=(4,), offsets=(5, 6))
    if isinstance(space, NLinkSpace):
        n = space.n
        names = tuple(f"L{i + 1}" for i in range(n))
        offsets = tuple(range(n, 2 * n - 1)) if space.offsets else ()
        names += tuple(f"offset{i + 2}" for i in range(len(offsets)))
        return names, dict(lengths=tuple(range(n)), base=(), base_angle=(), offsets=offsets)
    if isinstance(space, (BoxSpace, PhiSpace)):
        return ("L1", "L2", "theta2"), dict(lengths=(0, 1), base=(), base_angle=(), offsets=())
    raise TypeError(f"robust designs need a BoxSpace, PhiSpace, ArmSpace or NLinkSpace, got {type(space).__name__}")


def parameter_names(space) -> tuple[str, ...]:
    """The physical parameters of ``space``'s design vector, in order (those a tolerance and
    :func:`sensitivity` apply to): ``("L1", "L2")`` for the paper's spaces, the seven
    :data:`~jaxmorph.cell.DESIGN_NAMES` for an ArmSpace, lengths and offsets for an NLinkSpace."""
    names, slots = _slots(space)
    return tuple(names[i] for i in sorted(i for idx in slots.values() for i in idx))


def _parameter_indices(space) -> tuple[int, ...]:
    _, slots = _slots(space)
    return tuple(sorted(i for idx in slots.values() for i in idx))


# ------------------------------------------------------------------------------------------------
# The nominal problem's terms of designs (not actions).
# ------------------------------------------------------------------------------------------------


def _scoring_problem(problem: Problem, indices) -> Problem:
    """``problem``, its space widened so that the design entries ``indices`` count as it scores
    them: an ArmSpace scores a fixed base by its fixed value and (at the origin, joint 1 free, no
    obstacles) by the fast path, which ignores the base; a built arm's base is where it landed."""
    space = problem.space
    if not isinstance(space, ArmSpace):
        return problem
    extra = set(indices) - set(space.free)
    if not extra:
        return problem
    widened = copy.copy(space)
    object.__setattr__(widened, "free", tuple(sorted(set(space.free) | extra)))
    if {2, 3} & extra:
        object.__setattr__(widened, "fast_path", False)
    return problem.replace(space=widened)


def design_terms(problem: Problem, design):
    """The nominal terms of designs ``(..., D)`` (the space's design vectors, any entries), as
    :meth:`Problem.terms` scores the designs of actions."""
    if isinstance(problem.space, BoxSpace) and (problem.criteria or problem.dynamics is not None):
        return free_arm_terms(design, problem)
    return problem.space.problem_terms(design, problem)


# ------------------------------------------------------------------------------------------------
# The robust problem.
# ------------------------------------------------------------------------------------------------


class RobustProblem(Problem):
    """A problem whose reward is a statistic of ``problem``'s reward over the built arms.

    Args:
      problem: the nominal :class:`~jaxmorph.problem.Problem` (one task).
      tolerances: :class:`Tolerances` (default: none, the nominal problem).
      statistic: one of :data:`STATISTICS`: ``"mean"`` (expected reward), ``"cvar"`` (the mean of
        the worst ``alpha`` fraction), ``"worst"`` (the minimum over the sample or the nodes),
        ``"yield"`` (the probability that coverage stays 1: a step function, for scoring).
      alpha: the CVaR fraction, in (0, 1].
      n_samples: the sample size (``method="sample"``, >= 2), or the node budget of the
        quadrature (``m^d <= n_samples``) unless ``nodes`` is given.
      seed: the sample's seed (common random numbers: the same draws for every design).
      method: ``"sample"`` or ``"quadrature"`` (tensor Gauss-Hermite over the dimensions with a
        nonzero tolerance, at most :data:`MAX_QUADRATURE_DIMS` of them, at most
        :data:`MAX_QUADRATURE_NODES` nodes).
      nodes: quadrature nodes per dimension (>= 1; exact for polynomials of degree ``2 nodes - 1``
        in each parameter).

    Bad values raise ValueError naming the argument. Its fields mirror the nominal's (``task``,
    ``space``, ``kind``, ...), so ``dim``, ``design`` and every method work unchanged;
    ``replace(**changes)`` changes the nominal's fields (``kind=...``, ``temperature=...``) or
    the robust ones. :meth:`terms` are the nominal terms of the action; the robust reward is
    :meth:`__call__`, and :func:`robust_terms` reports every statistic.
    """

    problem: Any = None
    tolerances: Any = None
    statistic: str = struct.static("mean")
    alpha: float = struct.static(0.1)
    n_samples: int = struct.static(64)
    seed: int = struct.static(0)
    method: str = struct.static("sample")
    nodes: Any = struct.static(None)
    perturbed: tuple = struct.static(())

    def __init__(self, problem, tolerances=None, statistic: str = "mean", alpha: float = 0.1, n_samples: int = 64,
                 seed: int = 0, method: str = "sample", nodes: int | None = None, perturbed=None):
        if not isinstance(problem, Problem) or isinstance(problem, RobustProblem):
            raise TypeError(f"problem must be a jaxmorph.Problem (not a RobustProblem), got {type(problem).__name__}")
        check_single_task(problem, "RobustProblem")
        tolerances = Tolerances() if tolerances is None else tolerances
        if not isinstance(tolerances, Tolerances):
            raise TypeError(f"tolerances must be a jaxmorph.robust.Tolerances, got {tolerances!r}")
        _checks.check_choice("statistic", statistic, STATISTICS)
        _checks.check_choice("method", method, ROBUST_METHODS)
        a = _checks.as_real("alpha", alpha)
        if not 0 < a <= 1:
            raise ValueError(f"alpha must lie in (0, 1], got {alpha!r}")
        n_samples = _checks.check_int("n_samples", n_samples, minimum=2)
        seed = _checks.check_int("seed", seed, minimum=0)
        if nodes is not None:
            nodes = _checks.check_int("nodes", nodes, minimum=1)
        if _checks.is_checkable(tolerances):
            sig = tolerances.sigmas(problem.space)
            perturbed = tuple(int(i) for i in np.flatnonzero(sig > 0))
        elif perturbed is None:
            raise ValueError("tolerances are traced: pass perturbed (the design entries with a tolerance) too")
        perturbed = tuple(perturbed)
        if method == "quadrature":
            _quadrature_size(len(perturbed), n_samples, nodes)
        for name in _PROBLEM_FIELDS:
            object.__setattr__(self, name, getattr(problem, name))
        values = dict(problem=problem, tolerances=tolerances, statistic=statistic, alpha=float(a),
                      n_samples=n_samples, seed=seed, method=method, nodes=nodes, perturbed=perturbed)
        for k, v in values.items():
            object.__setattr__(self, k, v)

    def __repr__(self):
        return (f"RobustProblem({self.problem!r}, statistic={self.statistic!r}, method={self.method!r}, "
                f"n_samples={self.n_samples}, perturbed={[parameter_label(self.problem.space, i) for i in self.perturbed]})")

    # -- the built arms ----------------------------------------------------------------------------

    def rule(self) -> tuple[np.ndarray, np.ndarray]:
        """The standard-normal points ``(S, d)`` of the perturbed entries (:attr:`perturbed`) and
        their weights ``(S,)`` (summing to 1): the sample (weights ``1/S``) or the quadrature's
        nodes. NumPy float64, fixed for the problem."""
        d = len(self.perturbed)
        if self.method == "sample":
            z = np.random.default_rng(self.seed).standard_normal((self.n_samples, d))
            return z, np.full(self.n_samples, 1.0 / self.n_samples)
        m = _quadrature_size(d, self.n_samples, self.nodes)
        x, w = np.polynomial.hermite_e.hermegauss(m)
        w = w / math.sqrt(2 * math.pi)
        grids = np.meshgrid(*([x] * d), indexing="ij")
        wgrid = np.meshgrid(*([w] * d), indexing="ij")
        z = np.stack([g.reshape(-1) for g in grids], -1) if d else np.zeros((1, 0))
        weight = np.prod(np.stack([g.reshape(-1) for g in wgrid], -1), -1) if d else np.ones(1)
        return z, weight

    def built(self, design):
        """The built arms of designs ``(..., D)``: ``(..., S, D)`` designs and their weights
        ``(S,)``. Differentiable in ``design`` (the draws are fixed)."""
        design = jnp.asarray(design)
        z, weight = self.rule()
        idx = np.array(self.perturbed, int)
        scale = _sigma_vector(self.tolerances, self.problem.space, design.dtype)[idx]
        delta = jnp.zeros((z.shape[0], design.shape[-1]), design.dtype)
        delta = delta.at[:, idx].set(jnp.asarray(z, design.dtype) * scale)
        return design[..., None, :] + delta, jnp.asarray(weight, design.dtype)

    def built_terms(self, design, exact: bool = False):
        """The nominal terms of the built arms of designs ``(..., D)`` -> leaves ``(..., S)``, and
        the weights ``(S,)``. ``exact``: with the problem's temperature removed (the 0/1 tests)."""
        arms, weight = self.built(design)
        nominal = self.problem
        if exact and nominal.temperature is not None:
            nominal = nominal.replace(temperature=None)
        return design_terms(_scoring_problem(nominal, self.perturbed), arms), weight

    def terms(self, action):
        """The nominal problem's terms of actions ``(..., dim)`` (the drawing, not the built arms)."""
        return self.problem.terms(action)

    def __call__(self, action):
        """The robust reward of actions ``(..., dim)`` -> ``(...)``: :attr:`statistic` over the
        built arms."""
        design = self.problem.design(action)
        if self.statistic == "yield":
            terms, weight = self.built_terms(design, exact=True)
            return jnp.sum(weight * _covered(terms, self.problem), -1)
        terms, weight = self.built_terms(design)
        rewards = reward_from_terms(terms, self.problem.kind)
        return _statistic(rewards, weight, self.statistic, self.alpha)


def _robust_replace(self, **changes):
    """A copy with ``changes``: fields of the nominal problem (``kind``, ``temperature``, ...) are
    applied to it; the robust fields (``tolerances``, ``statistic``, ...) to the copy."""
    nominal = changes.pop("problem", self.problem)
    mirrored = {k: changes.pop(k) for k in list(changes) if k in _PROBLEM_FIELDS}
    if mirrored:
        nominal = nominal.replace(**mirrored)
    fields = dict(tolerances=self.tolerances, statistic=self.statistic, alpha=self.alpha, n_samples=self.n_samples,
                  seed=self.seed, method=self.method, nodes=self.nodes, perturbed=self.perturbed)
    unknown = set(changes) - set(fields)
    if unknown:
        raise TypeError(f"RobustProblem has no fields {sorted(unknown)}")
    fields.update(changes)
    if "tolerances" in changes and _checks.is_checkable(changes["tolerances"]):
        fields["perturbed"] = None
    return RobustProblem(nominal, **fields)


RobustProblem.replace = _robust_replace  # after the class: the pytree decorator installs its own


def parameter_label(space, index: int) -> str:
    return _slots(space)[0][index]


def _sigma_vector(tol: Tolerances, space, dtype):
    names, slots = _slots(space)
    out = jnp.zeros(len(names), dtype)
    for name, idx in slots.items():
        if idx:
            v = jnp.reshape(jnp.asarray(getattr(tol, name), dtype), (-1,))
            out = out.at[np.array(idx)].set(jnp.broadcast_to(v, (len(idx),)))
    return out


def _quadrature_size(d: int, n_samples: int, nodes) -> int:
    """Nodes per dimension of the tensor rule over ``d`` dimensions (ValueError beyond the limits)."""
    if d > MAX_QUADRATURE_DIMS:
        raise ValueError(f"method='quadrature' integrates at most {MAX_QUADRATURE_DIMS} perturbed dimensions by a "
                         f"tensor rule, got {d}: use method='sample'")
    if d == 0:
        return 1
    m = nodes if nodes is not None else int(math.floor(n_samples ** (1.0 / d) + 1e-9))
    if m < 1:
        raise ValueError(f"n_samples={n_samples} gives no quadrature node in {d} dimensions")
    if m ** d > MAX_QUADRATURE_NODES:
        raise ValueError(f"nodes: {m}^{d} = {m ** d} quadrature nodes exceed {MAX_QUADRATURE_NODES}; use fewer nodes "
                         "or method='sample'")
    return m


def _covered(terms, problem) -> jax.Array:
    """1.0 where every path sample is feasible (coverage 1; NaN terms: 0.0)."""
    # a share of samples: one lost sample lowers it by >= 1/n; the threshold absorbs rounding only
    return (terms.coverage >= 1.0 - 0.5 / problem.n_points).astype(terms.coverage.dtype)


def _statistic(rewards, weight, statistic, alpha):
    """``statistic`` of ``rewards`` ``(..., S)`` with weights ``(S,)``; NaN if any built arm is invalid."""
    bad = jnp.any(jnp.isnan(rewards) & (weight > 0), -1)
    safe = jnp.where(jnp.isnan(rewards), 0.0, rewards)
    if statistic == "mean":
        value = jnp.sum(weight * safe, -1)
    elif statistic == "cvar":
        value = aggregate(safe, weight, "cvar", alpha)
    else:  # worst
        value = min_at(jnp.where(weight > 0, safe, jnp.inf))
    return jnp.where(bad, jnp.nan, value)


# ------------------------------------------------------------------------------------------------
# Reporting.
# ------------------------------------------------------------------------------------------------


@jax.jit
def _report(rp: RobustProblem, design):
    terms, weight = rp.built_terms(design)
    exact, _ = rp.built_terms(design, exact=True)
    scoring = _scoring_problem(rp.problem, rp.perturbed)
    nominal = design_terms(scoring, design)
    if rp.problem.temperature is not None:
        nominal_exact = design_terms(_scoring_problem(rp.problem.replace(temperature=None), rp.perturbed), design)
    else:
        nominal_exact = nominal
    return (reward_from_terms(terms, rp.problem.kind), _covered(exact, rp.problem), weight,
            reward_from_terms(nominal, rp.problem.kind), _covered(nominal_exact, rp.problem))


def robust_terms(x, robust_problem: RobustProblem, of: str = "action") -> dict:
    """Every statistic of one action (``of="action"``) or design (``of="design"``, the space's
    design vector) with its error, in float64.

    Returns a dict of floats: ``nominal`` (the drawing's reward), ``nominal_yield`` (1.0 if the
    drawing covers the path), ``mean``, ``cvar``, ``worst``, ``yield``, their errors
    ``mean_se``, ``cvar_se``, ``yield_se`` (sampling standard errors: ``std / sqrt(S)``; for CVaR
    the asymptotic ``std(min(r - VaR, 0)) / (alpha sqrt(S))``; for the yield ``sqrt(p (1 - p) / S)``,
    0 when every or no built arm covers the path, where ``3 / S`` bounds the missed share at 95%),
    NaN for quadrature (exact for polynomials of degree ``degree`` in each parameter) and for the
    worst case (the minimum of the stated sample, no estimate of a population quantity); and
    ``n_evals`` (built arms), ``degree`` (quadrature; else NaN), ``rewards`` and ``weights`` (NumPy
    arrays of the built arms' rewards and weights).
    """
    if not isinstance(robust_problem, RobustProblem):
        raise TypeError(f"robust_problem must be a RobustProblem, got {type(robust_problem).__name__}")
    _checks.check_choice("of", of, ("action", "design"))
    rp = robust_problem
    with jax.enable_x64(True):
        v = _checks.as_float_array(of, x)
        if of == "action":
            if v.shape != (rp.dim,):
                raise ValueError(f"action must have shape ({rp.dim},), got {v.shape}")
            v = np.asarray(rp.problem.design(jnp.asarray(v)), np.float64)
        n_design = len(_slots(rp.problem.space)[0])
        if v.shape != (n_design,):
            raise ValueError(f"design must have shape ({n_design},) for a {type(rp.problem.space).__name__}, got {v.shape}")
        out = _report(rp, jnp.asarray(v))
    rewards, covered, weight, nominal, nominal_cov = (np.asarray(a, np.float64) for a in out)
    return _summary(rewards, covered, weight, rp, float(nominal), float(nominal_cov))


def _summary(rewards, covered, weight, rp, nominal, nominal_cov) -> dict:
    n = len(rewards)
    bad = bool(np.any(np.isnan(rewards)))
    order = np.argsort(np.where(np.isnan(rewards), -np.inf, rewards), kind="stable")
    r, w = rewards[order], weight[order]
    before = np.cumsum(w) - w
    take = np.clip(rp.alpha - before, 0.0, w)
    cvar = float(np.sum(take * r) / rp.alpha)
    mean = float(np.sum(weight * rewards))
    yld = float(np.sum(weight * covered))
    out = dict(nominal=nominal, nominal_yield=nominal_cov, mean=mean, cvar=cvar, worst=float(np.min(rewards)),
               yield_=yld, n_evals=n)
    if rp.method == "sample":
        var_at = r[np.searchsorted(np.cumsum(w), rp.alpha - 1e-12)] if n else np.nan  # the alpha quantile
        out.update(mean_se=float(np.std(rewards, ddof=1) / math.sqrt(n)),
                   cvar_se=float(np.std(np.minimum(rewards - var_at, 0.0), ddof=1) / (rp.alpha * math.sqrt(n))),
                   yield_se=float(math.sqrt(yld * (1 - yld) / n)), degree=float("nan"))
    else:
        m = _quadrature_size(len(rp.perturbed), rp.n_samples, rp.nodes)
        out.update(mean_se=float("nan"), cvar_se=float("nan"), yield_se=float("nan"), degree=float(2 * m - 1))
    if bad:
        out.update(mean=float("nan"), cvar=float("nan"), worst=float("nan"))
    out["yield"] = out.pop("yield_")
    out["worst_se"] = float("nan")
    out["rewards"], out["weights"] = rewards, weight
    return out


# ------------------------------------------------------------------------------------------------
# Sensitivity.
# ------------------------------------------------------------------------------------------------


def _scalar_terms(terms, kind) -> dict:
    out = {k: v for k, v in terms._asdict().items() if k != "criteria"}
    out.update(terms.criteria)
    out["reward"] = reward_from_terms(terms, kind)
    return out


@partial(jax.jit, static_argnums=(2,))
def _sensitivity(problem, design, idx):
    scoring = _scoring_problem(problem, idx)
    at = np.array(idx, int)

    def f(p):
        d = design.at[at].set(p)
        return _scalar_terms(design_terms(scoring, d), problem.kind)

    return f(design[at]), jax.jacfwd(f)(design[at])  # few parameters, many terms: forward mode


def sensitivity(design, problem: Problem) -> dict:
    """The gradient of every scalar term of ``problem.terms`` (``terms.criteria`` entries included)
    and of the reward with respect to every physical parameter of the design, in float64.

    Args:
      design: the space's design vector (:func:`parameter_names` lists its physical entries; an
        ArmSpace's seven entries, fixed ones included, any values).
      problem: a :class:`~jaxmorph.problem.Problem` (a :class:`RobustProblem`'s nominal is used).

    Returns:
      ``{term: {parameter: d term / d parameter}}`` (floats; per metre or per radian), with the
      terms' values under ``"value"`` of each: ``out["reward"]["L1"]`` and
      ``out["reward"]["value"]``. Multiply by a tolerance to compare parameters.

    Exact 0/1 feasibility has zero gradient almost everywhere, so without a ``temperature``
    the coverage terms (and a reward through them) say nothing here; with the problem's
    ``temperature`` the tests are sigmoids and the coverage terms become differentiable.
    """
    if isinstance(problem, RobustProblem):
        problem = problem.problem
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a jaxmorph.Problem, got {type(problem).__name__}")
    space = problem.space
    names = _slots(space)[0]
    idx = _parameter_indices(space)
    with jax.enable_x64(True):
        d = _checks.as_float_array("design", design)
        if d.shape != (len(names),):
            raise ValueError(f"design must have shape ({len(names)},) for a {type(space).__name__} ({names}), got "
                             f"shape {d.shape}")
        _checks.check_finite("design", d)
        values, jac = _sensitivity(problem, jnp.asarray(d), idx)
    out = {}
    for term, value in values.items():
        row = {names[i]: float(g) for i, g in zip(idx, np.asarray(jac[term], np.float64))}
        row["value"] = float(value)
        out[term] = row
    return out

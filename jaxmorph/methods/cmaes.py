"""CMA-ES, the (mu/mu_w, lambda) covariance matrix adaptation evolution strategy, fully jitted.

The algorithm and its default strategy parameters follow N. Hansen, "The CMA Evolution Strategy:
A Tutorial" (arXiv:1604.00772), Table 1 and Sections 3-4: log-weighted recombination of the ``mu``
best of ``lambda`` samples, cumulative step-size adaptation (CSA) with the ``h_sigma`` stall of the
rank-one path, and the rank-one plus rank-mu covariance update with the tutorial's negative
weights for the ``lambda - mu`` worst samples (active CMA, the tutorial's default;
``active=False`` drops them). The covariance is eigendecomposed every generation
(``jnp.linalg.eigh``; ``dim`` is 1 or 3 here).

Paper settings (Appendix B, Table B.1, for the circle's phi): ``lambda = 12``, ``mu = 6``, 60
generations = 720 evaluations, mean started at the centre of the bounds, ``sigma0 = 0.2 x range``,
sigma clipped to ``[1e-4, 0.5 x range]``, elitist, clipped to the bounds. Here every length is in
**action units** (the box ``[-1, 1]^dim``, so ``range = 2``) and sigma is clipped to
``[sigma_min, sigma_max] x range``: ``sigma0 = 0.4`` and ``sigma`` in ``[2e-4, 1.0]``. For the
circle's phi space one action unit is ``pi/4 - eps`` = 0.784 rad, so the paper's ``sigma0`` and
upper clip are exactly ours. Its lower clip is quoted as ``1e-4`` with no factor of the range;
``sigma_min`` is a fraction of the range like the other two, so the default floor is
``1e-4 x range`` = 1.6e-4 rad of phi.

Design choices (all documented on :class:`CMAESConfig`):

* **Bounds**: every sample ``x ~ N(m, sigma^2 C)`` is repaired into the box before it is
  evaluated, and the *unrepaired* sample enters the ranking and the covariance update.

  - ``"clip"`` (the paper's): evaluate ``clip(x)``; after recombination the new mean is clipped
    into the box too, and both evolution paths use this actual mean shift. The mean and the
    recommendation therefore never leave the box. (Updating with the clipped points instead
    lets the selected clipped steps point at a face generation after generation, so the CSA path
    lengthens and ``sigma`` does not shrink; leaving the mean unclipped lets it drift outside,
    where the reward is flat beyond a face. The two alternatives, compared: docs/methods.md.)
  - ``"reflect"``: evaluate ``x`` mirrored at the faces; CMA-ES then optimises
    ``reward(reflect(x))`` over all of ``R^n``, a continuous mirror-periodic function whose maxima
    include the box's, so the mean is left where it is (it stands for ``reflect(mean)``).
* **Elitism** (``elitist=True``): the best point evaluated so far competes with the ``lambda`` new
  samples in the ranking using its stored reward (it is not evaluated again, so a generation still
  costs ``lambda`` evaluations); the best ``lambda`` of the ``lambda + 1`` candidates get the usual
  rank weights and the last is dropped. The elite's step ``(x_best - m) / sigma`` is shortened to a
  Mahalanobis length of at most ``sqrt(n) + 2n / (n + 2)`` (as pycma does for injected solutions),
  so an old elite cannot inflate the evolution paths or the covariance.
* **Numerical guards**: the theta2 axis of the box never enters the reward, so along it selection
  is neutral and the covariance's condition number grows without bound as the other axes converge.
  After each update the eigenvalues of ``C`` are capped at ``max_condition`` times the smallest one
  (default ``1e6`` in float32, ``1e14`` in float64); capping the largest (not raising the smallest)
  never limits the precision reached along the axes that matter. The principal standard
  deviations ``sigma sqrt(eig C)`` are also kept in ``[eps x range, sigma_max x range]`` (``eps`` the
  dtype's machine epsilon): wider than the box is useless, and narrower than ``eps`` cannot move a
  point, while without the floor ``C`` keeps shrinking once ``sigma`` sits at ``sigma_min`` and
  would underflow in long runs.
* **Recommendation** (GREEDY): the current mean, repaired like a sample: with ``"clip"`` the mean
  is already inside, so this is the mean itself; with ``"reflect"`` it is ``reflect(mean)``. The
  mean is the strategy's own estimate of the optimum; BEST (the best evaluated point) is tracked
  by the driver.

All state updates are array programs: no Python loop runs inside ``ask`` or ``tell``.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import numpy as np

from jaxmorph import _checks, _random
from jaxmorph.methods.core import Method, from_ask_tell, keep_best, nan_to_neginf
from jaxmorph.methods.registry import register

__all__ = ["CMAESConfig", "CMAESState", "AskTell", "Strategy", "ask_tell", "build", "repair", "strategy"]

BOUNDS = ("clip", "reflect")

#: Width of the action box ``[-1, 1]`` along each coordinate.
ACTION_RANGE = 2.0


@struct.dataclass
class CMAESConfig:
    """CMA-ES settings. The defaults are the paper's (Appendix B, Table B.1) but for ``sigma_min``,
    a fraction of the range where the paper quotes an absolute 1e-4; what the paper leaves open
    (the tutorial's rank-one and active updates besides rank-mu, ``max_condition``) follows the
    module docstring. ``sigma_init``, ``sigma_min``, ``sigma_max`` and ``max_condition`` are
    pytree leaves (a :func:`~jaxmorph.methods.sweep` can vmap over them); the other fields are
    static.

    Args:
      popsize: ``lambda``, samples (reward evaluations) per generation.
      mu: parents recombined per generation (default ``popsize // 2``).
      generations: default number of generations; the default budget is ``popsize * generations``.
      sigma_init: initial step size as a fraction of the action range (2): ``sigma0 = 0.2 x 2``.
      sigma_min, sigma_max: the step size is clipped to ``[sigma_min, sigma_max] x range``.
      elitist: let the best point evaluated so far compete in each generation's ranking (see the
        module docstring).
      bounds: ``"clip"`` or ``"reflect"`` samples into the box before evaluating them (see the
        module docstring).
      active: use the tutorial's negative weights for the worst ``lambda - mu`` samples (active
        CMA, the tutorial's default; ``False``: positive weights only).
      max_condition: cap on the condition number of ``C`` (``None``: 1e6 in float32, 1e14 in
        float64).
    """

    popsize: int = struct.field(pytree_node=False, default=12)
    mu: int | None = struct.field(pytree_node=False, default=None)
    generations: int = struct.field(pytree_node=False, default=60)
    sigma_init: float = 0.2
    sigma_min: float = 1e-4
    sigma_max: float = 0.5
    elitist: bool = struct.field(pytree_node=False, default=True)
    bounds: str = struct.field(pytree_node=False, default="clip")
    active: bool = struct.field(pytree_node=False, default=True)
    max_condition: float | None = None

    def __post_init__(self):
        _checks.check_int("popsize", self.popsize, minimum=2)
        if self.mu is not None:
            _checks.check_int("mu", self.mu, minimum=1)
            if self.mu > self.popsize:
                raise ValueError(f"mu must be <= popsize={self.popsize}, got {self.mu!r}")
        _checks.check_int("generations", self.generations)
        sigmas = (self.sigma_init, self.sigma_min, self.sigma_max)
        if _checks.is_concrete(sigmas):  # not traced (a sweep) nor placeholders (unflatten)
            for name in ("sigma_init", "sigma_min", "sigma_max"):
                _checks.check_real_type(name, getattr(self, name))
                _checks.check_positive_finite(name, getattr(self, name))
            if not self.sigma_min < self.sigma_max:
                raise ValueError(
                    f"sigma_min must be < sigma_max, got sigma_min={self.sigma_min!r}, sigma_max={self.sigma_max!r}"
                )
            if not self.sigma_min <= self.sigma_init <= self.sigma_max:
                raise ValueError(
                    f"sigma_init must lie in [sigma_min, sigma_max] = [{self.sigma_min!r}, {self.sigma_max!r}], "
                    f"got {self.sigma_init!r}"
                )
        if not isinstance(self.elitist, bool):
            raise TypeError(f"elitist must be a bool, got {self.elitist!r}")
        if not isinstance(self.active, bool):
            raise TypeError(f"active must be a bool, got {self.active!r}")
        _checks.check_choice("bounds", self.bounds, BOUNDS)
        if self.max_condition is not None and _checks.is_concrete(self.max_condition):
            _checks.check_real_type("max_condition", self.max_condition)
            if not (math.isfinite(self.max_condition) and self.max_condition > 1):
                raise ValueError(f"max_condition must be finite and > 1, got {self.max_condition!r}")

    @property
    def n_parents(self) -> int:
        return self.popsize // 2 if self.mu is None else self.mu


class Strategy(NamedTuple):
    """Default strategy parameters for dimension ``n`` (Hansen's tutorial, Table 1); Python floats."""

    weights: np.ndarray  #: ``(lambda,)`` rank weights: positive ones sum to 1, the rest <= 0
    mueff: float
    c_sigma: float
    d_sigma: float
    c_c: float
    c_1: float
    c_mu: float
    chi_n: float  #: ``E||N(0, I)||``


def strategy(n: int, popsize: int, mu: int, active: bool = False) -> Strategy:
    """The tutorial's default strategy parameters for dimension ``n``.

    Args:
      n: search-space dimension.
      popsize: ``lambda``.
      mu: number of positive weights.
      active: also return the negative weights of active CMA (else they are zero).

    Returns:
      :class:`Strategy`.
    """
    ranks = np.arange(1, popsize + 1, dtype=np.float64)
    # the tutorial's w'_i = ln((lambda + 1) / 2) - ln i for mu = lambda // 2; for another mu the
    # same log profile shifted to cross zero after rank mu: w'_i = ln(mu + 1/2) - ln i
    top = (popsize + 1) / 2 if mu == popsize // 2 else mu + 0.5
    w_prime = np.log(top) - np.log(ranks)
    pos, neg = np.maximum(w_prime[:mu], 0.0), np.minimum(w_prime[mu:], 0.0)
    mueff = pos.sum() ** 2 / np.sum(pos**2)
    c_sigma = (mueff + 2) / (n + mueff + 5)
    d_sigma = 1 + 2 * max(0.0, math.sqrt((mueff - 1) / (n + 1)) - 1) + c_sigma
    c_c = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    c_1 = 2 / ((n + 1.3) ** 2 + mueff)
    c_mu = min(1 - c_1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
    weights = np.zeros(popsize)
    weights[:mu] = pos / pos.sum()
    if active and c_mu > 0 and np.any(neg < 0):  # (c_mu = 0 when mu = 1: no rank-mu update)
        mueff_neg = neg.sum() ** 2 / np.sum(neg**2)
        alpha_mu = 1 + c_1 / c_mu
        alpha_mueff = 1 + 2 * mueff_neg / (mueff + 2)
        alpha_posdef = (1 - c_1 - c_mu) / (n * c_mu)
        weights[mu:] = min(alpha_mu, alpha_mueff, alpha_posdef) * neg / np.abs(neg).sum()
    chi_n = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n**2))
    return Strategy(weights, float(mueff), c_sigma, d_sigma, c_c, c_1, c_mu, chi_n)


def repair(x: jax.Array, how: str) -> jax.Array:
    """Map points into ``[-1, 1]`` by clipping or by mirror reflection at the faces."""
    if how == "clip":
        return jnp.clip(x, -1.0, 1.0)
    t = jnp.mod(x + 1.0, 2 * ACTION_RANGE)  # period 4: up the box, then back down
    return jnp.clip(jnp.where(t <= ACTION_RANGE, t, 2 * ACTION_RANGE - t) - 1.0, -1.0, 1.0)


class CMAESState(NamedTuple):
    """The strategy's state (a pytree)."""

    mean: jax.Array  #: ``(n,)``
    sigma: jax.Array  #: ``()`` step size, action units
    cov: jax.Array  #: ``(n, n)`` covariance ``C``
    eigvecs: jax.Array  #: ``(n, n)`` ``B``, columns are eigenvectors of ``C``
    eigvals: jax.Array  #: ``(n,)`` eigenvalues ``D^2`` of ``C``
    p_sigma: jax.Array  #: ``(n,)`` conjugate evolution path
    p_c: jax.Array  #: ``(n,)`` evolution path
    generation: jax.Array  #: ``()`` int32, generations completed
    best_x: jax.Array  #: ``(n,)`` the (unrepaired) sample of the best evaluation so far: the elite
    best_r: jax.Array  #: ``()`` its reward (``-inf`` before any evaluation)
    samples: jax.Array  #: ``(lambda, n)`` the last generation's unrepaired samples


class AskTell(NamedTuple):
    """The strategy as ask/tell functions (see :func:`~jaxmorph.methods.core.from_ask_tell`)."""

    init: Callable
    ask: Callable
    tell: Callable
    recommend: Callable


def ask_tell(config: CMAESConfig) -> AskTell:
    """CMA-ES for ``config`` as ``init``, ``ask``, ``tell`` and ``recommend`` functions.

    ``init(key, problem) -> state``; ``ask(state, key, problem) -> (actions (lambda, n), state)``
    (already repaired into the box); ``tell(state, actions, rewards, key, problem) -> state``;
    ``recommend(state, problem) -> action``. ``tell`` must receive the state returned by the
    ``ask`` that produced ``actions``: it holds the unrepaired samples the update uses.
    """
    lam, mu = config.popsize, config.n_parents
    s_lo, s_hi = config.sigma_min * ACTION_RANGE, config.sigma_max * ACTION_RANGE

    def init(key, problem):
        n, dtype = problem.dim, jnp.result_type(float)
        eye = jnp.eye(n, dtype=dtype)
        return CMAESState(
            mean=jnp.zeros((n,), dtype),  # the centre of [-1, 1]^n
            sigma=jnp.asarray(config.sigma_init * ACTION_RANGE, dtype),
            cov=eye,
            eigvecs=eye,
            eigvals=jnp.ones((n,), dtype),
            p_sigma=jnp.zeros((n,), dtype),
            p_c=jnp.zeros((n,), dtype),
            generation=jnp.asarray(0, jnp.int32),
            best_x=jnp.zeros((n,), dtype),
            best_r=jnp.asarray(-jnp.inf, dtype),
            samples=jnp.zeros((lam, n), dtype),
        )

    def ask(state, key, problem):
        z = _random.normal(key, (lam, problem.dim), state.mean.dtype)
        y = (z * jnp.sqrt(state.eigvals)) @ state.eigvecs.T  # y_k = B D z_k ~ N(0, C)
        x = state.mean + state.sigma * y
        return repair(x, config.bounds), state._replace(samples=x)

    def tell(state, actions, rewards, key, problem):
        n, dtype = problem.dim, state.mean.dtype
        st = strategy(n, lam, mu, config.active)
        weights = jnp.asarray(st.weights, dtype)
        m, sigma, b = state.mean, state.sigma, state.eigvecs
        inv_sqrt_c = (b / jnp.sqrt(state.eigvals)) @ b.T  # C^(-1/2) = B D^-1 B^T

        # --- rank the candidates (NaN rewards rank last) ---------------------------------
        # `actions` are the repaired samples that were evaluated; the update uses the unrepaired
        # ones, kept in the state by `ask` (see the module docstring)
        r = nan_to_neginf(rewards).astype(dtype)
        x = state.samples
        y = (x - m) / sigma
        fit = r
        if config.elitist:
            y_e = (state.best_x - m) / sigma
            limit = math.sqrt(n) + 2 * n / (n + 2)
            maha = jnp.linalg.norm(inv_sqrt_c @ y_e)
            y_e = y_e * jnp.minimum(1.0, limit / jnp.maximum(maha, jnp.finfo(dtype).tiny))
            y = jnp.concatenate([y, y_e[None]], axis=0)
            fit = jnp.concatenate([fit, state.best_r[None]])  # last: ties favour new samples
        order = jnp.argsort(-fit, stable=True)[:lam]
        y_sorted = y[order]

        # --- recombination: the new mean --------------------------------------------------
        y_w = jnp.maximum(weights, 0.0) @ y_sorted
        mean = m + sigma * y_w
        if config.bounds == "clip":  # the mean stays in the box; the paths see its actual shift
            mean = jnp.clip(mean, -1.0, 1.0)
            y_w = (mean - m) / sigma

        # --- step-size path and h_sigma ---------------------------------------------------
        p_sigma = (1 - st.c_sigma) * state.p_sigma + math.sqrt(
            st.c_sigma * (2 - st.c_sigma) * st.mueff
        ) * (inv_sqrt_c @ y_w)
        g = state.generation + 1
        ps_norm = jnp.linalg.norm(p_sigma)
        denom = jnp.sqrt(1 - jnp.power(jnp.asarray(1 - st.c_sigma, dtype), 2 * g))
        h_sigma = (ps_norm / denom < (1.4 + 2 / (n + 1)) * st.chi_n).astype(dtype)

        # --- covariance: rank-one and rank-mu updates -------------------------------------
        p_c = (1 - st.c_c) * state.p_c + h_sigma * math.sqrt(st.c_c * (2 - st.c_c) * st.mueff) * y_w
        if config.active:  # negative weights act on steps rescaled to Mahalanobis length sqrt(n)
            maha2 = jnp.sum((y_sorted @ inv_sqrt_c) ** 2, axis=1)
            w_cov = jnp.where(weights >= 0, weights, weights * n / jnp.maximum(maha2, jnp.finfo(dtype).tiny))
        else:
            w_cov = weights
        delta_h = (1 - h_sigma) * st.c_c * (2 - st.c_c)
        decay = 1 + st.c_1 * delta_h - st.c_1 - st.c_mu * float(np.sum(st.weights))
        rank_mu = (y_sorted * w_cov[:, None]).T @ y_sorted
        cov = decay * state.cov + st.c_1 * jnp.outer(p_c, p_c) + st.c_mu * rank_mu

        # --- step size (CSA), clipped -----------------------------------------------------
        sigma = sigma * jnp.exp((st.c_sigma / st.d_sigma) * (ps_norm / st.chi_n - 1))
        sigma = jnp.clip(sigma, s_lo, s_hi)

        # --- eigendecomposition with numerical guards ---------------------------------------
        cov = 0.5 * (cov + cov.T)
        eigvals, eigvecs = jnp.linalg.eigh(cov)
        eps = jnp.finfo(dtype).eps
        eigvals = jnp.maximum(eigvals, jnp.max(eigvals) * eps)  # positive despite round-off
        # principal standard deviations sigma * sqrt(eigval) stay in [eps x range, sigma_max x range]
        eigvals = jnp.clip(eigvals, (eps * ACTION_RANGE / sigma) ** 2, (s_hi / sigma) ** 2)
        max_cond = config.max_condition
        if max_cond is None:  # the default: 1e6 in float32, 1e14 in float64
            max_cond = 1e6 if jnp.finfo(dtype).bits <= 32 else 1e14
        eigvals = jnp.minimum(eigvals, jnp.min(eigvals) * max_cond)  # cap the largest
        cov = (eigvecs * eigvals) @ eigvecs.T
        cov = 0.5 * (cov + cov.T)

        # --- the elite: best point evaluated so far ---------------------------------------
        best_x, best_r = keep_best(x, r[:lam], state.best_x, state.best_r)
        return CMAESState(mean, sigma, cov, eigvecs, eigvals, p_sigma, p_c, g, best_x, best_r, state.samples)

    def recommend(state, problem):
        return repair(state.mean, config.bounds)

    return AskTell(init, ask, tell, recommend)


def build(config: CMAESConfig) -> Method:
    """The CMA-ES :class:`~jaxmorph.methods.core.Method` for ``config``."""
    fns = ask_tell(config)
    budget = config.popsize * config.generations
    return from_ask_tell("cmaes", *fns, config.popsize, budget, config)


register("cmaes", CMAESConfig, build)

"""Bayesian optimisation: a Gaussian process with an RBF kernel and expected improvement, jitted.

The paper's Table B.1 (Appendix B) gives BO's settings for the circle's 1-D ``phi`` only: 5
initial points uniform in the bounds, 40 iterations (45 evaluations), an RBF kernel with
lengthscale 0.12 and noise 1e-10, expected improvement (EI) with ``xi = 0.01``, maximised over a
grid of 2,000 points inside the bounds. On a 1-D space the defaults here are those, with these
differences (each is a config field):

* ``xi`` defaults to 0 (plain EI, as in Jones et al. 1998), not 0.01; see Targets below.
* Rewards are standardised before the fit, so ``noise`` and ``xi`` are in standardised units (the
  paper does not say in which units its GP works), and in float32 a ``jitter`` of 1e-5 is added to
  the diagonal (see Numerics).
* Table B.1's seed 0 is not a config field: the seeds are :func:`jaxmorph.optimize`'s.

The paper runs BO on the circle only and gives no settings for more search dimensions (the
ellipse and the rectangle). There ``n_init``, ``n_iter``, ``noise`` and ``xi`` are as in 1-D, the
lengthscale is the 1-D one as the same fraction of each coordinate's range, and the rest is
jaxmorph's own: a random candidate set plus ``n_local`` perturbations of the incumbent instead of
a grid, observations floored at a quantile (``floor_quantile``), and ``dims="effective"``, which
leaves out theta2. What ``xi`` and ``floor_quantile`` change, measured: docs/methods.md.

Everything is an array program over fixed-size buffers, so one seed is a ``lax.scan`` and many
seeds are a ``vmap``: the observations live in a buffer of capacity ``n_init + n_iter`` with a
validity mask, and the GP is fitted to the masked buffer exactly (masked rows and columns of the
kernel matrix are replaced by the identity and their targets by 0, which leaves the posterior at
every point identical to the GP on the valid observations alone). When a run is given a larger
budget than the buffer holds, each new observation replaces the worst one in the buffer.

Units. The GP works in action units (the box ``[-1, 1]`` per coordinate). The paper's lengthscale
0.12 is in units of its design variable ``phi`` (radians; Table B.1 optimises ``sin(2 phi)``). On
the circle's :class:`~jaxmorph.spaces.PhiSpace`, ``phi = pi/4 + (pi/4 - eps) u``, so one action
unit is ``pi/4 - eps`` radians and the paper's lengthscale is ``0.12 / (pi/4 - eps)`` = 0.15298
action units for ``eps = 1e-3``. ``lengthscale=None`` (default) takes the space's
:meth:`~jaxmorph.spaces.Space.length_scale`: exactly that on a PhiSpace, and the same value (the
same fraction, 7.6%, of each coordinate's range) on the box and any other space.

Dimensions. On the 3-D box the reward does not depend on theta2 (the space's
:attr:`~jaxmorph.spaces.Space.effective_dims`); with ``dims="effective"`` (default) the GP and the
acquisition work on (L1, L2) only and theta2 is held at the centre of its range, as for the grid.
``dims="all"`` searches every action coordinate (an isotropic kernel then spends evaluations
learning that theta2 does not matter).

Acquisition. In 1-D, EI is maximised over a uniform grid of ``n_candidates`` points over
``[-1, 1]`` (the paper's grid of 2,000). In more dimensions, over a fixed random candidate set of
``n_candidates`` points drawn once per seed from its key, plus ``n_local`` fresh Gaussian
perturbations of the incumbent (scales log-spaced from ``lengthscale`` down to
``lengthscale / 100``, clipped to the box) at every step, which lets BO refine below the spacing
of the fixed set. If EI underflows to 0 at every candidate, the candidate with the largest
standardised improvement ``(mu - y_best - xi) / sigma`` is taken instead.

Targets. Rewards are standardised (mean 0, standard deviation 1 over the observations) before the
fit, and ``xi`` is in those standardised units.

* ``xi``. On the circle the reward ``sin(2 phi)`` is flat at the top (neighbouring grid points near
  45 deg differ by 2.4e-6), while ``xi = 0.01`` asks for an improvement of about 3e-3: EI then
  keeps exploring once the top is found instead of refining it, which is why the default is 0.
* ``floor_quantile``. The ellipse and rectangle rewards span a large range (an arm that reaches
  nothing scores about -5, the optimum about 0.65) with cliffs where coverage is lost; a
  stationary GP fitted to all of it rings around the cliffs, and after standardisation the
  differences that matter near the optimum are tiny. Observations below the ``floor_quantile``
  quantile of the observed rewards are therefore raised to it before standardising: the GP
  models the best observations in detail and sees the rest as a flat floor (EI does not need to
  know how bad a bad region is). ``"auto"`` (default) uses no floor with one search dimension
  (45 points resolve a 1-D function, and the floor's kink would distort the fit of the flat top)
  and 0.75 with more.

Numerics. ``noise`` (1e-10, the paper's) is added to the kernel diagonal. In float32 that is far
below rounding: the kernel matrix of clustered points (BO clusters them near the optimum) is
singular to working precision, and its factorisation would amplify rounding errors into the
posterior by the condition number. ``jitter=None`` therefore adds 1e-5 in float32 and nothing in
float64 (the diagonal is ``1 + noise + jitter`` with unit signal variance on standardised
targets). The kernel matrix is factorised with ``eigh`` (see :func:`fit_gp`).

Recommendation (GREEDY): the best observed point (equal to BEST); not the posterior-mean maximum,
which would need one more evaluation to score and can lie off the observed data.
"""

from __future__ import annotations

from typing import NamedTuple

from jaxmorph import _struct as struct
import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.stats import norm

from jaxmorph import _checks, _random
from jaxmorph.methods.core import Evals, Method, nan_to_neginf
from jaxmorph.methods.registry import register

__all__ = [
    "BOConfig",
    "GP",
    "build",
    "fit_gp",
    "posterior",
    "expected_improvement",
    "rbf",
    "standardize",
    "default_jitter",
]

DIMS = ("effective", "all")
#: The floor quantile ``floor_quantile="auto"`` uses with more than one search dimension.
AUTO_FLOOR_QUANTILE = 0.75


@struct.dataclass
class BOConfig:
    """Settings of Bayesian optimisation. On a 1-D space the defaults are the paper's (Table B.1)
    except ``xi`` (0, not 0.01), and the GP sees standardised rewards and, in float32, a
    ``jitter``; with more search dimensions the candidate set, ``n_local``, ``floor_quantile`` and
    ``dims`` are jaxmorph's own (the paper gives no settings there); see the module docstring.
    ``lengthscale``, ``noise``, ``jitter`` and ``xi`` are pytree leaves (a
    :func:`~jaxmorph.methods.sweep` can vmap over them); the other fields are static.

    Args:
      n_init: initial points drawn uniformly from the box (by ``init``; the first ``n_init``
        steps evaluate them, so a budget of at most ``n_init`` evaluates initial points only).
      n_iter: default number of EI iterations (one evaluation each); the default budget is
        ``n_init + n_iter`` and the observation buffer holds that many points.
      lengthscale: RBF lengthscale in action units (``None``: the space's
        :meth:`~jaxmorph.spaces.Space.length_scale`, the paper's 0.12 rad of phi, see the module
        docstring; 0.15298 for the circle's PhiSpace).
      noise: observation noise variance added to the kernel diagonal (standardised units).
      jitter: extra diagonal for a numerically stable fit (``None``: 1e-5 in float32, 0 in float64).
      xi: EI exploration margin, in standardised reward units (the paper's 0.01; default 0, see the
        module docstring).
      n_candidates: acquisition candidates: the 1-D grid size, or the fixed random set in more
        dimensions.
      n_local: Gaussian perturbations of the incumbent added to the candidates at each step
        (more than one search dimension only; the paper's 1-D acquisition is the grid alone).
      floor_quantile: observations below this quantile of the observed rewards are raised to it
        before standardising (``None``: plain standardisation; ``"auto"``: none with one search
        dimension, 0.75 with more).
      dims: ``"effective"`` (search only the coordinates the reward depends on) or ``"all"``.
    """

    n_init: int = struct.field(pytree_node=False, default=5)
    n_iter: int = struct.field(pytree_node=False, default=40)
    lengthscale: float | None = None
    noise: float = 1e-10
    jitter: float | None = None
    xi: float = 0.0
    n_candidates: int = struct.field(pytree_node=False, default=2000)
    n_local: int = struct.field(pytree_node=False, default=256)
    floor_quantile: float | str | None = struct.field(pytree_node=False, default="auto")
    dims: str = struct.field(pytree_node=False, default="effective")

    def __post_init__(self):
        _checks.check_int("n_init", self.n_init)
        _checks.check_int("n_iter", self.n_iter)
        _checks.check_int("n_candidates", self.n_candidates)
        _checks.check_int("n_local", self.n_local, minimum=0)
        if self.lengthscale is not None:
            _checks.check_positive_finite("lengthscale", self.lengthscale)
        _checks.check_nonnegative_finite("noise", self.noise)
        if self.jitter is not None:
            _checks.check_nonnegative_finite("jitter", self.jitter)
        _checks.check_nonnegative_finite("xi", self.xi)
        q = self.floor_quantile
        if not (q is None or q == "auto"):
            if isinstance(q, (str, bool)) or not isinstance(q, (int, float)) or not 0.0 <= q <= 1.0:
                raise ValueError(f"floor_quantile must be a number in [0, 1], 'auto' or None, got {q!r}")
        _checks.check_choice("dims", self.dims, DIMS)


# ----------------------------------------------------------------------------------------------
# Gaussian process pieces (pure functions, also used by the tests)
# ----------------------------------------------------------------------------------------------


def default_jitter(dtype) -> float:
    """Extra kernel diagonal for a numerically stable fit in ``dtype``: 1e-5 (float32), 0 (float64)."""
    return 1e-5 if jnp.finfo(dtype).bits <= 32 else 0.0


def rbf(x1: jax.Array, x2: jax.Array, lengthscale) -> jax.Array:
    """RBF kernel ``exp(-|x1 - x2|^2 / (2 l^2))`` with unit variance: ``(n, d), (m, d) -> (n, m)``."""
    # A sum over the (few) coordinates of 2-D differences: exact, and much faster on XLA:CPU than
    # reducing a (n, m, d) array over its short last axis.
    d2 = sum((x1[:, j, None] - x2[None, :, j]) ** 2 for j in range(x1.shape[-1]))
    return jnp.exp(-0.5 * d2 / lengthscale**2)


def standardize(y: jax.Array, mask: jax.Array, floor_quantile=None) -> jax.Array:
    """Standardised targets over the valid entries (``mask``); invalid entries become 0.

    With ``floor_quantile``, valid values below that quantile of the valid values are raised to it
    first. A constant target gets standard deviation 1.
    """
    n = jnp.maximum(jnp.sum(mask), 1)
    if floor_quantile is not None:
        floor = jnp.nanquantile(jnp.where(mask, y, jnp.nan), floor_quantile)
        y = jnp.maximum(y, floor)
    y = jnp.where(mask, y, 0.0)
    mean = jnp.sum(y) / n
    var = jnp.sum(jnp.where(mask, (y - mean) ** 2, 0.0)) / n
    std = jnp.sqrt(var)
    std = jnp.where(std > 0, std, 1.0)
    return jnp.where(mask, (y - mean) / std, 0.0)


class GP(NamedTuple):
    """A GP fitted to a masked buffer, as the eigendecomposition ``K = Q diag(lam) Q^T``."""

    x: jax.Array  #: (n, d) inputs (invalid rows are ignored)
    mask: jax.Array  #: (n,) validity
    q: jax.Array  #: (n, n) eigenvectors of the masked kernel matrix
    lam: jax.Array  #: (n,) its eigenvalues (>= the diagonal term)
    alpha: jax.Array  #: (n,) ``K^-1 y``
    lengthscale: jax.Array


def fit_gp(x: jax.Array, y: jax.Array, mask: jax.Array, lengthscale, diag) -> GP:
    """Fit a zero-mean, unit-variance RBF GP to the valid rows of ``(x, y)``.

    The kernel matrix is factorised by ``eigh`` rather than Cholesky: XLA:CPU's triangular solve
    with many right-hand sides is slow, and clamping the eigenvalues at ``diag`` keeps the factor
    well defined whatever rounding does (no NaN from a failed Cholesky).

    Args:
      x: ``(n, d)`` inputs; y: ``(n,)`` (standardised) targets; mask: ``(n,)`` validity.
      lengthscale: RBF lengthscale; diag: noise + jitter added to the diagonal.
    """
    m = mask.astype(x.dtype)
    k = rbf(x, x, lengthscale) * m[:, None] * m[None, :]
    k = k + jnp.diag(jnp.where(mask, diag, 1.0))
    lam, q = jnp.linalg.eigh(k)
    lam = jnp.maximum(lam, jnp.maximum(diag, jnp.finfo(x.dtype).tiny))
    alpha = q @ ((q.T @ jnp.where(mask, y, 0.0)) / lam)
    return GP(x, mask, q, lam, alpha, jnp.asarray(lengthscale, x.dtype))


def posterior(gp: GP, xs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Posterior mean and standard deviation at ``xs`` ``(m, d)``."""
    ks = rbf(xs, gp.x, gp.lengthscale) * gp.mask.astype(xs.dtype)[None, :]
    mean = ks @ gp.alpha
    v = ks @ gp.q
    var = 1.0 - jnp.sum(v * v / gp.lam, axis=-1)
    return mean, jnp.sqrt(jnp.maximum(var, 0.0))


def expected_improvement(mean, std, best, xi) -> jax.Array:
    """EI for maximisation: ``E[max(f - best - xi, 0)]`` under ``f ~ N(mean, std^2)``."""
    imp = mean - best - xi
    safe = jnp.where(std > 0, std, 1.0)
    z = imp / safe
    ei = imp * norm.cdf(z) + std * norm.pdf(z)
    return jnp.where(std > 0, ei, jnp.maximum(imp, 0.0))


# ----------------------------------------------------------------------------------------------
# The method
# ----------------------------------------------------------------------------------------------


def floor_quantile(config: BOConfig, k: int) -> float | None:
    """The floor quantile used for ``k`` search dimensions (resolves ``"auto"``)."""
    if config.floor_quantile == "auto":
        return None if k == 1 else AUTO_FLOOR_QUANTILE
    return config.floor_quantile


def build(config: BOConfig) -> Method:
    """The :class:`~jaxmorph.methods.core.Method` for ``config``."""
    capacity = config.n_init + config.n_iter
    n_scales = 8

    def setup(problem):
        dims = tuple(range(problem.dim)) if config.dims == "all" else problem.space.effective_dims
        dtype = jnp.result_type(float)
        ls = problem.space.length_scale() if config.lengthscale is None else config.lengthscale
        jitter = default_jitter(dtype) if config.jitter is None else config.jitter
        return dims, dtype, jnp.asarray(ls, dtype), config.noise + jitter

    def embed(x, problem, dims, dtype):
        return jnp.zeros(x.shape[:-1] + (problem.dim,), dtype).at[..., jnp.asarray(dims)].set(x)

    def init(key, problem):
        # The initial points are drawn here and evaluated by the first n_init steps, so the run's
        # program holds one reward, the step's (evaluating them here would compile a second one:
        # a fifth of BO's compile time on the paper's ellipse).
        dims, dtype, _, _ = setup(problem)
        k = len(dims)
        k_init, k_cand = _random.split(key)
        x0 = _random.uniform(k_init, (config.n_init, k), dtype, -1.0, 1.0)
        if k == 1:
            cand = jnp.linspace(-1.0, 1.0, config.n_candidates, dtype=dtype)[:, None]
        else:
            cand = _random.uniform(k_cand, (config.n_candidates, k), dtype, -1.0, 1.0)
        x = jnp.zeros((capacity, k), dtype).at[: config.n_init].set(x0)
        y = jnp.full((capacity,), -jnp.inf, dtype)
        state = {"x": x, "y": y, "n": jnp.asarray(0, jnp.int32), "cand": cand}
        return state, Evals(jnp.zeros((0, problem.dim), dtype), jnp.zeros((0,), dtype))

    def propose(state, key, problem):
        """The EI maximiser over the candidates (in search coordinates)."""
        dims, dtype, ls, diag = setup(problem)
        k = len(dims)
        mask = jnp.arange(capacity) < state["n"]
        # NaN rewards were stored as -inf; give them the worst finite value for the fit.
        finite = mask & jnp.isfinite(state["y"])
        worst = jnp.min(jnp.where(finite, state["y"], jnp.inf))
        y = jnp.where(mask & ~finite, worst, state["y"])
        yn = standardize(y, mask, floor_quantile(config, k))
        gp = fit_gp(state["x"], yn, mask, ls, diag)
        cand = state["cand"]
        if k > 1 and config.n_local > 0:
            i_best = jnp.argmax(jnp.where(mask, state["y"], -jnp.inf))
            # scales cycle through ls * 10^(-2 j / (n_scales - 1)), j = 0 .. n_scales - 1
            cycle = np.logspace(0.0, -2.0, n_scales)[np.arange(config.n_local) % n_scales]
            s = ls * jnp.asarray(cycle, dtype)
            local = state["x"][i_best] + s[:, None] * _random.normal(key, (config.n_local, k), dtype)
            cand = jnp.concatenate([cand, jnp.clip(local, -1.0, 1.0)])
        mean, std = posterior(gp, cand)
        best = jnp.max(jnp.where(mask, yn, -jnp.inf))
        ei = expected_improvement(mean, std, best, config.xi)
        ei = nan_to_neginf(ei)
        z = nan_to_neginf(jnp.where(std > 0, (mean - best - config.xi) / jnp.where(std > 0, std, 1.0), -jnp.inf))
        i, j = jnp.argmax(ei), jnp.argmax(z)
        return cand[jnp.where(ei[i] > 0, i, j)]

    def step(state, key, problem):
        dims, dtype, _, _ = setup(problem)
        # the first n_init steps evaluate the initial points, the others EI's choice
        x_new = jnp.where(state["n"] < config.n_init, state["x"][jnp.minimum(state["n"], config.n_init - 1)],
                          propose(state, key, problem))
        a = embed(x_new[None], problem, dims, dtype)
        r = problem(a)
        r_store = nan_to_neginf(r[0])
        # Append; once the buffer is full, replace the worst observation.
        slot = jnp.where(state["n"] < capacity, state["n"], jnp.argmin(state["y"]))
        state = {
            "x": state["x"].at[slot].set(x_new),
            "y": state["y"].at[slot].set(r_store),
            "n": jnp.minimum(state["n"] + 1, capacity),
            "cand": state["cand"],
        }
        return state, Evals(a, r)

    def recommend(state, problem):
        dims, dtype, _, _ = setup(problem)
        mask = jnp.arange(capacity) < state["n"]
        i = jnp.argmax(jnp.where(mask, state["y"], -jnp.inf))
        return embed(state["x"][i], problem, dims, dtype)

    return Method(
        name="bo",
        init=init,
        step=step,
        recommend=recommend,
        evals_per_step=1,
        init_evals=0,
        default_budget=capacity,
        config=config,
    )


register("bo", BOConfig, build)

"""Grid search: the 1-D phi sweep and the 2-D (L1, L2) grid, evaluated in chunks."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import ground_truth
from jaxmorph.methods import core, get_method, grid

# Independent re-evaluations of the reward: one compiled program per problem structure and batch
# shape, the problem passed as data (an eager call of a problem dispatches its ops one by one, a
# compile of its own for each, and costs seconds).
_rewards = jax.jit(lambda problem, actions: problem(actions))
_phi = jax.jit(lambda space, u: space.phi(u))


def _host(res):
    """A result's arrays as NumPy (indexing a device array compiles a small program per shape)."""
    return jax.device_get(res)


def _sorted_rows(a):
    a = np.asarray(a)
    return a[np.lexsort(a.T[::-1])]


def _numpy_grid(side, k):
    """The grid built independently in NumPy: ``u_i = (2 i - (side - 1)) / (side - 1)`` per axis
    (the points of ``linspace(-1, 1, side)``, rounded once), row-major with the first axis slowest."""
    i = np.arange(side)
    ax = (2 * i - (side - 1)) / (side - 1) if side > 1 else np.zeros(1)
    mesh = np.meshgrid(*([ax] * k), indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


@pytest.fixture(scope="module")
def circle_run():
    return _host(jm.optimize("grid", jm.problems.paper("circle")))


@pytest.fixture(scope="module")
def box_runs():
    return {n: _host(jm.optimize("grid", jm.problems.paper(n))) for n in ("ellipse", "rectangle")}


def test_circle_sweep_contains_and_finds_45_degrees(circle_run):
    prob = jm.problems.paper("circle")
    assert circle_run.n_evals == 2025 == grid.GridConfig().points
    # the odd default grid contains u = 0 exactly, which is phi = 45 deg exactly
    np.testing.assert_array_equal(np.asarray(circle_run.best_action), [[0.0]])
    phi = np.degrees(np.asarray(_phi(prob.space, circle_run.best_action)))
    assert abs(phi[0] - 45.0) < 1e-5
    # the same argmax as sin(2 phi) over the same grid, computed in NumPy
    u = _numpy_grid(2025, 1)[:, 0]
    phis = np.pi / 4 + (np.pi / 4 - 1e-3) * u
    assert np.argmax(np.sin(2 * phis)) == 1012 and u[1012] == 0.0
    # the rewards are sin(2 phi) at the grid points, in grid order
    np.testing.assert_allclose(np.asarray(circle_run.rewards[0]), np.sin(2 * phis), atol=2e-6)


@pytest.mark.parametrize("name", ["ellipse", "rectangle"])
def test_box_grid_is_within_1e3_of_the_optimum_and_matches_brute_force(box_runs, name):
    prob = jm.problems.paper(name)
    res = box_runs[name]
    assert res.n_evals == 2025
    # brute force over the same 45 x 45 (L1, L2) grid, built in NumPy, theta2 at the centre
    pts = _numpy_grid(45, 2)
    actions = np.c_[pts, np.zeros(len(pts))].astype(np.float32)
    r = np.asarray(_rewards(prob, jnp.asarray(actions)))
    np.testing.assert_allclose(np.asarray(res.rewards[0]), r, atol=1e-6, rtol=1e-6)  # float32 sum order
    np.testing.assert_allclose(float(res.best_reward[0]), r.max(), atol=1e-6, rtol=0)
    np.testing.assert_allclose(np.asarray(res.best_action[0]), actions[np.argmax(r)], atol=1e-7)
    # theta2 is held at the centre of its range (pi/2) for every grid point
    assert float(res.best_action[0, 2]) == 0.0
    np.testing.assert_allclose(float(res.best_design[0, 2]), np.pi / 2, rtol=1e-6)
    # within 1e-3 of the dense-grid optimum (in float64: ground_truth's stored optimum, no search here)
    gap = ground_truth.optimum(prob, x64=True).reward - float(res.best_reward[0])
    assert -1e-6 <= gap <= 1e-3
    # GREEDY is the best grid point
    np.testing.assert_array_equal(np.asarray(res.greedy_action), np.asarray(res.best_action))


def test_chunking_does_not_change_the_result(box_runs):
    prob = jm.problems.paper("ellipse")
    default = box_runs["ellipse"]  # chunk 675 (the largest divisor of 2025 not above 1024)
    one = _host(jm.optimize("grid", prob, chunk=2025))
    # 128 does not divide 2025: 16 chunks, the last wraps around to the first 23 grid points
    small = _host(jm.optimize("grid", prob, chunk=128))
    assert get_method("grid").evals_per_step == 675
    assert (one.n_evals, small.n_evals) == (2025, 2048)
    # The same grid point wins; its float32 reward may differ by an ulp between chunk sizes (the sum
    # over path samples is a matrix product whose accumulation order depends on the block shape).
    for res in (one, small):
        np.testing.assert_array_equal(np.asarray(res.best_action), np.asarray(default.best_action))
        np.testing.assert_allclose(np.asarray(res.best_reward), np.asarray(default.best_reward), rtol=2.5e-7, atol=0)
        np.testing.assert_allclose(
            np.asarray(res.rewards[:, :2025]), np.asarray(default.rewards), atol=1e-6, rtol=1e-6
        )
    np.testing.assert_allclose(
        np.asarray(small.rewards[0, 2025:]), np.asarray(small.rewards[0, :23]), atol=1e-6, rtol=1e-6
    )


def test_every_counted_evaluation_is_a_real_call(counting):
    plain = jm.problems.paper("rectangle")
    method = grid.build(grid.GridConfig(points=49, chunk=10))  # a fresh Method: compiled anew
    res = _host(core.solve_seeds(method, counting(plain), core.keys_from_seeds([0])))
    calls = counting.calls()
    # 5 chunks of 10 = 50 counted evaluations; none more for GREEDY (it is BEST, already scored)
    assert res.n_evals == 50 and len(calls) == res.n_evals
    expected = np.c_[_numpy_grid(7, 2)[np.arange(50) % 49], np.zeros(50)].astype(np.float32)
    np.testing.assert_allclose(_sorted_rows(calls), _sorted_rows(expected), atol=1e-7)
    np.testing.assert_array_equal(res.greedy_reward, res.best_reward)
    # the recorded rewards are the problem's rewards at exactly those actions, in grid order
    # (evaluated in a batch of 2025 rows, the brute force's program above: rows are independent)
    padded = np.concatenate([expected, np.zeros((2025 - len(expected), 3), np.float32)])
    direct = np.asarray(_rewards(plain, jnp.asarray(padded)))[: len(expected)]
    np.testing.assert_allclose(np.asarray(res.rewards[0]), direct, atol=1e-6)


def test_deterministic_over_seeds_and_keys(box_runs):
    prob = jm.problems.paper("rectangle")
    a = _host(jm.optimize("grid", prob, seeds=(3, 4)))
    b = _host(jm.optimize("grid", prob, seeds=(3, 4)))
    chex.assert_trees_all_equal(a, b)
    for i in range(2):
        np.testing.assert_array_equal(np.asarray(a.rewards[i]), np.asarray(box_runs["rectangle"].rewards[0]))


def test_partial_budget_walks_a_prefix_of_the_grid(box_runs):
    res = _host(jm.optimize("grid", jm.problems.paper("rectangle"), budget=1400))  # 2 chunks of 675
    assert res.n_evals == 1350
    full = np.asarray(box_runs["rectangle"].rewards[0])
    np.testing.assert_array_equal(np.asarray(res.rewards[0]), full[:1350])


@pytest.mark.parametrize(
    "kw, exc, msg",
    [
        (dict(points=0), ValueError, "points must be >= 1, got 0"),
        (dict(points=2.5), TypeError, "points must be an integer, got 2.5"),
        (dict(chunk=0), ValueError, "chunk must be >= 1, got 0"),
        (dict(chunk="big"), TypeError, "chunk must be an integer, got 'big'"),
        (dict(points=9, chunk=100), ValueError, "chunk=100 must be <= points=9"),
        (dict(resolution=3), TypeError, "accepted: points, chunk"),
    ],
)
def test_config_errors_name_the_field_and_value(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        get_method("grid", **kw)


def test_a_non_square_grid_on_the_box_is_refused():
    with pytest.raises(ValueError, match=r"points=2000 must be side\*\*2 .*1936 = 44\*\*2 or 2025 = 45\*\*2"):
        jm.optimize("grid", jm.problems.paper("ellipse"), points=2000)


def test_grid_points_helper():
    # the middle index of an odd side is exactly 0; endpoints are exactly +-1
    # compiled, as the method uses it (eagerly, each of its ops would compile a program of its own)
    x = np.asarray(jax.jit(grid.grid_points, static_argnums=(1, 2, 3))(np.arange(9, dtype=np.int32), 3, 2, jnp.float32))
    np.testing.assert_array_equal(x, _numpy_grid(3, 2))
    assert [grid.default_chunk(n) for n in (2025, 1031, 512, 40401)] == [675, 1, 512, 603]

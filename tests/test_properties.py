"""Property tests across whole valid ranges and just outside them: a finite result inside, an error
naming the argument outside, never a silent wrong number."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxmorph as jm
from jaxmorph.methods import core

TASKS = {"ellipse": jm.Ellipse(0.40, 0.25), "rectangle": jm.Rectangle(0.70, 0.40), "circle": jm.Circle(0.40)}
_reward_and_grad = jax.jit(jax.value_and_grad(lambda d, t: jm.reward(d, t)))

from jaxmorph.kinematics import MAX_LENGTH, MIN_LENGTH  # noqa: E402

# the whole valid range of lengths (1e-6 m to 1e6 m), its edges included
lengths = st.floats(MIN_LENGTH, MAX_LENGTH, allow_nan=False, allow_infinity=False)
angles = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=60)
@given(st.sampled_from(sorted(TASKS)), lengths, lengths, angles)
def test_every_valid_design_has_a_finite_reward_and_gradient(name, l1, l2, th):
    r, g = _reward_and_grad(jnp.array([l1, l2, th], jnp.float32), TASKS[name])
    assert np.isfinite(float(r)) and bool(jnp.all(jnp.isfinite(g)))
    assert float(r) <= 1.0 + 1e-6  # wn_bar <= 1 (to float32 rounding) and every penalty is >= 0
    assert float(g[2]) == 0.0  # theta2 never enters


# just outside the valid range, and the rest of what is not a length
bad_lengths = st.one_of(st.floats(max_value=0.0, allow_nan=False), st.just(float("nan")),
                        st.just(float("inf")), st.just(-float("inf")),
                        # (a margin of 1e-6: a float32 design rounds a length to ~6e-8 relative)
                        st.floats(min_value=0.0, max_value=MIN_LENGTH * (1 - 1e-6)),
                        st.floats(min_value=MAX_LENGTH * (1 + 1e-6), allow_infinity=False))


@settings(max_examples=30)
@given(st.sampled_from(sorted(TASKS)), bad_lengths, lengths, st.booleans())
def test_an_invalid_design_is_nan_and_reward_checked_names_it(name, bad, good, first):
    d = jnp.array([bad, good, 1.0] if first else [good, bad, 1.0], jnp.float32)
    assert np.isnan(float(jm.reward(d, TASKS[name])))
    with pytest.raises(Exception, match=r"design must have finite link lengths L1, L2 in \[1e-06, 1e\+06\] m"):
        jm.reward_checked(d, TASKS[name])


sizes = st.floats(MIN_LENGTH, MAX_LENGTH, allow_nan=False, allow_infinity=False)


@settings(max_examples=30)
@given(sizes, sizes)
def test_every_valid_ellipse_is_accepted_and_scored(a, b):
    r = float(jm.reward(jnp.array([0.3, 0.1, 1.0]), jm.Ellipse(a, b)))
    assert np.isfinite(r)


@settings(max_examples=30)
@given(st.one_of(st.floats(max_value=0.0, allow_nan=False), st.just(float("nan")), st.just(float("inf"))))
def test_a_task_size_that_is_not_a_length_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r"^b must be finite and > 0"):
        jm.Ellipse(0.4, bad)
    with pytest.raises(ValueError, match=r"^radius must be finite and > 0"):
        jm.Circle(bad)


@settings(max_examples=30)
@given(st.one_of(st.floats(min_value=0.0, max_value=MIN_LENGTH, exclude_min=True, exclude_max=True),
                 st.floats(min_value=MAX_LENGTH, exclude_min=True, allow_infinity=False)))
def test_a_task_size_outside_the_range_of_lengths_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r"^width must lie in \[1e-06, 1e\+06\] m"):
        jm.Rectangle(bad, 0.4)


@settings(max_examples=50)
@given(st.lists(st.integers(0, core.MAX_SEED), min_size=1, max_size=6, unique=True))
def test_distinct_seeds_in_range_give_distinct_keys(seeds):
    keys = np.asarray(core.keys_from_seeds(seeds))
    assert keys.shape == (len(seeds), 2)
    assert len({tuple(k) for k in keys.tolist()}) == len(seeds)


@settings(max_examples=30)
@given(st.one_of(st.integers(max_value=-1), st.integers(min_value=core.MAX_SEED + 1)))
def test_a_seed_outside_the_key_range_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r"^seeds must lie in \[0, 2\*\*64 - 1\]"):
        core.check_seeds((0, bad) if bad != 0 else (bad,))


@settings(max_examples=40)
@given(st.integers(1, 10**6))
def test_a_budget_the_run_can_hold_gives_at_most_that_many_evaluations(budget):
    method = jm.get_method("random", batch=32)
    if budget < 32:
        with pytest.raises(ValueError, match=r"^budget=\d+ is too small for 'random'"):
            core.n_steps_for_budget(method, budget, n_seeds=1)
        return
    steps = core.n_steps_for_budget(method, budget, n_seeds=1)
    assert 32 * steps <= budget < 32 * (steps + 1)


@settings(max_examples=20)
@given(st.integers(2**31 * 32, 10**30))
def test_a_budget_beyond_what_a_run_can_hold_is_refused_by_name(budget):
    with pytest.raises(ValueError, match=r"^budget="):
        core.n_steps_for_budget(jm.get_method("random", batch=32), budget, n_seeds=1)


@settings(max_examples=8)
@given(st.sampled_from(sorted(TASKS)), st.integers(1, 5000))
def test_every_sample_count_gives_a_finite_reward(name, n):
    assert np.isfinite(float(jm.reward(jnp.array([0.3132, 0.1279, 1.0]), TASKS[name], n_points=n)))


@settings(max_examples=20)
@given(st.one_of(st.integers(max_value=0), st.floats(allow_nan=True), st.text(max_size=3)))
def test_a_bad_sample_count_is_refused_by_name(bad):
    with pytest.raises((TypeError, ValueError), match="n_points|n must"):
        jm.reward(jnp.array([0.3132, 0.1279, 1.0]), TASKS["ellipse"], n_points=bad)

"""Shared test fixtures (kept small: helpers that only one module needs live in that module)."""

from __future__ import annotations

import jax
import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, seeded NumPy generator per test (tests stay independent of their order)."""
    return np.random.default_rng(20240607)


@pytest.fixture
def x64():
    """Run the test body with float64 enabled (``jax.enable_x64``), restoring the default after."""
    with jax.enable_x64(True):
        yield


# Property tests: reproducible draws and no per-example deadline (compilation dominates the first
# example). The same examples run everywhere, so a CI failure can be replayed locally.
try:
    from hypothesis import settings

    settings.register_profile("jaxmorph", derandomize=True, deadline=None, print_blob=True)
    settings.load_profile("jaxmorph")
except ImportError:  # hypothesis is in the dev extra; without it the property tests cannot run
    pass


# Under pytest-xdist (the README's `-n 2`), tests that share expensive per-process state run on
# one worker, so that the state is computed once rather than once per worker: the quick
# `jaxmorph reproduce` run (read by test_reproduce.py and test_notebooks.py) and the background
# pool of RL runs in test_rl_common.py (alone: 1:39 on one worker against 2:01 and 1.6x the CPU
# time on two). `--dist loadgroup` (pyproject) honours these groups and hands every other test to
# whichever worker is free. (Grouping every module with module-scoped fixtures as well measured
# the same wall time.)
_XDIST_GROUPS = {"test_reproduce.py": "reproduce", "test_notebooks.py": "reproduce", "test_rl_common.py": "rl_common"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        group = _XDIST_GROUPS.get(item.path.name)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))

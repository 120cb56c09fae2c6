"""Shared test fixtures (kept small: helpers that only one module needs live in that module)."""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import tempfile
import time
from typing import ClassVar
from unittest import mock

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph.problem import Problem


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


# One JAX compilation cache for the whole run: the xdist workers and the subprocesses that tests
# start inherit the environment, so a program one process of the run has compiled is loaded, not
# compiled again, by the others. Tests of the cache itself use directories of their own.
def pytest_configure(config):
    if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
        os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxmorph-tests-jax-cache-")
        config.stash[_OWN_CACHE] = os.environ["JAX_COMPILATION_CACHE_DIR"]
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    # every program, however quick to compile (JAX's default keeps only those over 1 s): many
    # small programs recur across the workers and the subprocesses (docs, notebooks, the CLI)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    jax.config.update("jax_persistent_cache_min_compile_time_secs",
                      float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
    _one_xla_thread_per_process()
    _compile_with_the_older_cpu_emitters()


# One XLA CPU thread per process and no asynchronous dispatch (jaxmorph.runtime), for the workers
# and the subprocesses the tests start (they inherit the environment): the README's command runs
# two xdist workers on a 2-core machine, and XLA's default of one intra-op thread per core (and a
# dispatch thread) would have the workers' programs contend for the two cores. No thread layout
# changes a number (jaxmorph.runtime); on the 2-core machine the suite takes about a tenth less
# time this way. Either variable set in the environment before the run is kept.
def _one_xla_thread_per_process():
    os.environ.setdefault("PJRT_NPROC", "1")  # read when the backend starts (not yet started here)
    os.environ.setdefault("JAX_CPU_ENABLE_ASYNC_DISPATCH", "false")  # read by JAX at import ...
    async_dispatch = os.environ["JAX_CPU_ENABLE_ASYNC_DISPATCH"].strip().lower() in ("1", "true", "yes", "on")
    jax.config.update("jax_cpu_enable_async_dispatch", async_dispatch)  # ... so set here for this process


# The suite compiles every program with XLA's older CPU code emitters
# (``xla_cpu_use_fusion_emitters=false``): compiling is most of the suite's time, and they compile
# its programs in 25-40% less (CMA-ES's solve 1.0 -> 0.6 s, SAC's 2.6 -> 1.9 s on the 2-core
# machine). The library compiles its search programs that way itself (jaxmorph.runtime,
# ``compile_for="latency"``); what the flag adds is the RL agents' training and the reward
# called on its own, whose numbers here differ from users' in float32 rounding (docs/cache.md). The flag
# reaches the xdist workers and the subprocesses through XLA_FLAGS (read when a process starts its
# backend); the first process only checks that this XLA knows the option (an unknown flag in
# XLA_FLAGS would abort every process) and, without xdist, runs as users do itself.
# JAXMORPH_TEST_XLA_FLAGS holds the suite's own flags, for the subprocesses that set XLA_FLAGS from
# scratch.
_TEST_XLA_FLAGS = "--xla_cpu_use_fusion_emitters=false"


def _compile_with_the_older_cpu_emitters():
    if "JAXMORPH_TEST_XLA_FLAGS" in os.environ:  # an xdist worker: its XLA_FLAGS already has them
        return
    try:
        jax.jit(lambda x: x + 1, compiler_options={"xla_cpu_use_fusion_emitters": False})(np.float32(0))
    except Exception:  # noqa: BLE001  (this XLA has no such option: the suite runs with the defaults)
        os.environ["JAXMORPH_TEST_XLA_FLAGS"] = ""
        return
    os.environ["JAXMORPH_TEST_XLA_FLAGS"] = _TEST_XLA_FLAGS
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_TEST_XLA_FLAGS}".strip()


def pytest_unconfigure(config):
    own = config.stash.get(_OWN_CACHE, None)
    if own is not None:
        shutil.rmtree(own, ignore_errors=True)


_OWN_CACHE = pytest.StashKey[str]()


# Under pytest-xdist (the README's `-n 2`), each module's tests run on one worker (`--dist
# loadgroup`, pyproject), so that what a module compiles or computes once (its module-level jitted
# functions, its fixtures, the float64 ground truths) is compiled or computed once, not once per
# worker. Modules that share such state form one group: the quick `jaxmorph reproduce` run (read by
# test_reproduce.py and test_notebooks.py) and the float64 dense-grid optima (test_cmaes.py,
# test_pso.py). test_docs.py's files carry groups of their own (one per docs worker process).
# The groups that take longest are handed out first, so that the two workers finish together.
_XDIST_GROUPS = {
    "test_reproduce.py": "reproduce", "test_notebooks.py": "reproduce",
    "test_cmaes.py": "paper_truth", "test_pso.py": "paper_truth",
}
_LONGEST_FIRST = ("docs:README.md", "docs:docs/problem-files.md", "test_rl_common", "reproduce", "test_criteria",
                  "test_sharding", "test_methods_core", "test_arms", "test_ppo", "test_envs", "test_cell",
                  "test_reward", "paper_truth", "test_random", "test_cli", "test_runtime", "test_dynamics",
                  "test_regions")


def pytest_collection_modifyitems(config, items):
    def group(item):
        mark = item.get_closest_marker("xdist_group")
        if mark is not None:
            return mark.args[0] if mark.args else mark.kwargs["name"]
        name = _XDIST_GROUPS.get(item.path.name, item.path.stem)  # its shared group, else its module's
        item.add_marker(pytest.mark.xdist_group(name))
        return name

    rank = {g: i for i, g in enumerate(_LONGEST_FIRST)}
    order = {id(item): (rank.get(group(item), len(rank)), i) for i, item in enumerate(items)}
    items.sort(key=lambda item: order[id(item)])


# ----------------------------------------------------------------------------------------------
# Independent ground truth: a dense (L1, L2) grid with zoom refinement, in float64.

_F64 = {}
_CHUNK = 1 << 13  # designs per compiled evaluation: every grid is padded to it (one compile)


def _reward64(name, actions):
    """Float64 rewards of paper problem ``name`` at ``actions`` ``(k, 3)``."""
    with jax.enable_x64(True):
        if name not in _F64:
            prob = jm.problems.paper(name)
            _F64[name] = jax.jit(lambda a: prob(a))
        a = np.asarray(actions, np.float64).reshape(-1, 3)
        pad = -len(a) % _CHUNK
        a = np.concatenate([a, np.zeros((pad, 3))])
        r = np.concatenate([np.asarray(_F64[name](jnp.asarray(c))) for c in np.split(a, len(a) // _CHUNK)])
        return r[: len(r) - pad]


def _dense_grid_optimum(name):
    """Best float64 reward of paper problem ``name`` over its (L1, L2) plane, to ~1e-9 in action.

    A 2 mm grid over the half L1 >= L2 of the box (the reward is symmetric), then six zooms of a
    61 x 61 grid on +-3 cells around the incumbent, each at a tenth of the previous spacing.
    """
    space = jm.problems.paper(name).space
    h = 2 * 2e-3 / float(space.high[0] - space.low[0])  # 2 mm, in action units
    ax = np.arange(-1.0, 1.0 + h / 2, h)
    u1, u2 = np.meshgrid(ax, ax, indexing="ij")
    keep = u1 >= u2
    pts, best_r = np.stack([u1[keep], u2[keep]], -1), -np.inf
    for _ in range(7):
        r = _reward64(name, np.c_[pts, np.zeros(len(pts))])
        i = int(np.argmax(r))
        best_r, center = max(best_r, float(r[i])), pts[i]
        axes = [np.clip(np.linspace(c - 3 * h, c + 3 * h, 61), -1, 1) for c in center]
        pts = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], -1)
        h = h / 10
    return best_r


# ----------------------------------------------------------------------------------------------
# A problem that counts its evaluations at run time.


class CountingProblem(Problem):
    """A problem that records, at run time, every batch of actions it is called on (a host
    callback, so it also fires inside jit, scan, vmap and value_and_grad)."""

    log: ClassVar[list] = []

    def __call__(self, action):
        jax.debug.callback(lambda a: CountingProblem.log.append(np.array(a)), action)
        return super().__call__(action)

    @classmethod
    def calls(cls) -> np.ndarray:
        """Every action evaluated so far, one row each (callbacks are unordered)."""
        jax.effects_barrier()
        return np.concatenate([a.reshape(-1, a.shape[-1]) for a in cls.log])


class _Counter:
    """``counter(problem)``: the same problem, recording its evaluations; ``counter.calls()``."""

    def __call__(self, p):
        return CountingProblem(p.task, p.space, p.kind, p.n_points, p.weights, p.temperature, p.name)

    @staticmethod
    def calls() -> np.ndarray:
        return CountingProblem.calls()


@pytest.fixture
def counting():
    """A fresh evaluation counter: ``counting(problem)`` wraps a problem so that every action it is
    evaluated at (inside jit, scan, vmap or grad) is recorded; ``counting.calls()`` returns them."""
    CountingProblem.log.clear()
    return _Counter()


@pytest.fixture(scope="session")
def reward64():
    """``reward64(name, actions)``: float64 rewards of paper problem ``name`` (independent of any method)."""
    return _reward64


@pytest.fixture(scope="session")
def paper_truth():
    """The float64 dense-grid optima of the paper's ellipse and rectangle (computed once per process)."""
    return {n: _dense_grid_optimum(n) for n in ("ellipse", "rectangle")}


# ----------------------------------------------------------------------------------------------
# The quick reproduction, once per session (test_reproduce.py and test_notebooks.py read it).

#: The methods of the session's quick reproduction: one RL agent, the grid and two searches cover
#: every kind of run, table and figure; each method is tested on its own in its test module.
QUICK_METHODS = ("ppo", "grid", "cmaes", "gradient")


@pytest.fixture(scope="session")
def quick_reproduce(tmp_path_factory) -> dict:
    """`jaxmorph reproduce --out DIR --quick --methods QUICK_METHODS`, once per session:
    ``{out, rc, stdout, stderr, seconds, protocol}`` (its default compilation cache in a temporary
    ``XDG_CACHE_HOME``, not the real home)."""
    from jaxmorph import cli
    from jaxmorph import experiments as ex

    out = tmp_path_factory.mktemp("reproduce") / "quick"
    env = {k: v for k, v in os.environ.items() if k != "JAXMORPH_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("xdg"))
    buf, err, t0 = io.StringIO(), io.StringIO(), time.perf_counter()
    with mock.patch.dict(os.environ, env, clear=True), contextlib.redirect_stdout(buf), \
            contextlib.redirect_stderr(err):
        rc = cli.main(["reproduce", "--out", str(out), "--quick", "--methods", *QUICK_METHODS])
    protocol = ex.quick(circle_methods=tuple(m for m in ex.CIRCLE_METHODS if m in QUICK_METHODS),
                        shape_methods=tuple(m for m in ex.SHAPE_METHODS if m in QUICK_METHODS))
    return dict(out=out, rc=rc, stdout=buf.getvalue(), stderr=err.getvalue(), seconds=time.perf_counter() - t0,
                protocol=protocol)

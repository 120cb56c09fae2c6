"""``jaxmorph.enable_cache``: traced programs on disk (and JAX's compilation cache).

What is checked against something outside the cache: a cached or loaded program's results equal
the ordinary jit call's (``disable_cache()`` then the same call) to the last bit; a load does not
trace (``core.TRACE_COUNT``); the entry's key separates what changes the program and merges what
does not (the problem's numbers are inputs); damaged files are misses; two fresh processes share
the directory as a user re-running a script would.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import cache
from jaxmorph.methods import core, registry


@pytest.fixture
def program_cache(tmp_path):
    """The program cache in ``tmp_path`` (JAX's compilation cache untouched), off afterwards."""
    jm.disable_cache()
    jm.enable_cache(tmp_path, compilation_cache=False)
    yield tmp_path / "programs"
    jm.disable_cache()


def _stats():
    return {k: v for k, v in jm.cache_info().items() if k != "dir"}


def _delta(before):
    after = _stats()
    return {k: after[k] - before[k] for k in after}


def _plain(method, problem, seeds, budget, **kw):
    """The same call on the ordinary jit path."""
    d = cache._state["dir"]
    cache._state["dir"] = None
    try:
        return jm.optimize(method, problem, seeds=seeds, budget=budget, **kw)
    finally:
        cache._state["dir"] = d


def _same(a, b):
    for name in ("rewards", "curve", "best_reward", "best_design", "greedy_design", "greedy_reward"):
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), name


ELLIPSE = jm.problems.paper("ellipse")


def test_miss_writes_then_a_load_skips_tracing_and_gives_the_same_bits(program_cache):
    before = _stats()
    res = jm.optimize("cmaes", ELLIPSE, seeds=(1, 2), budget=120)
    assert _delta(before) == {"hits": 0, "misses": 1, "writes": 1, "skipped": 0}
    files = list(program_cache.glob("*.jaxexport"))
    assert len(files) == 1 and not list(program_cache.glob("*.tmp"))
    _same(res, _plain("cmaes", ELLIPSE, (1, 2), 120))

    # A new process is simulated by forgetting the in-memory programs: the file is read, not traced.
    cache._state["programs"].clear()
    traces, before = core.TRACE_COUNT["solve"], _stats()
    loaded = jm.optimize("cmaes", ELLIPSE, seeds=(1, 2), budget=120)
    assert core.TRACE_COUNT["solve"] == traces
    assert _delta(before) == {"hits": 1, "misses": 0, "writes": 0, "skipped": 0}
    _same(loaded, res)
    assert loaded.n_evals == res.n_evals and loaded.method == "cmaes"


def test_the_problems_numbers_are_inputs_one_entry_serves_every_ellipse(program_cache):
    other = ELLIPSE.replace(task=jm.Ellipse(0.41, 0.23))
    jm.optimize("cmaes", ELLIPSE, seeds=(1, 2), budget=120)
    cache._state["programs"].clear()
    before = _stats()
    res = jm.optimize("cmaes", other, seeds=(1, 2), budget=120)
    assert _delta(before)["hits"] == 1
    ref = _plain("cmaes", other, (1, 2), 120)
    _same(res, ref)
    # and the loaded program did not return the first ellipse's numbers
    assert not np.array_equal(np.asarray(res.rewards), np.asarray(jm.optimize("cmaes", ELLIPSE, seeds=(1, 2), budget=120).rewards))


def test_the_key_separates_what_changes_the_program():
    keys = core.keys_from_seeds([1, 2])
    m = registry.get_method("cmaes")
    k0 = cache._program_key(m, 10, ELLIPSE, keys)
    assert k0 is not None and k0 == cache._program_key(registry.get_method("cmaes"), 10, ELLIPSE, keys)
    different = {
        "budget": cache._program_key(m, 11, ELLIPSE, keys),
        "config": cache._program_key(registry.get_method("cmaes", popsize=16), 10, ELLIPSE, keys),
        "method": cache._program_key(registry.get_method("pso"), 10, ELLIPSE, keys),
        "task kind": cache._program_key(m, 10, jm.problems.paper("rectangle"), keys),
        "n_points": cache._program_key(m, 10, jm.problems.paper("ellipse", n_points=360), keys),
        "seed count": cache._program_key(m, 10, ELLIPSE, core.keys_from_seeds([1, 2, 3])),
    }
    with jax.enable_x64(True):
        different["x64"] = cache._program_key(m, 10, ELLIPSE, keys)
    assert all(k is not None for k in different.values()), different
    assert len({k0, *different.values()}) == 1 + len(different), different
    # same structure, other numbers: the same entry
    other = ELLIPSE.replace(task=jm.Ellipse(0.41, 0.23))
    assert cache._program_key(m, 10, other, keys) == k0


def test_what_cannot_be_cached_takes_the_jit_path(program_cache):
    keys = core.keys_from_seeds([1])
    # a hand-built Method, and one built by a method's builder but not through the registry
    hand = core.from_ask_tell(
        "hand", lambda k, p: 0.0, lambda s, k, p: (jax.random.uniform(k, (4, p.dim), minval=-1, maxval=1), s),
        lambda s, a, r, k, p: s, lambda s, p: jax.numpy.zeros(p.dim), evals_per_step=4,
    )
    assert cache._program_key(hand, 3, ELLIPSE, keys) is None
    from jaxmorph.methods import cmaes

    assert cache._program_key(cmaes.build(cmaes.CMAESConfig()), 3, ELLIPSE, keys) is None
    assert cache._program_key(registry.get_method("ppo", progress_every=100), 3, ELLIPSE, keys) is None
    assert cache._program_key(registry.get_method("cmaes"), 3, ELLIPSE, jax.random.key(0)[None]) is None
    # under an outer transformation the keys are tracers: not cached, and still correct
    before = _stats()
    keys = core.keys_from_seeds([1, 2])
    out = jax.jit(lambda k: core.solve_seeds(registry.get_method("cmaes"), ELLIPSE, k, 120).best_reward)(keys)
    assert _delta(before) == {"hits": 0, "misses": 0, "writes": 0, "skipped": 1}
    np.testing.assert_array_equal(np.asarray(out), np.asarray(_plain("cmaes", ELLIPSE, (1, 2), 120).best_reward))


def test_a_damaged_or_foreign_file_is_a_miss_and_is_rewritten(program_cache):
    res = jm.optimize("cmaes", ELLIPSE, seeds=(1, 2), budget=120)
    (path,) = program_cache.glob("*.jaxexport")
    # a truncated entry (it cannot be deserialised), and an entry stored under another key
    for damage in (path.read_bytes()[:200], path.read_bytes().replace(path.stem.encode(), b"0" * 64, 1)):
        path.write_bytes(damage)
        cache._state["programs"].clear()
        before = _stats()
        again = jm.optimize("cmaes", ELLIPSE, seeds=(1, 2), budget=120)
        assert _delta(before) == {"hits": 0, "misses": 1, "writes": 1, "skipped": 0}, damage[:30]
        _same(again, res)
    cache._state["programs"].clear()
    before = _stats()
    jm.optimize("cmaes", ELLIPSE, seeds=(1, 2), budget=120)
    assert _delta(before)["hits"] == 1


def test_bad_arguments_name_the_argument(tmp_path):
    with pytest.raises(TypeError, match="path"):
        jm.enable_cache(3)
    with pytest.raises(TypeError, match="compilation_cache"):
        jm.enable_cache(tmp_path, compilation_cache="yes")
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(ValueError, match="a_file"):
        jm.enable_cache(blocker, compilation_cache=False)
    assert jm.cache_info()["dir"] is None  # nothing was turned on by the failed calls


_CHILD = textwrap.dedent(
    """
    import json, sys, time
    import jax, numpy as np
    import jaxmorph as jm
    from jaxmorph.methods import core
    jm.enable_cache(sys.argv[1])
    prob = jm.problems.paper("ellipse")
    out = {}
    for name, kw in (("ppo", dict(budget=256, rollout=64, minibatch_size=32, epochs=2, widths=(8,))),
                     ("cmaes", dict(budget=120))):
        budget = kw.pop("budget")
        t0 = time.perf_counter()
        res = jm.optimize(name, prob, seeds=(1, 2), budget=budget, **kw)
        jax.block_until_ready(res.rewards)
        traces = core.TRACE_COUNT["solve"]
        jm.disable_cache()
        ref = jm.optimize(name, prob, seeds=(1, 2), budget=budget, **kw)
        jm.enable_cache(sys.argv[1])
        out[name] = {"traces_before_ref": traces,
                     "same": all(np.array_equal(np.asarray(getattr(res, f)), np.asarray(getattr(ref, f)), equal_nan=True)
                                 for f in ("rewards", "best_reward", "greedy_reward", "best_design"))}
    out["info"] = jm.cache_info()
    out["xla_dir"] = jax.config.jax_compilation_cache_dir
    print(json.dumps(out))
    """
)


def _child(directory) -> dict:
    p = subprocess.run([sys.executable, "-c", _CHILD, str(directory)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_two_processes_share_the_cache_as_a_rerun_script_would(tmp_path):
    cold = _child(tmp_path)
    warm = _child(tmp_path)
    assert cold["info"]["misses"] == 2 and cold["info"]["writes"] == 2 and cold["info"]["hits"] == 0
    assert warm["info"]["hits"] == 2 and warm["info"]["misses"] == 0 and warm["info"]["writes"] == 0
    assert cold["xla_dir"] == str(tmp_path / "xla") and any((tmp_path / "xla").iterdir())
    for agent in ("ppo", "cmaes"):
        assert cold[agent]["same"] and warm[agent]["same"], agent
        assert cold[agent]["traces_before_ref"] >= 1
    # the warm process traced nothing before its reference calls
    assert warm["ppo"]["traces_before_ref"] == 0
    assert warm["cmaes"]["traces_before_ref"] == 1  # the ppo reference call traced once, cmaes's load none


def test_an_unwritable_directory_warns_and_still_returns_the_result(program_cache):
    import shutil

    shutil.rmtree(program_cache)  # removed under a running process
    before = _stats()
    with pytest.warns(RuntimeWarning, match="could not write"):
        res = jm.optimize("cmaes", ELLIPSE, seeds=(1, 2), budget=120)
    assert _delta(before) == {"hits": 0, "misses": 1, "writes": 0, "skipped": 0}
    _same(res, _plain("cmaes", ELLIPSE, (1, 2), 120))

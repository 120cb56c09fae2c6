"""``jaxmorph.enable_cache``: JAX's persistent compilation cache, checked from the outside.

Facts checked: two fresh processes that share a cache directory, as a user re-running a script
would: the first writes entries, the second loads every program from them (JAX reports cache hits
and no writes through ``jax.monitoring``), traces none of the stored programs, adds no file and
returns the same bits, those of a process without the store; what
``cache_info`` reports is what a directory listing finds; ``clear_cache`` removes JAX's entries
and nothing else; the JAX options are the ones that cache every compile, and ``disable_cache``
stops writes. The store of traced programs: runs that differ in anything that decides
the trace (the method's config, the problem's static fields, float64, the seed count, the budget)
get programs of their own (the key, in process); what jaxmorph cannot key safely (a class of the user's own) is not
stored; a damaged file is traced afresh and replaced.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmorph as jm
from jaxmorph import cache


_OPTIONS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
            "jax_persistent_cache_min_entry_size_bytes")


@pytest.fixture(autouse=True)
def restore_jax_cache():
    """Every test here changes JAX's cache settings: put back what the test run had (the suite's
    shared cache, tests/conftest.py)."""
    before = {k: getattr(jax.config, k) for k in _OPTIONS}
    yield
    jm.disable_cache()  # also resets JAX's cache object, so that the directory below is used anew
    for k, v in before.items():
        jax.config.update(k, v)


@pytest.fixture
def jax_cache(tmp_path):
    """JAX's compilation cache on in ``tmp_path / "cache"`` for one test."""
    return jm.enable_cache(tmp_path / "cache")


def listing(root):
    """``(entries, bytes, names)`` of a cache directory, from the file system alone (the bytes
    and names include the stored programs in ``programs/``)."""
    files = [p for p in root.iterdir() if p.is_file()] if root.is_dir() else []
    files += programs(root) + programs(root, "optima")
    entries = [p for p in files if p.name.endswith("-cache")]
    return len(entries), sum(p.stat().st_size for p in files), sorted(p.name for p in files)


def programs(root, folder="programs"):
    """The stored programs' (or optima's) files of a cache directory."""
    d = root / folder
    return sorted(p for p in d.iterdir() if p.is_file()) if d.is_dir() else []


def test_enable_cache_sets_jaxs_options_so_that_every_compile_is_written(jax_cache):
    assert jax.config.jax_compilation_cache_dir == str(jax_cache)
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 0
    assert jax.config.jax_persistent_cache_min_entry_size_bytes == -1
    x = jnp.arange(5.0).block_until_ready()
    before = listing(jax_cache)[0]
    np.testing.assert_array_equal(jax.jit(lambda x: x * 3 + 1)(x), np.arange(5.0) * 3 + 1)
    assert listing(jax_cache)[0] == before + 1  # a program that compiles in microseconds is kept too
    jm.disable_cache()
    assert jax.config.jax_compilation_cache_dir is None
    jax.jit(lambda x: x * 5 - 2)(x).block_until_ready()
    assert listing(jax_cache)[0] == before + 1  # off: nothing more is written


def test_cache_info_reports_what_the_directory_holds(jax_cache):
    jax.jit(lambda x: jnp.sin(x) + 7)(jnp.ones(3)).block_until_ready()
    problem = jm.problems.paper("ellipse")
    cache.stored_call("test-info", jax.jit(lambda p, a: p(a)), None, (problem, jnp.zeros(3)))  # one stored program
    info = jm.cache_info()
    n, size, _ = listing(jax_cache)
    assert info == {"dir": str(jax_cache), "enabled": True, "entries": n, "programs": 1, "optima": 0, "bytes": size}
    assert n >= 1 and size > 0
    jm.disable_cache()
    other = jm.cache_info(jax_cache)  # a directory given by name, with the cache off
    assert other == {"dir": str(jax_cache), "enabled": False, "entries": n, "programs": 1, "optima": 0, "bytes": size}
    assert jm.cache_info(jax_cache / "absent") == {
        "dir": str(jax_cache / "absent"), "enabled": False, "entries": 0, "programs": 0, "optima": 0, "bytes": 0,
    }


def test_default_location_follows_jaxmorph_cache_dir_then_xdg(tmp_path, monkeypatch):
    jm.disable_cache()
    monkeypatch.delenv("JAXMORPH_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jm.cache_info()["dir"] == str(tmp_path / "xdg" / "jaxmorph")
    monkeypatch.setenv("JAXMORPH_CACHE_DIR", str(tmp_path / "mine"))
    assert cache.default_dir() == tmp_path / "mine"
    monkeypatch.delenv("JAXMORPH_CACHE_DIR")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.default_dir() == tmp_path / "home" / ".cache" / "jaxmorph"


def test_clear_removes_the_entries_and_nothing_else(jax_cache):
    x = jnp.ones(3).block_until_ready()
    jax.jit(lambda x: jnp.cos(x) * 2)(x).block_until_ready()
    n, size, _ = listing(jax_cache)
    assert n >= 1
    mine = jax_cache / "notes.txt"
    mine.write_text("not a cache entry")
    removed = cache.clear_cache()
    assert (removed["entries"], removed["bytes"]) == (n, size)
    assert listing(jax_cache)[2] == ["notes.txt"]  # only JAX's files went; the directory stays
    mine.unlink()
    # with nothing else in it, the directory goes too; a compile afterwards makes it again
    jax.jit(lambda x: jnp.cos(x) * 4)(x).block_until_ready()
    assert listing(jax_cache)[0] == 1
    cache.clear_cache()
    assert not jax_cache.exists()
    jax.jit(lambda x: jnp.cos(x) * 8)(x).block_until_ready()
    assert listing(jax_cache)[0] == 1


def test_bad_arguments_name_the_argument(tmp_path):
    jm.disable_cache()
    with pytest.raises(TypeError, match="path"):
        jm.enable_cache(3)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(ValueError, match="a_file"):
        jm.enable_cache(blocker)
    with pytest.raises(ValueError, match="a_file"):
        jm.cache_info(blocker)
    assert jax.config.jax_compilation_cache_dir is None  # nothing was turned on by the failed calls


# --- the store of traced programs ----------------------------------------------------------

_CASES = [  # (method, problem, overrides, seeds, budget, x64, another kind of reward)
    ("random", "ellipse", {}, (1, 2), 64, False, None),
    ("cmaes", "rectangle", {}, (5,), 60, True, None),  # a LAPACK call (eigh) in the program; float64
]

_STORE_CHILD = textwrap.dedent(
    """
    import json, sys
    import jax, numpy as np
    import jaxmorph as jm
    from jaxmorph.methods import core
    events = {"hits": 0, "writes": 0}
    def listen(name, **kw):
        if name == "/jax/compilation_cache/cache_hits":
            events["hits"] += 1
        elif name == "/jax/compilation_cache/cache_misses":  # JAX records this as it writes an entry
            events["writes"] += 1
    jax.monitoring.register_event_listener(listen)
    traces = []  # each trace of a seeds' run (_run runs only while a program is traced)
    _run = core._run
    def counted(method, *a, **k):
        traces.append(method.name)
        return _run(method, *a, **k)
    core._run = counted
    store = sys.argv[1] != "-"
    if store:
        jm.enable_cache(sys.argv[1])
    out = []
    for method, task, over, seeds, budget, x64, kind in json.loads(sys.argv[2]):
        with jax.enable_x64(x64):
            problem = jm.problems.paper(task)
            problem = problem if kind is None else problem.replace(kind=kind)
            res = jm.optimize(method, problem, seeds=seeds, budget=budget, **over)
            out.append({f: np.asarray(getattr(res, f)).tobytes().hex()
                        for f in ("rewards", "curve", "best_action", "greedy_action", "greedy_reward")})
    print(json.dumps({"results": out, "traces": traces, "events": events}))
    """
)


def _store_child(directory, cases=_CASES) -> dict:
    p = subprocess.run([sys.executable, "-c", _STORE_CHILD, str(directory), json.dumps(cases)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_every_program_untraced_and_gets_the_bits_of_plain_jit(tmp_path):
    root = tmp_path / "cache"
    cold = _store_child(root)
    n_cold, _, names_cold = listing(root)
    stored = programs(root)
    assert cold["traces"] == [c[0] for c in _CASES]  # each case traced once
    assert len(stored) == len(_CASES)  # each case its own program
    # every entry written by a compile of this process (a helper whose HLO is the same with and
    # without float64 compiles twice, the second time loaded: a hit)
    assert n_cold >= len(_CASES) and cold["events"]["writes"] == n_cold
    warm = _store_child(root)
    assert warm["traces"] == []  # every program loaded from the store, none traced
    compiles = cold["events"]["hits"] + n_cold
    assert warm["events"] == {"hits": compiles, "writes": 0}  # and every executable from JAX's cache
    assert listing(root)[2] == names_cold  # nothing added for the same programs
    assert warm["results"] == cold["results"]
    # the bits of a process without the store (jax.jit as usual), for one case of each method
    some = [0, len(_CASES) - 1]
    plain = _store_child("-", [_CASES[i] for i in some])
    assert plain["traces"] == [_CASES[i][0] for i in some]  # traced there, as without the store always
    assert plain["results"] == [cold["results"][i] for i in some]


def test_runs_that_differ_in_what_decides_the_trace_get_programs_of_their_own():
    """The store's key, as solve_seeds computes it, for runs that differ from a base run in one
    thing each: all distinct; the same run, or another value of the problem's arrays, the same."""
    from jaxmorph.methods import core, registry

    def key(method="random", over=None, task=None, kind=None, seeds=(1, 2), budget=64, x64=False):
        with jax.enable_x64(x64):
            m = registry.get_method(method, **(over or {}))
            p = jm.problems.paper("ellipse")
            p = p if task is None else p.replace(task=task)
            p = p if kind is None else p.replace(kind=kind)
            n = core.n_steps_for_budget(m, budget, len(seeds))
            return cache._program_key("solve_seeds", (core._builtin_config(m), n), (p, core.keys_from_seeds(seeds)))

    base = key()
    variants = [key(over={"batch": 16}), key(kind="raw"), key(x64=True), key(seeds=(1, 2, 3)), key(budget=96),
                key(task=jm.Rectangle(np.asarray(0.5), np.asarray(0.3))), key(method="cmaes", budget=60)]
    assert base is not None and None not in variants
    assert len({base, *variants}) == 1 + len(variants)
    assert key() == base  # the same run
    assert key(seeds=(7, 8)) == base  # other seeds: the keys are inputs
    assert key(task=jm.Ellipse(np.asarray(0.41), np.asarray(0.25))) == base  # another ellipse: its values are inputs
    # JAX's options are read as they stand, in a `with` block too: another matmul precision is
    # another program; where compiled programs are kept is not part of it
    with jax.default_matmul_precision("highest"):
        assert key() not in {base, *variants}
    old = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", old + 7.0)
    try:
        assert key() == base
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", old)
    # inside a mesh (it decides how a program is traced): not stored
    with jax.set_mesh(jax.make_mesh((1,), ("seeds",))):
        assert key() is None


class _Mine(NamedTuple):  # a pytree of the user's own: its static parts are not jaxmorph's to key
    x: jax.Array


def test_the_store_keeps_what_it_can_key_and_replaces_a_damaged_file(jax_cache):
    problem = jm.problems.paper("ellipse")
    a = jnp.array([0.3, 0.1, 1.5])
    score = jax.jit(lambda p, a: p(a))
    expected = float(score(problem, a))
    assert float(cache.stored_call("test-store", score, None, (problem, a))) == expected
    (path,) = programs(jax_cache)
    # the same call again: the same program; another static value: another one
    assert float(cache.stored_call("test-store", score, None, (problem, a))) == expected
    cache.stored_call("test-store", jax.jit(lambda p, a: p(a) * 2), "twice", (problem, a))
    assert len(programs(jax_cache)) == 2
    # a class of the user's own, or a static value without a faithful repr: run as it is, not kept
    assert float(cache.stored_call("test-store", jax.jit(lambda m: m.x[0] + 1), None, (_Mine(a),))) == np.float32(1.3)
    assert float(cache.stored_call("test-store", score, (lambda: 0,), (problem, a))) == expected
    assert float(cache.stored_call("test-store", score, (np.arange(5000),), (problem, a))) == expected  # "..."
    assert len(programs(jax_cache)) == 2
    # a damaged file, in a process that has not loaded it yet: traced afresh and rewritten
    path.write_bytes(b"not a program")
    cache._loaded.clear()
    assert float(cache.stored_call("test-store", score, None, (problem, a))) == expected
    assert jax.export.deserialize(bytearray(path.read_bytes())).in_avals[-1].shape == (3,)
    # off: run as it is, nothing stored
    jm.disable_cache()
    path.unlink()
    assert float(cache.stored_call("test-store", score, None, (problem, a))) == expected
    assert not path.exists()


def test_a_method_built_outside_the_registry_is_not_stored(jax_cache):
    from jaxmorph.methods import cmaes, core

    problem = jm.problems.paper("ellipse")
    keys = core.keys_from_seeds((1,))
    mine = cmaes.build(cmaes.CMAESConfig(popsize=6))  # its name says cmaes; its program is its own
    core.solve_seeds(mine, problem, keys, budget=24)
    assert programs(jax_cache) == []


def test_an_optimum_found_once_is_kept_bit_for_bit_and_only_for_the_same_problem(jax_cache, monkeypatch):
    from jaxmorph import ground_truth as gtm

    monkeypatch.setattr(gtm, "_KNOWN", {})  # this process's memory of optima, for this test alone
    cheap = dict(resolution=41, n_starts=2, zoom=4, window=9, tol=1e-6)  # a quick search
    problem = jm.problems.paper("ellipse").replace(kind="raw")  # not one of the optima shipped
    first = gtm.optimum(problem, **cheap)
    assert first.source == "searched" and len(programs(jax_cache, "optima")) == 1
    gtm._KNOWN.clear()  # as a new process: only the cache directory remembers
    kept = gtm.optimum(problem, **cheap)
    assert kept.source == "cached"
    for a, b in zip(kept[:4], first[:4]):
        np.testing.assert_array_equal(a, b)  # every float, bit for bit
    # another value of a leaf, or other settings: searched afresh, kept apart
    gtm._KNOWN.clear()
    other = problem.replace(task=jm.Ellipse(0.41, 0.25))
    assert gtm.optimum(other, **cheap).source == "searched"
    assert gtm.optimum(problem, **{**cheap, "tol": 1e-7}).source == "searched"
    assert len(programs(jax_cache, "optima")) == 3
    # a damaged file is searched again and rewritten
    gtm._KNOWN.clear()
    for path in programs(jax_cache, "optima"):
        path.write_text("{not json")
    assert gtm.optimum(problem, **cheap).source == "searched"
    gtm._KNOWN.clear()
    assert gtm.optimum(problem, **cheap).source == "cached"
    # the cache off: nothing kept, nothing read
    jm.disable_cache()
    gtm._KNOWN.clear()
    assert gtm.optimum(problem, **cheap).source == "searched"
    assert jm.cache_info(jax_cache)["optima"] == 3

"""``jaxmorph.enable_cache``: JAX's persistent compilation cache, checked from the outside.

Facts checked: two fresh processes that share a cache directory, as a user re-running a script
would: the first writes entries, the second loads every program from them (JAX reports cache hits
and no writes through ``jax.monitoring``), adds no file and returns the same bits; what
``cache_info`` reports is what a directory listing finds; ``clear_cache`` removes JAX's entries
and nothing else; the JAX options are the ones that cache every compile, and ``disable_cache``
stops writes.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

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
    """``(entries, bytes, names)`` of a cache directory, from the file system alone."""
    files = [p for p in root.iterdir() if p.is_file()] if root.is_dir() else []
    entries = [p for p in files if p.name.endswith("-cache")]
    return len(entries), sum(p.stat().st_size for p in files), sorted(p.name for p in files)


_CHILD = textwrap.dedent(
    """
    import json, sys
    import jax, numpy as np
    import jaxmorph as jm
    events = {"hits": 0, "writes": 0}
    def listen(name, **kw):
        if name == "/jax/compilation_cache/cache_hits":
            events["hits"] += 1
        elif name == "/jax/compilation_cache/cache_misses":  # JAX records this as it writes an entry
            events["writes"] += 1
    jax.monitoring.register_event_listener(listen)
    jm.enable_cache(sys.argv[1])
    res = jm.optimize("cmaes", jm.problems.paper("ellipse"), seeds=(1, 2), budget=120)
    out = {f: np.asarray(getattr(res, f)).tobytes().hex() for f in ("rewards", "best_action", "greedy_action")}
    print(json.dumps({"results": out, "events": events}))
    """
)


def _child(directory) -> dict:
    p = subprocess.run([sys.executable, "-c", _CHILD, str(directory)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_every_program_from_the_cache_and_gets_the_same_bits(tmp_path):
    root = tmp_path / "cache"
    cold = _child(root)
    n_cold, _, names_cold = listing(root)
    assert n_cold >= 1 and cold["events"]["writes"] == n_cold and cold["events"]["hits"] == 0
    warm = _child(root)
    n_warm, _, names_warm = listing(root)
    assert warm["events"] == {"hits": n_cold, "writes": 0}  # every compile of process 1, loaded
    assert names_warm == names_cold  # nothing added for the same programs
    assert warm["results"] == cold["results"]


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
    info = jm.cache_info()
    n, size, _ = listing(jax_cache)
    assert info == {"dir": str(jax_cache), "enabled": True, "entries": n, "bytes": size}
    assert n >= 1 and size > 0
    jm.disable_cache()
    other = jm.cache_info(jax_cache)  # a directory given by name, with the cache off
    assert other == {"dir": str(jax_cache), "enabled": False, "entries": n, "bytes": size}
    assert jm.cache_info(jax_cache / "absent") == {
        "dir": str(jax_cache / "absent"), "enabled": False, "entries": 0, "bytes": 0,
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

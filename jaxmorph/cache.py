"""A warm start across processes: traced programs and compiled executables kept on disk.

A fresh Python process pays three costs before the first design comes back: tracing the training
loop in Python, lowering it, and XLA's compile (about 1, 0.2 and 2-3 s for an RL agent on this
project's 2-core CPU). JAX's persistent compilation cache removes the compile from a second
process; :func:`enable_cache` turns it on and adds a *program cache* that removes the other two:
each ``solve_seeds`` program (one method config, budget and problem structure) is saved once with
:mod:`jax.export` and later processes load it instead of tracing it::

    import jaxmorph as jm
    jm.enable_cache()  # ~/.cache/jaxmorph, or $JAXMORPH_CACHE_DIR, or a path you pass
    res = jm.optimize("ppo", jm.problems.paper("ellipse"), seeds=range(1, 6))

Results are those of the uncached call, bit for bit (tested). What is cached, and when:

* only the single-device ``solve_seeds`` path (what ``optimize`` runs without ``devices=``), for
  methods built by jaxmorph's registry (``optimize("sac", ...)``, ``get_method``) with raw
  ``uint32`` keys, outside any JAX transformation, and without a progress callback
  (``progress_every=0``); anything else runs the ordinary jit path, unchanged;
* the entry's name is a SHA-256 of everything that decides the traced program: jaxmorph's own
  source files, the versions of jax, jaxlib, flax, optax, chex and numpy, the method's name and
  config, the number of steps, the problem's pytree structure and leaf types (its numbers are
  inputs, so one entry serves every ellipse), the keys' shape, JAX's tracing configuration
  (``jax_enable_x64`` and the rest of its trace context) and the platform. Editing jaxmorph or
  upgrading a library starts new entries; old ones are never read again (delete the directory to
  reclaim the space: a program is 40-80 KB and its executables up to 0.25 MB);
* files are written atomically (a temporary file, then a rename); a file that cannot be read, or
  whose stored key differs, is treated as absent and rewritten; a write that fails (a full disk, a
  removed directory) warns and the result is returned all the same.

The cache directory is trusted, as JAX's own compilation cache is: do not point it at a directory
others can write to.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import threading
import warnings
from pathlib import Path
from typing import Any

import jax

__all__ = ["enable_cache", "disable_cache", "cache_info"]

_FORMAT = b"jaxmorph-program-cache-1\n"
_lock = threading.Lock()
_state: dict[str, Any] = {
    "dir": None, "programs": {}, "failed": set(), "hits": 0, "misses": 0, "writes": 0, "skipped": 0,
}


def _default_dir() -> Path:
    env = os.environ.get("JAXMORPH_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or (Path.home() / ".cache")
    return Path(base) / "jaxmorph"


def enable_cache(path: str | os.PathLike | None = None, *, compilation_cache: bool = True) -> Path:
    """Keep traced programs (and, by default, XLA executables) on disk under ``path``.

    Args:
      path: the cache directory (created if absent). Default: ``$JAXMORPH_CACHE_DIR``, else
        ``$XDG_CACHE_HOME/jaxmorph``, else ``~/.cache/jaxmorph``.
      compilation_cache: also turn on JAX's persistent compilation cache in ``path / "xla"``
        (unless ``jax_compilation_cache_dir`` is already set, which is then kept) and cache every
        compile (``jax_persistent_cache_min_compile_time_secs = 0``). Without it, a warm process
        skips tracing but still compiles.

    Returns:
      The cache directory.
    """
    if path is not None and not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str, a path or None, got {type(path).__name__} {path!r}")
    if not isinstance(compilation_cache, bool):
        raise TypeError(f"compilation_cache must be a bool, got {compilation_cache!r}")
    try:
        import flatbuffers  # noqa: F401 -- what jax.export serialises with (a jaxmorph dependency)
    except ImportError as e:
        raise ImportError("enable_cache needs the 'flatbuffers' package: pip install flatbuffers") from e
    root = Path(path) if path is not None else _default_dir()
    programs = root / "programs"
    try:
        programs.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"path={str(root)!r} cannot be used as a cache directory: {e}") from e
    if compilation_cache:
        if not jax.config.jax_compilation_cache_dir:
            jax.config.update("jax_compilation_cache_dir", str(root / "xla"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    with _lock:
        _state["dir"] = programs
    return root


def disable_cache() -> None:
    """Stop using the program cache in this process (JAX's compilation cache is left as it is)."""
    with _lock:
        _state["dir"] = None
        _state["programs"].clear()
        _state["failed"].clear()


def cache_info() -> dict:
    """``{"dir", "hits", "misses", "writes", "skipped"}`` of the program cache in this process.

    ``hits``: programs loaded from disk; ``misses``: programs traced and (``writes``) saved;
    ``skipped``: calls that took the ordinary jit path because they cannot be cached.
    """
    with _lock:
        d = _state["dir"]
        return {"dir": None if d is None else str(d), **{k: _state[k] for k in ("hits", "misses", "writes", "skipped")}}


def enabled() -> bool:
    return _state["dir"] is not None


# --------------------------------------------------------------------------------------------
# The key.
# --------------------------------------------------------------------------------------------

_source_digest_memo: list[str] = []


def _source_digest() -> str:
    """SHA-256 of jaxmorph's source files and of the versions of what its programs trace."""
    if not _source_digest_memo:
        h = hashlib.sha256()
        root = Path(__file__).resolve().parent
        for p in sorted(root.rglob("*.py")):
            h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
        for dist in ("jax", "jaxlib", "flax", "optax", "chex", "numpy"):
            try:
                v = importlib.metadata.version(dist)
            except importlib.metadata.PackageNotFoundError:
                v = "absent"
            h.update(f"{dist}={v}\n".encode())
        _source_digest_memo.append(h.hexdigest())
    return _source_digest_memo[0]


def _trace_context() -> str | None:
    from jax._src import config as jconfig

    parts = []
    for v in jconfig.trace_context():
        r = repr(v)
        if " at 0x" in r:  # an object without a stable repr: only the empty axis env is accepted
            from jax._src import core as jcore

            empty = not any(getattr(v, a, None) for a in ("axis_sizes", "spmd_axis_names", "explicit_mesh_axis_names"))
            if isinstance(v, jcore.AxisEnv) and empty:
                r = "AxisEnv()"
            else:
                return None
        parts.append(r)
    return repr(tuple(parts))


def _program_key(method, n_steps: int, problem, keys) -> str | None:
    """The entry's key, or ``None`` when this call cannot be cached."""
    from jaxmorph.methods import registry

    if not registry.is_registry_method(method):
        return None
    if getattr(method.config, "progress_every", 0):
        return None  # a host callback: jax.export cannot serialise it
    config = repr(method.config)
    if " at 0x" in config:
        return None
    leaves, treedef = jax.tree.flatten(problem)
    if any(isinstance(x, jax.core.Tracer) for x in [*leaves, keys]):
        return None
    if not (hasattr(keys, "dtype") and keys.dtype == "uint32"):
        return None  # typed key arrays are not serialisable
    tctx = _trace_context()
    if tctx is None:
        return None
    tree = str(treedef)
    if " at 0x" in tree:
        return None
    typeof = getattr(jax, "typeof", None) or jax.api_util.shaped_abstractify  # jax < 0.6 has no typeof
    avals = ";".join(str(typeof(x)) for x in leaves)
    backend = jax.devices()[0]
    text = "\n".join([
        _source_digest(), method.name, config, str(int(n_steps)), tree, avals, str(typeof(keys)),
        tctx, backend.platform, getattr(backend, "device_kind", ""),
    ])
    return hashlib.sha256(text.encode()).hexdigest()


# --------------------------------------------------------------------------------------------
# Load, or export and save.
# --------------------------------------------------------------------------------------------


def _read(path: Path, key: str):
    from jax import export

    try:
        blob = path.read_bytes()
    except OSError:
        return None
    head = _FORMAT + key.encode() + b"\n"
    if not blob.startswith(head):
        return None
    try:
        return export.deserialize(bytearray(blob[len(head):]))
    except Exception:  # noqa: BLE001 -- a damaged or foreign file is a miss
        return None


def _write(path: Path, key: str, payload: bytes) -> None:
    from jaxmorph.report import atomic_write  # a temporary file in the same folder, then a rename

    atomic_write(path, _FORMAT + key.encode() + b"\n" + payload)


def _export(method, n_steps: int, problem, keys):
    from jax import export

    from jaxmorph.methods import core

    treedef = jax.tree.structure(problem)

    def flat(leaves, keys):  # the problem's leaves as inputs: its pytree classes are jaxmorph's own
        return core._solve_seeds(method, n_steps, jax.tree.unflatten(treedef, leaves), keys)

    return export.export(jax.jit(flat))(jax.tree.leaves(problem), keys)


def solve_cached(method, n_steps: int, problem, keys):
    """``_solve_seeds``'s output through the program cache, or ``None`` (not cacheable)."""
    directory = _state["dir"]
    key = None if directory is None else _program_key(method, n_steps, problem, keys)
    if key is None or key in _state["failed"]:
        with _lock:
            _state["skipped"] += 1
        return None
    fn = _state["programs"].get(key)
    if fn is None:
        path = directory / f"{key}.jaxexport"
        exp = _read(path, key)
        if exp is not None:
            with _lock:
                _state["hits"] += 1
        else:
            try:
                exp = _export(method, n_steps, problem, keys)
                payload = bytes(exp.serialize())
            except Exception as e:  # noqa: BLE001 -- what jax.export cannot take runs uncached
                with _lock:
                    _state["failed"].add(key)
                    _state["skipped"] += 1
                warnings.warn(
                    f"jaxmorph cache: the {method.name!r} program could not be exported "
                    f"({type(e).__name__}: {str(e)[:200]}); it runs uncached", RuntimeWarning, stacklevel=3,
                )
                return None
            try:
                _write(path, key, payload)
                written = 1
            except OSError as e:  # a full disk or a removed directory: the result is still returned
                written = 0
                warnings.warn(f"jaxmorph cache: could not write {str(path)!r} ({e})", RuntimeWarning, stacklevel=3)
            with _lock:
                _state["misses"] += 1
                _state["writes"] += written
        fn = jax.jit(exp.call)
        with _lock:
            _state["programs"][key] = fn
    return fn(jax.tree.leaves(problem), keys)

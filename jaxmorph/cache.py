"""JAX's persistent compilation cache, turned on for jaxmorph's programs, and a store of their
traced programs.

:func:`enable_cache` points JAX's persistent compilation cache (``jax_compilation_cache_dir``) at a
directory and makes it keep every compile (no minimum compile time, no minimum entry size), so a
later process that compiles the same program loads the XLA executable from disk instead of
compiling it again. The results are those of a fresh compile (the executable is the same).

It also keeps, in the directory's ``programs/`` folder, the traced and lowered program of each
seeds' run of a built-in method (:func:`jaxmorph.methods.core.solve_seeds`) or front method
(:func:`jaxmorph.methods.front.optimize_front`) and of the float64
scoring of the designs a run returns (:func:`jaxmorph.ground_truth.score`, the command line's
tables) as a serialized :mod:`jax.export` module, so that a later process skips tracing and
lowering too (about half a second for CMA-ES on a 2-core CPU, more for the RL agents) and hands
XLA the same module. A stored
program is used only when everything that decides the trace is the same: the method and its
config, the budget, the problem's classes and static fields, the shapes and dtypes of its arrays
and of the keys, JAX's options (``jax.config.values``, float64 among them; not those of caching and
logging), the JAX version and the platform, and
jaxmorph's own source (a digest of its files); anything else (a method or problem class of your
own, a progress report, several devices) is traced as usual. The ground truths that
:func:`jaxmorph.ground_truth.optimum` searches for are kept in ``optima/`` in the same way, keyed
on the problem's values bit for bit::

    import jaxmorph as jm
    jm.enable_cache()  # $JAXMORPH_CACHE_DIR, else $XDG_CACHE_HOME/jaxmorph, else ~/.cache/jaxmorph
    res = jm.optimize("cmaes", jm.problems.paper("ellipse"), seeds=range(1, 6))

:func:`cache_info` counts the entries and bytes in a cache directory and :func:`clear_cache`
removes them. The ``jaxmorph`` command turns the cache on by default (``--no-cache`` turns it off).

The cache directory is trusted, as JAX says of its cache: do not point it at a directory others
can write to.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path
from typing import Any, Callable

import jax

__all__ = ["enable_cache", "disable_cache", "cache_info", "clear_cache", "default_dir"]

#: JAX's cache stores entry ``KEY`` as the file ``KEY-cache`` and its last use as ``KEY-atime``.
_ENTRY_SUFFIX = "-cache"
_ATIME_SUFFIX = "-atime"

#: Stored programs: ``programs/KEY.jaxexport`` in the cache directory (a serialized ``jax.export.Exported``).
_PROGRAMS = "programs"
_PROGRAM_SUFFIX = ".jaxexport"
#: Bumped when what a stored program is keyed on changes.
_PROGRAM_FORMAT = 1

#: Stored optima: ``optima/KEY.json`` (:func:`jaxmorph.ground_truth.optimum`'s searches, exact floats).
_OPTIMA = "optima"
_OPTIMUM_SUFFIX = ".json"

_store: Path | None = None  # the programs folder while the store is on (enable_cache), else None
# key -> (the jitted call of its program, its serialized bytes), in this process: a key names
# the same program whatever the directory, so a program is loaded or traced once per process
_loaded: dict[str, tuple[Callable, bytes]] = {}
_unstorable: set[str] = set()  # keys whose program jax.export refused, in this process


def default_dir() -> Path:
    """``$JAXMORPH_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxmorph``, else ``~/.cache/jaxmorph``."""
    env = os.environ.get("JAXMORPH_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or (Path.home() / ".cache")
    return Path(base) / "jaxmorph"


def _check_path(path) -> Path | None:
    if path is not None and not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str, a path or None, got {type(path).__name__} {path!r}")
    return None if path is None else Path(path)


def _reset_jax_cache() -> None:
    """Make JAX open the cache directory afresh at its next compile (it opens it once)."""
    from jax.experimental.compilation_cache import compilation_cache

    compilation_cache.reset_cache()


def enable_cache(path: str | os.PathLike | None = None, programs: bool = True) -> Path:
    """Turn on JAX's persistent compilation cache in ``path``, for every compile.

    Sets ``jax_compilation_cache_dir`` to ``path`` (created if absent),
    ``jax_persistent_cache_min_compile_time_secs`` to 0 and
    ``jax_persistent_cache_min_entry_size_bytes`` to -1 (JAX's defaults skip compiles shorter than
    a second, which is most of jaxmorph's).

    Args:
      path: the cache directory. Default: :func:`default_dir`.
      programs: also keep the traced programs of the built-in methods' runs in ``path/programs``
        and the ground truths searched for in ``path/optima`` (see the module's description), so
        that a later process skips their tracing and searches.

    Returns:
      The cache directory.
    """
    if not isinstance(programs, bool):
        raise TypeError(f"programs must be True or False, got {programs!r}")
    root = _check_path(path)
    root = default_dir() if root is None else root
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"path={str(root)!r} cannot be used as a cache directory: {e}") from e
    jax.config.update("jax_compilation_cache_dir", str(root))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    _reset_jax_cache()
    _set_store(root / _PROGRAMS if programs else None)
    return root


def _set_store(where: Path | None) -> None:
    global _store
    _store = where


def disable_cache() -> None:
    """Turn JAX's persistent compilation cache off in this process (``jax_compilation_cache_dir``
    unset); what is on disk stays."""
    jax.config.update("jax_compilation_cache_dir", None)
    _reset_jax_cache()
    _set_store(None)


def _current_dir() -> Path | None:
    d = jax.config.jax_compilation_cache_dir
    return Path(d) if d else None


def _entries(root: Path) -> list[Path]:
    try:
        return [p for p in root.iterdir() if p.is_file() and p.name.endswith((_ENTRY_SUFFIX, _ATIME_SUFFIX))]
    except FileNotFoundError:
        return []
    except NotADirectoryError as e:
        raise ValueError(f"path={str(root)!r} is not a directory") from e


def _stored_files(root: Path, folder: str, suffix: str) -> list[Path]:
    try:
        return [p for p in (root / folder).iterdir() if p.is_file() and p.name.endswith(suffix)]
    except (FileNotFoundError, NotADirectoryError):
        return []


def _programs(root: Path) -> list[Path]:
    return _stored_files(root, _PROGRAMS, _PROGRAM_SUFFIX)


def _optima(root: Path) -> list[Path]:
    return _stored_files(root, _OPTIMA, _OPTIMUM_SUFFIX)


def cache_info(path: str | os.PathLike | None = None) -> dict:
    """What a cache directory holds: ``{"dir", "enabled", "entries", "programs", "optima", "bytes"}``.

    Args:
      path: the directory. Default: the one JAX's cache uses in this process if it is on, else
        :func:`default_dir`.

    Returns:
      ``dir`` (a str), ``enabled`` (whether this process's JAX cache writes there), ``entries``
      (compiled executables stored), ``programs`` (traced programs stored), ``optima`` (ground
      truths stored) and ``bytes`` (their files' total size, with the executables' access-time
      files). A directory that does not exist has 0 entries.
    """
    root = _check_path(path)
    current = _current_dir()
    root = (current or default_dir()) if root is None else root
    files = _entries(root)
    programs, optima = _programs(root), _optima(root)
    return {
        "dir": str(root),
        "enabled": current is not None and current.resolve() == root.resolve(),
        "entries": sum(p.name.endswith(_ENTRY_SUFFIX) for p in files),
        "programs": len(programs),
        "optima": len(optima),
        "bytes": sum(p.stat().st_size for p in files + programs + optima),
    }


def clear_cache(path: str | os.PathLike | None = None) -> dict:
    """Remove the cache's entries, stored programs and optima from ``path`` (default as
    :func:`cache_info`), and the directory itself if nothing else is in it. Files that are neither
    are left alone.

    Returns:
      :func:`cache_info` of the directory before it was cleared.
    """
    info = cache_info(path)
    root = Path(info["dir"])
    for p in _entries(root) + _programs(root) + _optima(root):
        p.unlink(missing_ok=True)
    for d in (root / _PROGRAMS, root / _OPTIMA, root):
        try:
            d.rmdir()
        except (FileNotFoundError, OSError):  # absent, or other files are in it
            pass
    if info["enabled"]:
        _reset_jax_cache()
    return info


# --------------------------------------------------------------------------------------------
# Stored programs (jax.export), keyed on everything that decides their trace.
# --------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _source_digest() -> str:
    """A digest of jaxmorph's own source files (a stored program is the trace of this code)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _own_tree(treedef) -> bool:
    """Whether every node of ``treedef`` is a builtin container or one of jaxmorph's classes (so
    its static fields, as printed in the treedef, decide the trace: nothing of a user's own)."""
    data = treedef.node_data()
    if data is not None:
        kind = data[0]
        if kind not in (tuple, list, dict, type(None)) and not kind.__module__.startswith("jaxmorph."):
            return False
    return all(_own_tree(c) for c in treedef.children())


# JAX options that only say where compiled programs are kept or what is logged; every other option
# (float64, matmul precision, promotion rules, the PRNG, the default device, ...) is part of the key.
_NOT_TRACE = ("jax_compilation_cache_", "jax_persistent_cache_", "jax_enable_compilation_cache",
              "jax_raise_persistent_cache_errors", "jax_explain_cache_misses", "jax_log_compiles",
              "jax_logging_level", "jax_debug_log_modules", "jax_dump_ir_", "jax_compiler_detailed_logging",
              "jax_include_debug_info_in_dumps")


def _trace_options() -> str | None:
    """JAX's options as they stand here (``jax.config.values`` reads the ones a ``with`` block has
    set), as text, less those that only concern caching and logging; ``None`` if this JAX does not
    list them, or inside a mesh (a mesh decides how a program is traced)."""
    values = getattr(jax.config, "values", None)
    if not isinstance(values, dict):
        return None
    if not jax.sharding.get_abstract_mesh().empty or not jax.sharding.get_mesh().empty:
        return None
    return repr(sorted((k, repr(v)) for k, v in values.items() if not k.startswith(_NOT_TRACE)))


def _versions() -> tuple:
    """What a stored program or result is also keyed on: the JAX and jaxlib versions, the device,
    jaxmorph's source."""
    import jaxlib

    device = jax.devices()[0]
    return jax.__version__, jaxlib.__version__, device.platform, device.device_kind, _source_digest()


def _digest(text: str) -> str | None:
    if " at 0x" in text or "..." in text:  # an object without a faithful repr (a function, a
        return None                          # summarised NumPy array) in the key
    return hashlib.sha256(text.encode()).hexdigest()


def _program_key(name: str, static: Any, args: tuple) -> str | None:
    """The store's key of program ``name`` at ``static`` (a plain value: its ``repr`` must decide
    the trace) and ``args`` (pytrees of arrays), or ``None`` where it cannot be keyed safely."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    options = _trace_options()
    if options is None or not _own_tree(treedef) or any(isinstance(x, jax.core.Tracer) for x in leaves):
        return None
    aval = getattr(jax, "typeof", None) or jax.core.get_aval  # jax.typeof is JAX >= 0.4.36's name
    return _digest(repr((_PROGRAM_FORMAT, name, static, str(treedef), [str(aval(x)) for x in leaves], options,
                         _versions())))


@functools.lru_cache(maxsize=None)
def _can_serialize() -> bool:
    """Whether ``jax.export`` can serialize here (it needs the ``flatbuffers`` package)."""
    import importlib.util

    return importlib.util.find_spec("flatbuffers") is not None


def stored_call(name: str, fun: Callable, static: Any, args: tuple, compile_for: str = "latency"):
    """``fun(*args)``, through the program store when it is on and the program can be keyed.

    ``fun`` is a jitted, pure function of ``args`` (pytrees of arrays whose classes are jaxmorph's
    or builtin containers) and ``name`` its name in the store (one name per function); ``static``
    is a plain value whose ``repr`` names everything else that decides ``fun``'s trace. A stored
    program is loaded and called; otherwise ``fun`` is exported (traced and lowered once), written
    atomically and called. Either way XLA compiles (or loads from JAX's cache) the same
    computation, so the results are those of ``fun(*args)``, which is what runs when the store is
    off or cannot keep the program. A loaded program is compiled for ``compile_for``
    (:func:`jaxmorph.runtime.compiler_options`), as ``fun`` is.
    """
    key = None if _store is None or not _can_serialize() else _program_key(name, static, args)
    if key is None or key in _unstorable:
        return fun(*args)
    leaves, treedef = jax.tree_util.tree_flatten(args)
    path = _store / (key + _PROGRAM_SUFFIX)
    entry = _loaded.get(key)
    if entry is None:
        def flat(*xs):
            return fun(*jax.tree_util.tree_unflatten(treedef, xs))

        flat.__name__ = flat.__qualname__ = name  # the program's name in JAX's logs and cache entries
        entry = _load_or_export(path, flat, leaves, compile_for)
        if entry is None:
            _unstorable.add(key)
            return fun(*args)
        _loaded[key] = entry
    elif not path.is_file():  # known to this process, not yet to this directory
        _write(path, entry[1])
    return entry[0](*leaves)


def _load_or_export(path: Path, flat_fun: Callable, leaves: list,
                    compile_for: str) -> tuple[Callable, bytes] | None:
    from jax import export

    from jaxmorph.runtime import jit_for

    try:
        blob = path.read_bytes()
        exported = export.deserialize(bytearray(blob))
    except FileNotFoundError:
        exported = None
    except Exception:  # a damaged or foreign file: trace afresh and replace it
        exported = None
    if exported is None:
        try:
            exported = export.export(jax.jit(flat_fun))(*leaves)
            blob = exported.serialize()
        except Exception:  # something jax.export cannot serialize (e.g. a host callback)
            return None
        _write(path, blob)

    def call(*xs):
        return exported.call(*xs)

    call.__name__ = call.__qualname__ = flat_fun.__name__
    return jit_for(call, compile_for), blob


def _write(path: Path, blob: bytes) -> None:
    from jaxmorph._io import atomic_write

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, blob)
    except OSError:  # a read-only cache: the program still runs, it is just not kept
        pass



# --------------------------------------------------------------------------------------------
# Stored optima: a dense-grid search's result, keyed on the problem's structure and values.
# --------------------------------------------------------------------------------------------

def _optimum_path(problem, settings) -> Path | None:
    """Where the optimum of ``problem`` at ``settings`` (a plain value) is stored, or ``None``:
    the store is off, or the problem holds a class of the user's own (keyed on the problem's
    classes, static fields and leaf values, bit for bit)."""
    import numpy as np

    if _store is None:
        return None
    leaves, treedef = jax.tree_util.tree_flatten(problem)
    if not _own_tree(treedef) or any(isinstance(x, jax.core.Tracer) for x in leaves):
        return None
    values = [(np.shape(x), str(np.asarray(x).dtype), np.asarray(x).tobytes().hex()) for x in leaves]
    key = _digest(repr((_PROGRAM_FORMAT, "optimum", str(treedef), values, settings, _versions())))
    return None if key is None else _store.parent / _OPTIMA / (key + _OPTIMUM_SUFFIX)


def load_optimum(problem, settings) -> dict | None:
    """The stored optimum of ``problem`` at ``settings`` (what :func:`keep_optimum` wrote), or
    ``None``: none stored, the store is off, or the file is damaged."""
    import json

    path = _optimum_path(problem, settings)
    if path is None:
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def keep_optimum(problem, settings, value: dict) -> None:
    """Store ``value`` (JSON) as the optimum of ``problem`` at ``settings``, atomically; nothing
    when the store is off or the directory cannot be written."""
    import json

    path = _optimum_path(problem, settings)
    if path is not None:
        _write(path, json.dumps(value).encode())

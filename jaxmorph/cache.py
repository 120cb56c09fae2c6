"""JAX's persistent compilation cache, turned on for jaxmorph's programs.

:func:`enable_cache` points JAX's persistent compilation cache (``jax_compilation_cache_dir``) at a
directory and makes it keep every compile (no minimum compile time, no minimum entry size), so a
later process that compiles the same program loads the XLA executable from disk instead of
compiling it again. It does nothing else: tracing and lowering still happen in every process, and
the results are those of a fresh compile (the executable is the same)::

    import jaxmorph as jm
    jm.enable_cache()  # $JAXMORPH_CACHE_DIR, else $XDG_CACHE_HOME/jaxmorph, else ~/.cache/jaxmorph
    res = jm.optimize("cmaes", jm.problems.paper("ellipse"), seeds=range(1, 6))

:func:`cache_info` counts the entries and bytes in a cache directory and :func:`clear_cache`
removes them. The ``jaxmorph`` command turns the cache on by default (``--no-cache`` turns it off).

The cache directory is trusted, as JAX says of its cache: do not point it at a directory others
can write to.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["enable_cache", "disable_cache", "cache_info", "clear_cache", "default_dir"]

#: JAX's cache stores entry ``KEY`` as the file ``KEY-cache`` and its last use as ``KEY-atime``.
_ENTRY_SUFFIX = "-cache"
_ATIME_SUFFIX = "-atime"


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


def enable_cache(path: str | os.PathLike | None = None) -> Path:
    """Turn on JAX's persistent compilation cache in ``path``, for every compile.

    Sets ``jax_compilation_cache_dir`` to ``path`` (created if absent),
    ``jax_persistent_cache_min_compile_time_secs`` to 0 and
    ``jax_persistent_cache_min_entry_size_bytes`` to -1 (JAX's defaults skip compiles shorter than
    a second, which is most of jaxmorph's).

    Args:
      path: the cache directory. Default: :func:`default_dir`.

    Returns:
      The cache directory.
    """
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
    return root


def disable_cache() -> None:
    """Turn JAX's persistent compilation cache off in this process (``jax_compilation_cache_dir``
    unset); what is on disk stays."""
    jax.config.update("jax_compilation_cache_dir", None)
    _reset_jax_cache()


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


def cache_info(path: str | os.PathLike | None = None) -> dict:
    """What a cache directory holds: ``{"dir", "enabled", "entries", "bytes"}``.

    Args:
      path: the directory. Default: the one JAX's cache uses in this process if it is on, else
        :func:`default_dir`.

    Returns:
      ``dir`` (a str), ``enabled`` (whether this process's JAX cache writes there), ``entries``
      (compiled executables stored) and ``bytes`` (their files' total size, with their access-time
      files). A directory that does not exist has 0 entries.
    """
    root = _check_path(path)
    current = _current_dir()
    root = (current or default_dir()) if root is None else root
    files = _entries(root)
    return {
        "dir": str(root),
        "enabled": current is not None and current.resolve() == root.resolve(),
        "entries": sum(p.name.endswith(_ENTRY_SUFFIX) for p in files),
        "bytes": sum(p.stat().st_size for p in files),
    }


def clear_cache(path: str | os.PathLike | None = None) -> dict:
    """Remove the cache's entries from ``path`` (default as :func:`cache_info`), and the directory
    itself if nothing else is in it. Files that are not JAX cache entries are left alone.

    Returns:
      :func:`cache_info` of the directory before it was cleared.
    """
    info = cache_info(path)
    root = Path(info["dir"])
    for p in _entries(root):
        p.unlink(missing_ok=True)
    try:
        root.rmdir()
    except (FileNotFoundError, OSError):  # absent, or other files are in it
        pass
    if info["enabled"]:
        _reset_jax_cache()
    return info

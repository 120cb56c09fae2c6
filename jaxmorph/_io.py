"""Atomic file writes (every file the library writes goes through :func:`atomic_write`), and
matplotlib on the non-interactive Agg backend, loaded on first use."""

from __future__ import annotations

import contextlib
import io
import os
import secrets
from pathlib import Path

__all__ = ["atomic_write"]


def atomic_write(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, flushed and
    fsynced, then ``os.replace``. On any error (or Ctrl-C) the temporary file is removed and
    ``path`` keeps its previous content (or stays absent)."""
    path = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    tmp = path.parent / f".{path.name[:64]}.{secrets.token_hex(8)}.tmp"  # short: any accepted name fits
    try:  # created with mode 0666, which the kernel narrows by the umask: the usual mode of a new file
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno is not None and exc.filename != str(path):  # name the file
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
    return path


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path, crop: bool = False) -> Path:
    """Write ``fig`` as a PNG to ``path`` atomically and close it. The figures lay themselves out
    (``tight_layout``); ``crop`` also trims the canvas to what is drawn (for a legend outside the
    axes), at the cost of drawing the figure twice."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight" if crop else None)
    _plt().close(fig)
    return atomic_write(path, buf.getvalue())

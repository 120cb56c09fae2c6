"""Small helpers shared by the benchmarks: environment header, versions, timing, formatting."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import time
from typing import Callable, Iterable

import jax
import numpy as np


def version(package: str) -> str | None:
    """The installed version of ``package`` (its distribution name), or ``None``."""
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def cpu_count() -> str:
    """CPU cores of the machine and, where it differs, the cores this process may use."""
    total = os.cpu_count()
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = total
    return f"{total} CPU cores" + ("" if usable == total else f" ({usable} usable)")


def header(peers: Iterable[str] = ()) -> str:
    """One block describing the machine and the versions that produced the numbers below it."""
    dev = jax.devices()[0]
    core = ", ".join(f"{p} {version(p) or '-'}" for p in ("jax", "jaxlib", "numpy", "optax", "flax"))
    x64 = "float64" if jax.config.jax_enable_x64 else "float32"
    lines = [
        f"{core}; default dtype {x64}",
        f"device {dev.device_kind} ({dev.platform}, {jax.device_count()} device(s)), {cpu_count()}, "
        f"{platform.processor() or platform.machine()}, python {platform.python_version()}",
    ]
    from jaxmorph import runtime

    opts = runtime.compiler_options("latency")
    lines.append("search programs compiled with " + (", ".join(f"{k}={v}" for k, v in opts) if opts
                                                     else "XLA's defaults") + "; RL training with XLA's defaults")
    peers = list(peers)
    if peers:
        lines.append("peers: " + ", ".join(f"{p} {version(p) or 'not installed'}" for p in peers))
    return "\n".join(lines)


def timed(fn: Callable, *args, **kwargs):
    """``(seconds, result)`` of one call, waiting for every array in the result to be ready."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args, **kwargs))
    return time.perf_counter() - t0, out


def first_and_best(run: Callable[[int], object], repeats: int):
    """Time ``run(0)`` (compiles and runs) and ``run(1..repeats)`` (cached; different inputs).

    Returns:
      ``(first_s, run_s, result_of_run_0)``: ``run_s`` is the best of the repeated calls, and
      ``first_s - run_s`` estimates the compile (and tracing) time.
    """
    first, out = timed(run, 0)
    best = min(timed(run, r)[0] for r in range(1, max(1, repeats) + 1))
    return first, best, out


def fmt_count(x: float, budget: int) -> str:
    """An evaluation count, or ``>budget`` when the target was not reached (``inf``)."""
    return f">{budget}" if not np.isfinite(x) else f"{x:.0f}"


def fmt_gap(x: float) -> str:
    """A gap ``optimum - reward`` (slightly negative: a rounding-level win over the reference)."""
    return "-" if not np.isfinite(x) else f"{x:.1e}"


def fmt_ratio(ours: float, peer: float) -> str:
    """``ours / peer`` (``-`` when either is missing or infinite)."""
    if not (np.isfinite(ours) and np.isfinite(peer)) or peer <= 0:
        return "-"
    return f"{ours / peer:.3f}"


def interleaved_best(calls: Iterable[Callable[[int], object]], rounds: int, start: int = 1) -> list[float]:
    """Best seconds of each (already compiled) call, timed in alternation for ``rounds`` rounds.

    Alternating the contenders call by call exposes them to the same machine load, which matters
    more than the number of repeats on a shared CPU. Call ``r`` of round ``r`` gets input
    ``start + r`` (e.g. a different block of seeds).
    """
    calls = list(calls)
    best = [float("inf")] * len(calls)
    for r in range(rounds):
        for i, c in enumerate(calls):
            best[i] = min(best[i], timed(c, start + r)[0])
    return best

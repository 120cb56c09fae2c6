"""How XLA's CPU runtime uses the cores: :func:`configure_cpu` and :func:`cpu_runtime_info`.

JAX's CPU defaults suit a quiet bare-metal machine. On a small virtual machine a thread wake-up on
the other core costs tens of microseconds, and the defaults pay it on every call and inside every
compiled step:

* **async dispatch**: every computation of more than 1,000 flops runs on a worker thread, not on
  the calling one (JAX's ``jax_cpu_enable_async_dispatch``, read when the backend starts);
* **intra-op threads**: XLA splits every loop fusion whose modelled cost exceeds ~100 us of one core
  into one task per thread of its pool (one thread per core), and the pool size is fixed when the
  backend starts (environment variable ``PJRT_NPROC``).

``benchmarks/reward_throughput.py`` and ``benchmarks/train_throughput.py --cpu-threads 1`` time
both layouts; sharding the seeds over several CPU devices (``devices`` here, ``devices="all"`` in
:func:`jaxmorph.optimize`) runs one smaller program per core.

All three settings take effect only when JAX starts its backend (the first ``jax.devices()`` or
array operation), so :func:`configure_cpu` must run before that; ``import jaxmorph`` does not start
it. Nothing here changes a number: the same programs run with another thread layout.
"""

from __future__ import annotations

import operator
import os
from typing import Any

import jax

__all__ = ["configure_cpu", "cpu_runtime_info"]


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # pragma: no cover - a JAX without the private helper
        return False


def _check_count(name: str, value: Any) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool):
        raise TypeError(f"{name} must be a positive int or None, got {value!r}")
    try:
        n = operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be a positive int or None, got {value!r}") from None
    if n < 1:
        raise ValueError(f"{name} must be >= 1, got {value!r}")
    return n


def configure_cpu(
    *, threads: int | None = None, async_dispatch: bool | None = None, devices: int | None = None
) -> None:
    """Choose XLA's CPU thread layout; call before JAX starts its backend.

    Args:
      threads: size of XLA's intra-op thread pool (sets ``PJRT_NPROC``). ``1`` runs every compiled
        program on one thread with no cross-core wake-ups: fastest for reward batches and small
        networks on a small VM. XLA uses at least one thread per CPU device.
      async_dispatch: ``False`` runs each computation on the calling thread (JAX's
        ``jax_cpu_enable_async_dispatch``); a call then returns when its result is ready.
      devices: number of XLA CPU devices (JAX's ``jax_num_cpu_devices``), to shard seeds over
        with ``optimize(..., devices="all")``.

    ``None`` leaves a setting as it is. Raises ``RuntimeError`` if the backend has already started
    and a setting is given (restart the interpreter; ``PJRT_NPROC`` and ``JAX_NUM_CPU_DEVICES`` may
    also be set in the environment before Python starts, async dispatch only through
    ``jax.config``); ``TypeError``/``ValueError`` name a bad argument and its value.
    """
    threads = _check_count("threads", threads)
    devices = _check_count("devices", devices)
    if async_dispatch is not None and not isinstance(async_dispatch, bool):
        raise TypeError(f"async_dispatch must be True, False or None, got {async_dispatch!r}")
    if threads is None and devices is None and async_dispatch is None:
        return
    if _backend_started():
        raise RuntimeError(
            "configure_cpu(threads=..., async_dispatch=..., devices=...) must run before JAX starts "
            "its backend (the first jax.devices() call or array operation); it has started already. "
            "Call it at the top of the program (restart the interpreter), or set PJRT_NPROC and "
            "JAX_NUM_CPU_DEVICES in the environment before Python starts."
        )
    if threads is not None:
        os.environ["PJRT_NPROC"] = str(threads)  # read by XLA's CPU client when it is created
    if async_dispatch is not None:
        jax.config.update("jax_cpu_enable_async_dispatch", async_dispatch)
    if devices is not None:
        jax.config.update("jax_num_cpu_devices", devices)


def cpu_runtime_info() -> dict:
    """The CPU thread layout in effect (or that will be, if the backend has not started):
    ``{"threads", "async_dispatch", "devices", "cores"}``. ``threads`` is XLA's intra-op pool size
    (``PJRT_NPROC``/``NPROC`` if set, else the cores this process may run on, and at least one per
    device); ``devices`` is ``None`` until the backend has started."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    threads = cores
    for name in ("PJRT_NPROC", "NPROC"):
        value = os.environ.get(name, "")
        if value.strip().lstrip("-").isdigit():
            threads = max(0, int(value))
            break
    devices = len(jax.devices("cpu")) if _backend_started() else None
    if devices is not None:
        threads = max(threads, devices)
    return {
        "threads": threads,
        "async_dispatch": bool(jax.config.read("jax_cpu_enable_async_dispatch")),
        "devices": devices,
        "cores": cores,
    }

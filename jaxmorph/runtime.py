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
it. No thread layout changes a number: the same programs run with another layout.

**How programs are compiled.** XLA's CPU compiler has two code emitters for fused loops: its newer
"fusion emitters" (the default) and the older ones. The older ones compile jaxmorph's search
programs (a method's run, a scoring, a ground-truth search) in 25-55% less time and run them about
as fast, so jaxmorph compiles those with them (``compile_for="latency"``: XLA's
``xla_cpu_use_fusion_emitters=False`` for that program only). The RL agents' training programs
run 1.3-1.5x faster with the defaults (docs/cache.md), so they keep them
(``compile_for="throughput"``, :attr:`jaxmorph.methods.core.Method.compile_for`). The two
emitters compile the reward's loops into different vector code, so about one reward in ten
differs in its last bits in float32 (1e-16 in float64): CMA-ES, L-BFGS and random search give
the same results bit for bit either way, the grid the same designs with some rewards an ulp
apart, PSO the same BEST, BO runs that part in float32 rounding. :func:`set_latency_compile`
turns this off (as does the environment variable ``JAXMORPH_LATENCY_COMPILE=0``): every program
then gets XLA's defaults, or what XLA_FLAGS says. Where this XLA does not know the option, or the
backend is not the CPU, nothing changes.
"""

from __future__ import annotations

import operator
import os
from typing import Any

import jax

__all__ = ["configure_cpu", "cpu_runtime_info", "set_latency_compile", "compiler_options", "jit_for"]

#: What a program can be compiled for (see the module's docstring).
COMPILE_FOR = ("latency", "throughput")
#: XLA's options for a program compiled for latency.
LATENCY_OPTIONS = (("xla_cpu_use_fusion_emitters", False),)
_latency = os.environ.get("JAXMORPH_LATENCY_COMPILE", "1").strip().lower() not in ("0", "false", "no", "off")
_known: bool | None = None  # whether this XLA knows LATENCY_OPTIONS (None: not tried yet)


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


def set_latency_compile(enabled: bool) -> bool:
    """Compile jaxmorph's search programs with XLA's older CPU emitters (``True``, the default) or
    with XLA's defaults (``False``); returns the previous setting. Programs compiled already keep
    their code; the next call of a method compiles (or loads from JAX's cache) the program for the
    new setting."""
    global _latency
    if not isinstance(enabled, bool):
        raise TypeError(f"enabled must be True or False, got {enabled!r}")
    previous, _latency = _latency, enabled
    return previous


def check_compile_for(value, name: str = "compile_for") -> str:
    """``value`` if it is one of :data:`COMPILE_FOR`, else a ``ValueError`` naming ``name``."""
    if value not in COMPILE_FOR:
        raise ValueError(f"{name} must be 'latency' or 'throughput', got {value!r}")
    return value


def compiler_options(compile_for: str = "latency") -> tuple:
    """XLA's options, as ``((name, value), ...)``, for a program compiled for ``compile_for``
    (``"latency"`` or ``"throughput"``) here and now: ``()`` means XLA's defaults."""
    if check_compile_for(compile_for) == "throughput" or not _latency or _known is False:
        return ()
    if jax.default_backend() != "cpu":
        return ()
    return LATENCY_OPTIONS


class jit_for:
    """``jax.jit(fun, **jit_kwargs)``, compiled with :func:`compiler_options` of ``compile_for``
    at each call (one ``jax.jit`` per set of options). Attributes (``lower``, ``trace``, ...) are
    those of the jit for the current options. If this XLA does not know an option, the first
    compile says so and every later program gets XLA's defaults. Called inside a trace (another
    jit, ``jax.export``, a ``vmap``), it is a plain ``jax.jit``: XLA compiles the outer program,
    with the outer program's options."""

    def __init__(self, fun, compile_for: str = "latency", **jit_kwargs):
        check_compile_for(compile_for)
        self._fun, self._compile_for, self._kwargs = fun, compile_for, jit_kwargs
        self._jits: dict = {}
        self.__wrapped__ = fun
        self.__name__ = getattr(fun, "__name__", "jit_for")

    def _jit(self, options: tuple):
        jitted = self._jits.get(options)
        if jitted is None:
            jitted = self._jits[options] = jax.jit(self._fun, compiler_options=dict(options) or None,
                                                  **self._kwargs)
        return jitted

    def __call__(self, *args, **kwargs):
        global _known
        options = compiler_options(self._compile_for)
        if options and any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves((args, kwargs))):
            options = ()  # a nested jit: JAX takes compiler options only on the outermost one
        if not options or _known:
            return self._jit(options)(*args, **kwargs)
        try:
            out = self._jit(options)(*args, **kwargs)
        except jax.errors.JaxRuntimeError as exc:
            if "No such compile option" not in str(exc):
                raise
            _known = False
            return self._jit(())(*args, **kwargs)
        _known = True
        return out

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self._jit(compiler_options(self._compile_for)), name)

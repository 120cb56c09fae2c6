"""``jaxmorph.configure_cpu``: the CPU thread layout, set before JAX starts its backend.

The layout is fixed when the backend starts, so each setting is checked in a fresh interpreter
(a subprocess). What each check reads is outside jaxmorph: the number of XLA intra-op threads from
the kernel's thread names (``/proc/self/task/*/comm``), the device count from ``jax.devices()``,
async dispatch from ``jax.config``; and the numbers from a run under JAX's defaults.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import jax
import jax.numpy as jnp

import jaxmorph as jm

_RUN = textwrap.dedent(
    """
    import json, os, sys
    import jaxmorph as jm
    from jax._src import xla_bridge
    kwargs = json.loads(sys.argv[1])
    started_at_import = xla_bridge.backends_are_initialized()
    jm.configure_cpu(**kwargs)
    import jax, numpy as np
    prob = jm.problems.paper("rectangle")
    d = np.random.default_rng(0).uniform(0.05, 0.6, (2048, 3)).astype(np.float32)
    reward = np.asarray(jax.jit(lambda d: jm.reward(d, prob.task))(d))
    sac = jm.optimize("sac", prob, seeds=(1, 2), budget=160, widths=(16, 16), learning_starts=32,
                      batch_size=64)
    cma = jm.optimize("cmaes", prob, seeds=(1, 2), budget=120)
    names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
    try:
        jm.configure_cpu(threads=2)
        late = None
    except RuntimeError as e:
        late = str(e)
    print(json.dumps({
        "started_at_import": started_at_import,
        "xla_threads": sum("XLAEigen" in n for n in names),
        "devices": jax.device_count(),
        "async": bool(jax.config.read("jax_cpu_enable_async_dispatch")),
        "info": jm.cpu_runtime_info(),
        "late": late,
        "reward": reward.tolist(),
        "sac": np.asarray(sac.curve).tolist(),
        "cmaes": np.asarray(cma.best_reward).tolist(),
    }))
    """
)


def _start(**kwargs) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k not in ("PJRT_NPROC", "NPROC", "JAX_NUM_CPU_DEVICES")}
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split() if "device_count" not in f)
    return subprocess.Popen(
        [sys.executable, "-c", _RUN, json.dumps(kwargs)], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )


@pytest.fixture(scope="module")
def runs():
    # The default layout runs first and fills the run's compilation cache (conftest.py); the
    # one-thread layout compiles the same programs (the thread count is not a compile option), so
    # it loads them, while two devices compile their own, at the same time.
    out = {}

    def finish(name, proc):
        stdout, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, f"{name}: {stderr[-3000:]}"
        out[name] = json.loads(stdout.strip().splitlines()[-1])

    finish("default", _start())
    later = {"tuned": _start(threads=1, async_dispatch=False), "devices": _start(devices=2, async_dispatch=True)}
    for name, proc in later.items():
        finish(name, proc)
    return out


linux_only = pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="reads Linux thread names")


@linux_only
def test_threads_and_dispatch_take_effect(runs):
    cores = len(os.sched_getaffinity(0))
    assert runs["default"]["started_at_import"] is False  # import jaxmorph leaves the backend alone
    assert runs["default"]["xla_threads"] == cores and runs["default"]["async"] is True
    assert runs["tuned"]["xla_threads"] == 1 and runs["tuned"]["async"] is False
    assert runs["tuned"]["devices"] == 1 and runs["default"]["devices"] == 1
    # two devices: XLA keeps at least one thread per device
    assert runs["devices"]["devices"] == 2 and runs["devices"]["xla_threads"] == max(2, cores)
    for name, run in runs.items():
        info = run["info"]
        assert info["threads"] == run["xla_threads"], name
        assert info["async_dispatch"] is run["async"] and info["devices"] == run["devices"], name


def test_same_numbers_in_every_layout(runs):
    ref = runs["default"]
    for name in ("tuned", "devices"):
        # The reward is elementwise work and one dot per design: the layout splits rows, never a sum.
        np.testing.assert_array_equal(runs[name]["reward"], ref["reward"], err_msg=name)
        np.testing.assert_allclose(runs[name]["sac"], ref["sac"], rtol=0, atol=1e-5, err_msg=name)
        np.testing.assert_allclose(runs[name]["cmaes"], ref["cmaes"], rtol=0, atol=1e-6, err_msg=name)


def test_too_late_is_an_error_naming_the_fix(runs):
    for run in runs.values():
        assert "before JAX starts its backend" in run["late"] and "PJRT_NPROC" in run["late"]
    # in this process the backend is running
    jm.reward(np.array([0.3, 0.2, 1.0], np.float32), jm.Circle(0.3)).block_until_ready()
    with pytest.raises(RuntimeError, match="before JAX starts"):
        jm.configure_cpu(async_dispatch=False)
    jm.configure_cpu()  # nothing asked: nothing to refuse


@pytest.mark.parametrize(
    "kwargs, exc, text",
    [
        (dict(threads=0), ValueError, "threads must be >= 1, got 0"),
        (dict(threads=-2), ValueError, "threads must be >= 1, got -2"),
        (dict(threads=1.5), TypeError, "threads must be a positive int or None, got 1.5"),
        (dict(threads=True), TypeError, "threads must be a positive int or None, got True"),
        (dict(devices=0), ValueError, "devices must be >= 1, got 0"),
        (dict(devices="2"), TypeError, "devices must be a positive int or None, got '2'"),
        (dict(async_dispatch=0), TypeError, "async_dispatch must be True, False or None, got 0"),
    ],
)
def test_bad_arguments_name_the_argument_and_value(kwargs, exc, text):
    # checked before the backend state, so these raise even though this process's backend runs
    with pytest.raises(exc, match=text.replace("(", r"\(").replace(")", r"\)")):
        jm.configure_cpu(**kwargs)


# ---------------------------------------------------------------------------------------------
# How programs are compiled: for latency (XLA's older CPU emitters) or throughput (its defaults).
# ---------------------------------------------------------------------------------------------

from jaxmorph import ground_truth, runtime  # noqa: E402
from jaxmorph.methods import core, registry  # noqa: E402


def test_search_methods_compile_for_latency_and_the_rl_agents_for_throughput():
    kinds = {name: registry.get_method(name).compile_for for name in registry.available()}
    defaults = {"sac", "ddpg", "ppo"}  # training loops
    assert {k for k, v in kinds.items() if v == "throughput"} == defaults
    assert all(v == "latency" for k, v in kinds.items() if k not in defaults)
    assert runtime.compiler_options("throughput") == ()
    assert runtime.compiler_options("latency") == runtime.LATENCY_OPTIONS  # on this CPU, this XLA
    previous = runtime.set_latency_compile(False)
    try:
        assert previous is True and runtime.compiler_options("latency") == ()
    finally:
        runtime.set_latency_compile(previous)


def test_either_setting_gives_a_run_its_numbers():
    ellipse = jm.problems.paper("ellipse")
    # CMA-ES gives the same bits with both emitters (docs/cache.md); in the suite XLA_FLAGS asks
    # for the older ones everywhere, so this checks that the switch reaches a fresh program and
    # that both paths give the run the optimiser's numbers
    runs = []
    for enabled in (False, True):
        previous = runtime.set_latency_compile(enabled)
        try:
            runs.append(jm.optimize("cmaes", ellipse, seeds=(3, 4), budget=120))
        finally:
            runtime.set_latency_compile(previous)
    np.testing.assert_array_equal(np.asarray(runs[0].rewards), np.asarray(runs[1].rewards))
    # BEST's reward is its design's, scored on its own in float64
    for run in runs:
        np.testing.assert_allclose(np.asarray(run.best_reward),
                                   ground_truth.score(ellipse, np.asarray(run.best_action)), rtol=0, atol=1e-6)


def test_an_option_this_xla_does_not_know_falls_back_to_the_defaults(monkeypatch):
    monkeypatch.setattr(runtime, "LATENCY_OPTIONS", (("xla_cpu_no_such_option_for_jaxmorph", False),))
    monkeypatch.setattr(runtime, "_known", None)
    f = runtime.jit_for(lambda x, k: jnp.sin(x) * k, static_argnums=(1,))
    x = np.linspace(0.0, 1.0, 7, dtype=np.float32)
    np.testing.assert_allclose(np.asarray(f(x, 3)), np.sin(x) * 3, rtol=1e-6)
    assert runtime._known is False
    assert runtime.compiler_options("latency") == ()  # every later program: XLA's defaults
    np.testing.assert_allclose(np.asarray(f(x, 2)), np.sin(x) * 2, rtol=1e-6)


def test_a_latency_program_inside_another_trace_is_a_plain_jit():
    # JAX takes compiler options on the outermost jit only; nested, the outer program decides
    f = runtime.jit_for(lambda x: jnp.cos(x) + x)
    x = np.linspace(-1.0, 1.0, 5, dtype=np.float32)
    want = np.cos(x) + x
    np.testing.assert_allclose(np.asarray(jax.jit(lambda y: f(y) * 2)(x)), want * 2, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(jax.vmap(f)(x[:, None])[:, 0]), want, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(jax.grad(lambda y: f(y).sum())(x)), 1 - np.sin(x), rtol=1e-6)


def test_bad_compile_settings_name_the_argument():
    ellipse = jm.problems.paper("ellipse")
    with pytest.raises(TypeError, match="enabled must be True or False, got 'yes'"):
        runtime.set_latency_compile("yes")
    with pytest.raises(ValueError, match="compile_for must be 'latency' or 'throughput', got 'fast'"):
        runtime.jit_for(lambda x: x, "fast")
    with pytest.raises(ValueError, match="compile_for must be 'latency' or 'throughput', got 'fast'"):
        runtime.compiler_options("fast")
    odd = registry.get_method("random")._replace(compile_for="fast")
    with pytest.raises(ValueError, match="method 'random': compile_for must be 'latency' or 'throughput'"):
        jm.optimize(odd, ellipse, seeds=(1,), budget=32)

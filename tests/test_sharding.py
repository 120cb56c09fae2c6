"""Seeds sharded across devices (``optimize(..., devices=...)``) and across processes.

Multi-device runs need more than one XLA device, which this CPU gets only from
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` set before jax is imported, so they run in
subprocesses. The reference is always the plain single-device call, run in the same subprocess.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import jaxmorph as jm

FIELDS = ("best_reward", "greedy_reward", "best_action", "greedy_action", "curve", "rewards")

# Runs in a subprocess with 4 CPU devices; prints one JSON line of comparisons.
_FOUR_DEVICES = textwrap.dedent(
    """
    import os, json
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
    import jax, numpy as np
    import jaxmorph as jm
    from jaxmorph.methods import core

    FIELDS = %r
    out = {"n_devices": jax.device_count()}
    prob = jm.problems.paper("ellipse")
    # CMA-ES and an RL agent: the sharding is the driver's, the same for every method
    runs = {
        "cmaes": dict(budget=120),
        "sac": dict(budget=200, widths=(16, 16), learning_starts=64, batch_size=32),
    }
    for name, kw in runs.items():
        kw = dict(kw)
        budget = kw.pop("budget")
        # 5 seeds on 4 devices: padded to 8, the padding dropped
        single = jm.optimize(name, prob, seeds=(1, 2, 3, 4, 5), budget=budget, **kw)
        shard = jm.optimize(name, prob, seeds=(1, 2, 3, 4, 5), budget=budget, devices="all", **kw)
        out[name] = {f: float(np.max(np.abs(np.asarray(getattr(single, f)) - np.asarray(getattr(shard, f)))))
                     for f in FIELDS}
        out[name]["shape"] = list(np.shape(shard.best_reward))
        out[name]["n_evals"] = [single.n_evals, shard.n_evals]
        if name == "cmaes":
            # one seed per device (4 seeds, no padding) against the same seeds in the single-device run
            four = jm.optimize(name, prob, seeds=(1, 2, 3, 4), budget=budget, devices=4, **kw)
            out["one_per_device"] = {
                f: float(np.max(np.abs(np.asarray(getattr(single, f))[:4] - np.asarray(getattr(four, f)))))
                for f in FIELDS
            }
            # two of the four devices, given as device objects: 5 seeds padded to 6
            two = jm.optimize(name, prob, seeds=(1, 2, 3, 4, 5), budget=budget, devices=jax.devices()[2:], **kw)
            out["two_devices"] = float(np.max(np.abs(np.asarray(two.best_reward) - np.asarray(single.best_reward))))
    # progress with devices: each device reports on its own seeds; the numbers are the same
    import io, sys
    plain = jm.optimize("cmaes", prob, seeds=(1, 2, 3, 4, 5), budget=120, devices="all")
    err, sys.stderr = sys.stderr, io.StringIO()
    shown = jm.optimize("cmaes", prob, seeds=(1, 2, 3, 4, 5), budget=120, devices="all", progress=True)
    jax.effects_barrier()
    lines, sys.stderr = sys.stderr.getvalue().splitlines(), err
    out["progress"] = {
        "same": all(np.array_equal(np.asarray(getattr(plain, f)), np.asarray(getattr(shown, f))) for f in FIELDS),
        "lines": lines,
    }
    try:
        jm.optimize("cmaes", prob, seeds=(1,), budget=120, devices=5)
    except ValueError as exc:
        out["too_many"] = str(exc)
    print("RESULT " + json.dumps(out))
    """
) % (FIELDS,)


def _run_script(code: str, timeout: int = 400, env=None) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=env
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads(lines[-1][len("RESULT "):])


@pytest.fixture(scope="module")
def four_devices():
    return _run_script(_FOUR_DEVICES)


def test_subprocess_sees_four_devices(four_devices):
    assert four_devices["n_devices"] == 4


@pytest.mark.parametrize("name", ["cmaes", "sac"])
def test_sharded_run_equals_single_device_run(four_devices, name):
    r = four_devices[name]
    assert r["shape"] == [5]  # 5 seeds on 4 devices: padded to 8, padding dropped
    assert r["n_evals"][0] == r["n_evals"][1]
    # Blocks of 2 seeds per device instead of one block of 5 (and, below, one seed per device
    # against each seed alone): XLA may vectorise and fuse differently, so the runs agree up to
    # float32 rounding (a few ulps of the rewards, a little more on per-evaluation arrays).
    for f in FIELDS:
        tol = 2e-5 if f.endswith("reward") else 1e-4
        assert r[f] <= tol, (name, f, r[f])
        if name == "cmaes":
            one = four_devices["one_per_device"][f]
            assert one <= tol, (name, "one per device", f, one)


def test_progress_with_devices_reports_per_device_and_changes_nothing(four_devices):
    p = four_devices["progress"]
    assert p["same"]
    # 10 generations of 12 evaluations, reported by each of the 4 devices
    done = sorted(int(line.split(": ")[1].split("/")[0]) for line in p["lines"])
    assert done == sorted(12 * g for g in range(1, 11) for _ in range(4))
    assert all(line.startswith("cmaes on ellipse: ") for line in p["lines"])


def test_devices_as_a_sequence_of_device_objects(four_devices):
    assert four_devices["two_devices"] <= 2e-5


def test_more_devices_than_exist_is_refused_with_advice(four_devices):
    msg = four_devices["too_many"]
    assert "devices=5" in msg and "4 device" in msg and "xla_force_host_platform_device_count" in msg


@pytest.mark.parametrize(
    "devices, exc, words",
    [
        (2, ValueError, "devices=2"),  # this process has one CPU device
        (0, ValueError, "devices=0"),
        ("gpu", ValueError, "'gpu'"),
        ([], TypeError, "[]"),
        ([0, 1], TypeError, "[0, 1]"),
        (1.5, TypeError, "1.5"),
    ],
)
def test_bad_devices_argument_names_the_value(devices, exc, words):
    import jax

    if jax.device_count() != 1:  # pragma: no cover - the test process has one device
        pytest.fail("expected one device in the test process")
    with pytest.raises(exc) as info:
        jm.optimize("random", jm.problems.paper("ellipse"), seeds=(0,), budget=64, devices=devices)
    assert words in str(info.value)


def test_one_device_sharding_equals_plain_call():
    prob = jm.problems.paper("ellipse")
    a = jm.optimize("cmaes", prob, seeds=(1, 2), budget=60)
    b = jm.optimize("cmaes", prob, seeds=(1, 2), budget=60, devices="all")
    for f in FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))


# Two processes x two CPU devices each, joined by jax.distributed (JAX's own runtime, gloo
# collectives on the CPU): every process gets all five seeds' results.
_WORKER = textwrap.dedent(
    """
    import os, sys, json
    pid, port = int(sys.argv[1]), sys.argv[2]
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    import jax
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=f"localhost:{port}", num_processes=2, process_id=pid)
    import numpy as np
    import jaxmorph as jm
    res = jm.optimize("cmaes", jm.problems.paper("ellipse"), seeds=(1, 2, 3, 4, 5), budget=120,
                      devices="all")
    print("RESULT " + json.dumps({"process_count": jax.process_count(), "devices": jax.device_count(),
          "best_reward": np.asarray(res.best_reward).tolist(),
          "best_action": np.asarray(res.best_action).tolist()}))
    """
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_multi_process_run_gives_every_process_every_seed():
    port = str(_free_port())
    env = dict(os.environ)
    procs = [
        subprocess.Popen([sys.executable, "-c", _WORKER, str(pid), port], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
        for pid in (0, 1)
    ]
    outs = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=400)
        assert p.returncode == 0, stderr[-3000:]
        line = [ln for ln in stdout.splitlines() if ln.startswith("RESULT ")][-1]
        outs.append(json.loads(line[len("RESULT "):]))
    ref = jm.optimize("cmaes", jm.problems.paper("ellipse"), seeds=(1, 2, 3, 4, 5), budget=120)
    for o in outs:
        assert o["process_count"] == 2 and o["devices"] == 4
        np.testing.assert_allclose(o["best_reward"], np.asarray(ref.best_reward), atol=1e-5)
        np.testing.assert_allclose(o["best_action"], np.asarray(ref.best_action), atol=1e-4)
    assert outs[0] == outs[1]

"""Joint torques by recursive Newton-Euler: jaxmorph's jitted, batched RNEA against Pinocchio's.

Run:  python benchmarks/dynamics.py [--designs 1024] [--samples 720] [--calls 20000] [--quick]

1,024 random 3-link arms (lengths in [0.1, 0.5] m, one aluminium tube mass model with motors, a
payload and gravity 9.81), each along its own smooth periodic posture trajectory of 720 samples
(``q(s) = q0 + sum_k a_k sin(2 pi k s + phi_k)``, k = 1..3, with its exact ``qd`` and ``qdd`` at a
2 s period): 737,280 postures in all.

* ours: ``jaxmorph.dynamics.inverse_dynamics`` on all postures in one jitted call, float64 and
  float32 (best of a few repeats after compiling; compile time shown separately);
* Pinocchio ``rnea`` called from Python, one call per posture (a Python loop over ``--calls``
  postures of the first designs, scaled to all postures);
* Pinocchio's C++ loop: ``rneaInParallel`` on one thread, one call per design over its 720
  postures (all designs), so that the Python overhead is paid once per design;
* a second estimate of Pinocchio's C++ cost per posture: the per-call time of the Python loop minus
  that of a trivial call (``rnea`` on a model with no joints, same argument conversion).

Before timing, both compute the same torques (checked on the postures of the Python loop).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import header  # noqa: E402

from jaxmorph import dynamics as dyn  # noqa: E402

RHO, RO, RI, MOTORS, PAYLOAD, G = 2700.0, 0.025, 0.02, (0.0, 1.2, 0.6), 0.5, 9.81
PERIOD = 2.0


def postures(rng, designs, samples, n=3):
    """``q, qd, qdd`` ``(designs, samples, n)`` of smooth periodic joint trajectories (exact rates)."""
    s = np.arange(samples) / samples
    q0 = rng.uniform(-np.pi, np.pi, (designs, 1, n))
    k = np.arange(1, 4)[:, None, None, None]  # harmonics
    amp = rng.uniform(0, 0.6, (3, designs, 1, n)) / k
    phase = rng.uniform(0, 2 * np.pi, (3, designs, 1, n))
    w = 2 * np.pi * k / PERIOD
    arg = 2 * np.pi * k * s[None, None, :, None] + phase
    q = q0 + np.sum(amp * np.sin(arg), 0)
    qd = np.sum(amp * w * np.cos(arg), 0)
    qdd = np.sum(-amp * w * w * np.sin(arg), 0)
    return q, qd, qdd


def pinocchio_model(pin, lengths):
    model = pin.Model()
    parent = 0
    for i, length in enumerate(lengths):
        placement = pin.SE3(np.eye(3), np.array([0.0 if i == 0 else lengths[i - 1], 0.0, 0.0]))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        m = RHO * np.pi * (RO**2 - RI**2) * length
        izz = m * (length**2 / 12 + (RO**2 + RI**2) / 4)
        body = pin.Inertia(m, np.array([length / 2, 0.0, 0.0]), np.diag([m * (RO**2 + RI**2) / 2, izz, izz]))
        point = MOTORS[i + 1] if i < len(lengths) - 1 else PAYLOAD
        model.appendBodyToJoint(jid, body + pin.Inertia(point, np.array([length, 0.0, 0.0]), np.zeros((3, 3))), pin.SE3.Identity())
        parent = jid
    model.gravity = pin.Motion(np.array([0.0, -G, 0.0]), np.zeros(3))
    return model


def best_of(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--designs", type=int, default=1024)
    ap.add_argument("--samples", type=int, default=720)
    ap.add_argument("--calls", type=int, default=20000, help="postures in Pinocchio's Python loop")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="64 designs, 2,000 Python calls, 2 repeats")
    args = ap.parse_args()
    if args.quick:
        args.designs, args.calls, args.repeats = 64, 2000, 2
    import pinocchio as pin

    jax.config.update("jax_enable_x64", True)
    print(header(["pin"]))
    rng = np.random.default_rng(0)
    nd, ns = args.designs, args.samples
    total = nd * ns
    lengths = rng.uniform(0.1, 0.5, (nd, 3))
    q, qd, qdd = postures(rng, nd, ns)
    model = dyn.MassModel(density=RHO, outer_radius=RO, inner_radius=RI, motor_mass=MOTORS, payload=PAYLOAD, gravity=G)
    torques = jax.jit(lambda l, q, qd, qdd: dyn.inverse_dynamics(l[:, None, :], q, qd, qdd, model))
    print(f"\n3-link arms: {nd} designs x {ns} postures = {total:,} RNEA evaluations per run")

    rows = []
    tau64 = None
    for dtype in (jnp.float64, jnp.float32):
        xs = [jnp.asarray(x, dtype) for x in (lengths, q, qd, qdd)]
        t0 = time.perf_counter()
        out = jax.block_until_ready(torques(*xs))
        first = time.perf_counter() - t0
        sec = best_of(lambda: torques(*xs), args.repeats)
        if dtype == jnp.float64:
            tau64 = np.asarray(out)
        else:
            err32 = np.max(np.abs(np.asarray(out, np.float64) - tau64)) / np.max(np.abs(tau64))
        rows.append((f"jaxmorph RNEA, jit, {jnp.dtype(dtype).name}", sec, first - sec, "all postures, one call"))

    # Pinocchio from Python, one call per posture (a subset of designs, scaled).
    models = [pinocchio_model(pin, l) for l in lengths]
    datas = [m.createData() for m in models]
    calls = min(args.calls, total)
    d_used = -(-calls // ns)
    work = [(d, k) for d in range(d_used) for k in range(ns)][:calls]
    ref = np.empty((calls, 3))
    for i, (d, k) in enumerate(work):  # warm-up and the reference torques
        ref[i] = pin.rnea(models[d], datas[d], q[d, k], qd[d, k], qdd[d, k])
    ours = tau64[tuple(np.array(work).T)]
    rel = np.max(np.abs(ours - ref)) / np.max(np.abs(ref))
    assert rel < 1e-9, f"jaxmorph and Pinocchio differ by {rel:.1e} (relative to the largest torque)"
    loop_best = np.inf
    for _ in range(max(1, args.repeats // 2)):
        t0 = time.perf_counter()
        for d, k in work:
            pin.rnea(models[d], datas[d], q[d, k], qd[d, k], qdd[d, k])
        loop_best = min(loop_best, time.perf_counter() - t0)
    per_call = loop_best / calls
    rows.append(("Pinocchio rnea, Python loop", per_call * total, float("nan"), f"{calls:,} calls timed, scaled"))

    # Pinocchio's C++ loop: rneaInParallel on one thread, one call per design.
    pools = [pin.ModelPool(m, 1) for m in models]
    qs, vs, as_ = (np.asfortranarray(np.swapaxes(x, 1, 2)) for x in (q, qd, qdd))  # (designs, 3, samples)
    out = np.empty((3, ns))
    pin.rneaInParallel(1, pools[0], qs[0], vs[0], as_[0], out)
    np.testing.assert_allclose(out.T, tau64[0], rtol=1e-9, atol=1e-9 * np.abs(tau64[0]).max())
    cpp_best = np.inf
    for _ in range(max(1, args.repeats // 2)):
        t0 = time.perf_counter()
        for d in range(nd):
            pin.rneaInParallel(1, pools[d], qs[d], vs[d], as_[d], out)
        cpp_best = min(cpp_best, time.perf_counter() - t0)
    rows.append(("Pinocchio rneaInParallel, 1 thread", cpp_best, float("nan"), "C++ loop per design, all postures"))

    # The overhead of a trivial call: rnea on a model with no joints (empty vectors).
    empty = pin.Model()
    edata = empty.createData()
    z = np.zeros(0)
    trivial = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(calls):
            pin.rnea(empty, edata, z, z, z)
        trivial = min(trivial, (time.perf_counter() - t0) / calls)

    print(f"torques equal Pinocchio's to {rel:.1e} (float64, relative to the largest torque); float32 to {err32:.1e}\n")
    print(f"{'implementation':<38} {'time [ms]':>10} {'compile [s]':>12} {'per posture [ns]':>17}  note")
    for name, sec, comp, note in rows:
        c = "-" if not np.isfinite(comp) else f"{comp:.2f}"
        print(f"{name:<38} {sec * 1e3:>10.2f} {c:>12} {sec / total * 1e9:>17.1f}  {note}")
    ours64 = rows[0][1]
    print(f"\nPinocchio Python loop / jaxmorph float64: {rows[2][1] / ours64:.1f}x")
    print(f"Pinocchio C++ loop (rneaInParallel) / jaxmorph float64: {cpp_best / ours64:.2f}x")
    print(f"Pinocchio Python loop / jaxmorph float32: {rows[2][1] / rows[1][1]:.1f}x")
    est = per_call - trivial
    print(
        f"Pinocchio per posture, estimated as (Python call {per_call * 1e9:.0f} ns) - (trivial call on a "
        f"joint-less model {trivial * 1e9:.0f} ns) = {est * 1e9:.0f} ns; rneaInParallel measures "
        f"{cpp_best / total * 1e9:.0f} ns"
    )


if __name__ == "__main__":
    main()

"""The joint-limited IK of jaxmorph.nlink_cell: the projected active-set step against plain clamping,
and the Robotics Toolbox's ``ik_LM`` with joint limits as the peer.

Run:  python benchmarks/nlink_ik_limits.py [--targets 400]

A 4-link arm (L = 0.30, 0.25, 0.20, 0.10 m) with limits on every joint; targets are the forward
kinematics of random postures drawn within the limits, so each is reachable within them. Each
target is solved alone from the default start (``IKConfig(segment=1)``: no warm start), in
float64, by the library's active-set step and by the same DLS with plain clamping (every joint
treated as free in the step, the posture clipped after it), for positions and for positions with the
tool angle (SE(2)). The toolbox solves each target with up to 100 random restarts. Printed: the
share of targets solved to the IK's tolerance, and whether every posture is within the limits.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxmorph import nlink_cell as nc  # noqa: E402
from jaxmorph.arms import IKConfig  # noqa: E402

LENGTHS = np.array([0.3, 0.25, 0.2, 0.1])
LIMITS = np.array([[-1.5, 1.5], [-2.0, 0.3], [-2.0, 2.0], [-1.0, 1.0]])


def solve(design, targets, cfg):
    f = jax.jit(jax.vmap(lambda t: nc.inverse_kinematics(design, t[None], LIMITS, config=cfg)))
    q, err = f(jnp.asarray(targets))
    return np.asarray(q[:, 0]), np.asarray(err[:, 0])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=400)
    args = ap.parse_args()
    n, m = len(LENGTHS), args.targets
    rng = np.random.default_rng(0)
    design = np.r_[LENGTHS, 0.0, 0.0, 0.0, np.zeros(n)]
    q_true = rng.uniform(LIMITS[:, 0], LIMITS[:, 1], (m, n))
    joints, phi = nc.forward_kinematics(design, q_true)
    tips, phi = np.asarray(joints[:, -1]), np.asarray(phi)
    cfg = IKConfig(segment=1)
    tol = cfg.tol * LENGTHS.sum()
    print(f"{m} targets posed within the limits of a {n}-link arm, each solved alone from the default start")
    for mode in ("active set", "clamping"):
        original = nc._Arm.step_dir
        if mode == "clamping":
            def clamped(self, q, target, gain):
                limited, self.limited = self.limited, np.zeros_like(self.limited)
                try:
                    return original(self, q, target, gain)
                finally:
                    self.limited = limited
            nc._Arm.step_dir = clamped
        try:
            for rows, what in ((2, "position"), (3, "position + tool angle")):
                targets = tips if rows == 2 else np.c_[tips, phi]
                q, err = solve(design, targets, cfg)
                inside = np.all((q >= LIMITS[:, 0]) & (q <= LIMITS[:, 1]))
                print(f"  {mode:10s} {what:22s} solved {np.mean(err <= tol):.1%}  all within the limits: {inside}")
        finally:
            nc._Arm.step_dir = original
    import roboticstoolbox as rtb

    ets = rtb.ETS(sum(([rtb.ET.Rz(qlim=LIMITS[i]), rtb.ET.tx(LENGTHS[i])] for i in range(n)), []))
    for rows, what in ((2, "position"), (3, "position + tool angle")):
        mask = np.array([1, 1, 0, 0, 0, 1.0 if rows == 3 else 0.0])
        t0, ok = time.perf_counter(), []
        for k in range(m):
            pose = np.eye(4)
            pose[:2, :2] = [[np.cos(phi[k]), -np.sin(phi[k])], [np.sin(phi[k]), np.cos(phi[k])]]
            pose[:2, 3] = tips[k]
            ok.append(bool(ets.ik_LM(pose, mask=mask, joint_limits=True, tol=1e-10, slimit=100).success))
        print(f"  {'toolbox':10s} {what:22s} solved {np.mean(ok):.1%}  ({time.perf_counter() - t0:.1f} s, "
              "up to 100 restarts each)")


if __name__ == "__main__":
    main()

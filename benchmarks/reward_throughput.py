"""Reward throughput: evaluations per second of r_hyb (N = 720) for jaxmorph and plain NumPy.

Run:  python benchmarks/reward_throughput.py [--repeats 5] [--tasks ellipse rectangle]
                                             [--runtime both|default|tuned]

jaxmorph is timed as ``jax.jit(jaxmorph.reward)`` on a batch of designs (compile time shown
separately); the peer is a straightforward vectorised NumPy implementation of the paper's formulas
written below (all 720 samples, float64 and float32, processed in row chunks so temporaries stay in
cache). Both compute the same numbers (checked before timing). Target on a 2-core CPU: at batch
1,024, jaxmorph >= 20x the faster NumPy variant.

Each table is one process, because JAX fixes its CPU thread layout when its backend starts:
``default`` is JAX's own (async dispatch, one intra-op thread per core), ``tuned`` is
``jaxmorph.configure_cpu(threads=1, async_dispatch=False)`` (see :mod:`jaxmorph.runtime`).
``--runtime both`` (the default) runs the two, one after the other, in child processes.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxmorph as jm
from _numpy_reward import numpy_r_hyb


def timeit(fn, repeats: int, min_time: float = 0.2) -> float:
    """Best-of-``repeats`` seconds per call, each repeat running for at least ``min_time``."""
    best = np.inf
    for _ in range(repeats):
        k, t0 = 0, time.perf_counter()
        while True:
            fn()
            k += 1
            dt = time.perf_counter() - t0
            if dt >= min_time:
                break
        best = min(best, dt / k)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 1024, 65536])
    ap.add_argument("--tasks", nargs="+", default=["ellipse", "rectangle"], choices=["ellipse", "rectangle"])
    ap.add_argument("--runtime", default="both", choices=["both", "default", "tuned"],
                    help="JAX's CPU thread layout (one process each; 'both' runs the two)")
    args = ap.parse_args()
    if args.runtime == "both":
        rest = [a for a in sys.argv[1:] if a not in ("--runtime", "both")]
        for runtime in ("default", "tuned"):
            subprocess.run([sys.executable, __file__, *rest, "--runtime", runtime], check=True)
            print()
        return
    if args.runtime == "tuned":
        jm.configure_cpu(threads=1, async_dispatch=False)
    info = jm.cpu_runtime_info()
    print(f"== runtime {args.runtime}: {info['threads']} intra-op thread(s), async dispatch "
          f"{'on' if info['async_dispatch'] else 'off'}"
          + (" (jaxmorph.configure_cpu(threads=1, async_dispatch=False))" if args.runtime == "tuned" else
             " (JAX's defaults)"))
    print(f"jax {jax.__version__}, device {jax.devices()[0].device_kind} ({jax.devices()[0].platform}), "
          f"numpy {np.__version__}, {os.cpu_count()} CPU cores, {platform.processor() or platform.machine()}")
    print(f"{'task':<10} {'batch':>7} {'compile s':>10} {'jaxmorph ev/s':>14} {'numpy64 ev/s':>13} "
          f"{'numpy32 ev/s':>13} {'ratio':>7}")
    rng = np.random.default_rng(0)
    for name in args.tasks:
        task = jm.problems.paper(name).task
        pts = np.asarray(task.sample(720), np.float64)
        with jax.enable_x64(True):
            band = tuple(float(x) for x in task.band())
        f = jax.jit(lambda d: jm.reward(d, task))
        for b in args.batches:
            d64 = np.c_[rng.uniform(0.05, 0.6, (b, 2)), rng.uniform(0, np.pi, (b, 1))]
            d32 = d64.astype(np.float32)
            dj = jnp.asarray(d32)
            t0 = time.perf_counter()
            f.lower(dj).compile()
            t_compile = time.perf_counter() - t0
            f(dj).block_until_ready()
            # Same numbers. A random design may put a sample within a few float32 ulps of an
            # annulus edge, where float32 and float64 legitimately disagree on reachability; allow
            # 0.1% of such designs and print how many there were.
            diff = np.abs(np.asarray(f(dj)) - numpy_r_hyb(d32.astype(np.float64), pts, band))
            n_off = int(np.sum(diff > 2e-5))
            assert n_off <= max(1, b // 1000), f"{n_off} of {b} designs disagree with NumPy"
            t_j = timeit(lambda: f(dj).block_until_ready(), args.repeats)
            t_64 = timeit(lambda: numpy_r_hyb(d64, pts, band), max(1, args.repeats // 2))
            t_32 = timeit(lambda: numpy_r_hyb(d32, pts.astype(np.float32), band), max(1, args.repeats // 2))
            ratio = min(t_64, t_32) / t_j
            print(f"{name:<10} {b:>7} {t_compile:>10.3f} {b / t_j:>14.3e} {b / t_64:>13.3e} "
                  f"{b / t_32:>13.3e} {ratio:>6.1f}x   ({n_off} edge-ulp disagreements)")
        # A design's reward depends on the batch it is evaluated in by float32 rounding only: XLA's
        # code for a batch (the dot's order of additions, vectorised loops; blocks above 2,048)
        # differs from its code for one design.
        alone = jax.jit(lambda d: jax.lax.map(lambda x: jm.reward(x, task), d))(dj)
        dev = np.abs(np.asarray(f(dj)) - np.asarray(alone))
        print(f"{name:<10} batch {b}: |reward in the batch - reward alone| at most {dev.max():.1e} "
              f"({int(np.sum(dev > 0))} of {b} designs differ at all)")


if __name__ == "__main__":
    main()

"""The paper protocol with JAX's persistent compilation cache, cold against warm.

Run:  python benchmarks/compile_cache.py [--agents sac ddpg ppo] [--seeds 5] [--episodes 5000]

Each agent's paper protocol (``jaxmorph.optimize(agent, paper ellipse, seeds=1..S)``) runs in a
fresh Python process twice, both with ``jax_compilation_cache_dir`` set to the same new, empty
directory: the first process compiles and writes the cache, the second reads it. Printed per agent:
the wall time of the ``optimize`` call in each process (tracing, compile or cache load, and the
run), the part of it that is not the run (the run itself timed by a second, cached call in the same
process), the BEST gap to the dense-grid optimum (so the two processes are seen to compute the same
thing), and the saving. A user who re-runs experiments gets the warm numbers after the first run.

To use the cache in your own scripts (before the first jit call)::

    jax.config.update("jax_compilation_cache_dir", "/path/to/cache")
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import _common

CHILD = r"""
import json, sys, time
import jax
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
import jaxmorph as jm
from jaxmorph import ground_truth
agent, seeds, episodes = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
problem = jm.problems.paper("ellipse")
with jax.enable_x64(True):
    optimum = float(ground_truth.optimum(problem).reward)
t0 = time.perf_counter()
res = jm.optimize(agent, problem, seeds=range(1, seeds + 1), budget=episodes)
jax.block_until_ready(res.best_reward)
total = time.perf_counter() - t0
t0 = time.perf_counter()  # the same call again: compiled, in memory
jax.block_until_ready(jm.optimize(agent, problem, seeds=range(1, seeds + 1), budget=episodes).best_reward)
run = time.perf_counter() - t0
gap = float(max(res.gap(optimum, "best")))
print(json.dumps({"total": total, "run": run, "gap": gap}))
"""


def child(cache: str, agent: str, seeds: int, episodes: int) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, cache, agent, str(seeds), str(episodes)], capture_output=True, text=True
    )
    if out.returncode:
        raise RuntimeError(f"the {agent} child process failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", nargs="+", default=["sac", "ddpg", "ppo"], choices=["sac", "ddpg", "ppo"])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=5000)
    args = ap.parse_args(argv)
    print(_common.header())
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"\n{args.seeds} seeds x {args.episodes} episodes per call, each agent's defaults; seconds")
    print(f"{'agent':<5} {'cold total':>10} {'cold not run':>12} {'warm total':>10} {'warm not run':>12} "
          f"{'saved':>6} {'BEST gap max cold / warm':>25}")
    for agent in args.agents:
        with tempfile.TemporaryDirectory(prefix="jaxmorph-xla-cache-") as cache:
            cold = child(cache, agent, args.seeds, args.episodes)
            n_files = sum(len(f) for _, _, f in os.walk(cache))
            warm = child(cache, agent, args.seeds, args.episodes)
        print(f"{agent:<5} {cold['total']:>10.2f} {cold['total'] - cold['run']:>12.2f} {warm['total']:>10.2f} "
              f"{warm['total'] - warm['run']:>12.2f} {cold['total'] - warm['total']:>6.2f} "
              f"{cold['gap']:>12.1e} / {warm['gap']:.1e}   ({n_files} cache files)", flush=True)
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()

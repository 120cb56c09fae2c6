"""The paper protocol with JAX's persistent compilation cache, cold against warm.

Run:  python benchmarks/compile_cache.py [--agents sac ddpg ppo] [--seeds 5] [--episodes 5000] [--sb3]

Each agent's paper protocol (``jaxmorph.optimize(agent, paper ellipse, seeds=1..S)``) runs in a
fresh Python process twice, both with ``jax_compilation_cache_dir`` set to the same new, empty
directory: the first process compiles and writes the cache, the second reads it. Printed per agent:
the wall time of the ``optimize`` call in each process (tracing, compile or cache load, and the
run), the part of it that is not the run (the run itself timed by a second, cached call in the same
process), the BEST gap to the dense-grid optimum (so the two processes are seen to compute the same
thing), the saving, and the wall time until a sampled design is within 1e-3 of the optimum (the
part outside the run plus the run's share up to the median seed's first hit), cold and warm. With
``--sb3`` (the ``peers`` extra), Stable-Baselines3 with its own defaults (one seed, at most 5,000
episodes) is trained to the same gap in the same run, and the speed-ups are printed. A user who
re-runs experiments gets the warm numbers after the first run.

To use the cache in your own scripts (before the first jit call)::

    jax.config.update("jax_compilation_cache_dir", "/path/to/cache")
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)  # cache every compile
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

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
hits = [int(h) for h in res.evals_to_gap(optimum, 1e-3)]
print(json.dumps({"total": total, "run": run, "gap": gap, "hits": hits, "evals": int(res.n_evals)}))
"""


def child(cache: str, agent: str, seeds: int, episodes: int) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, cache, agent, str(seeds), str(episodes)], capture_output=True, text=True
    )
    if out.returncode:
        raise RuntimeError(f"the {agent} child process failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def to_gap(r: dict) -> float:
    """Seconds until the median seed's first design within 1e-3: outside the run + the run's share."""
    hits = np.asarray(r["hits"], float)
    hits[hits < 0] = np.inf
    return (r["total"] - r["run"]) + r["run"] * float(np.median(hits)) / r["evals"]


def sb3_to_gap_s(agent: str) -> float:
    """Stable-Baselines3 with its own defaults, seed 1, to a 1e-3 gap (seconds; inf if never)."""
    import jax
    import torch

    import train_throughput as tt
    from jaxmorph import ground_truth, problems

    torch.set_num_threads(2)
    problem = problems.paper("ellipse")
    with jax.enable_x64(True):
        optimum = float(ground_truth.optimum(problem).reward)
    model = tt.sb3_defaults(agent, tt.make_env(problem, squash=False), seed=1)
    return tt.sb3_to_gap(model, optimum, 1e-3, 5000)[0]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", nargs="+", default=["sac", "ddpg", "ppo"], choices=["sac", "ddpg", "ppo"])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=5000)
    ap.add_argument("--sb3", action="store_true", help="also train SB3 (its defaults) to the same gap")
    args = ap.parse_args(argv)
    print(_common.header(["stable-baselines3", "torch"] if args.sb3 else []))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"\n{args.seeds} seed(s) x {args.episodes} episodes per call, each agent's defaults; seconds")
    print(f"{'agent':<5} {'cold total':>10} {'cold not run':>12} {'warm total':>10} {'warm not run':>12} "
          f"{'saved':>6} {'BEST gap max cold / warm':>25} {'to 1e-3 cold / warm':>20}"
          + (f" {'SB3 to 1e-3':>11} {'speed-up cold / warm':>21}" if args.sb3 else ""))
    for agent in args.agents:
        with tempfile.TemporaryDirectory(prefix="jaxmorph-xla-cache-") as cache:
            cold = child(cache, agent, args.seeds, args.episodes)
            n_files = sum(len(f) for _, _, f in os.walk(cache))
            warm = child(cache, agent, args.seeds, args.episodes)
        tc, tw = to_gap(cold), to_gap(warm)
        line = (f"{agent:<5} {cold['total']:>10.2f} {cold['total'] - cold['run']:>12.2f} {warm['total']:>10.2f} "
                f"{warm['total'] - warm['run']:>12.2f} {cold['total'] - warm['total']:>6.2f} "
                f"{cold['gap']:>12.1e} / {warm['gap']:.1e} {tc:>11.2f} / {tw:.2f}")
        if args.sb3:
            t_sb3 = sb3_to_gap_s(agent)
            line += f" {t_sb3:>11.2f} {t_sb3 / tc:>12.1f}x / {t_sb3 / tw:.1f}x"
        print(line + f"   ({n_files} cache files)", flush=True)
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()

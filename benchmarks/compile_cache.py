"""The paper protocol from a fresh process: cold, with JAX's compilation cache, with jaxmorph's cache.

Run:  python benchmarks/compile_cache.py [--agents sac ddpg ppo] [--seeds 5] [--episodes 5000] [--sb3]
      [--cpu-threads N]

Each agent's paper protocol (``jaxmorph.optimize(agent, paper ellipse, seeds=1..S)``) runs in four
fresh Python processes, in two pairs that each share a new, empty directory:

* **JAX cache**: ``jax_compilation_cache_dir`` set (every compile cached). The first process of the
  pair is the cold start (trace, lower, compile); the second skips the compile but still traces.
* **jaxmorph cache**: ``jaxmorph.enable_cache(dir)`` (JAX's compilation cache plus jaxmorph's
  program cache of ``jax.export``-ed programs). The first process also exports and saves the
  traced program; the second loads it, so it neither traces nor compiles.

Printed per agent and process: the wall time of the ``optimize`` call outside the run (tracing,
lowering, compile or cache loads; the run itself is timed by a second, in-memory call in the same
process; the Python imports of the methods are done before the clock starts), the BEST gap to the
dense-grid optimum (the four processes compute the same thing), and the wall time until a sampled
design is within 1e-3 of the optimum (the part outside the run plus the run's share up to the median
seed's first hit). With ``--sb3`` (the ``peers`` extra), Stable-Baselines3 with its own defaults
(one seed, at most 5,000 episodes) is trained to the same gap in the same run, and the speed-ups
are printed. A user who re-runs a script gets the warm numbers after the first run.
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
cache_dir, mode, agent, seeds, episodes, threads = sys.argv[1:7]
import jaxmorph as jm
if int(threads):
    jm.configure_cpu(threads=int(threads), async_dispatch=False)
if mode == "jax":
    jax.config.update("jax_compilation_cache_dir", cache_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
else:
    jm.enable_cache(cache_dir)
from jaxmorph import ground_truth
seeds, episodes = int(seeds), int(episodes)
jm.available()  # import the methods' modules (flax, optax) before the clock starts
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
print(json.dumps({"total": total, "run": run, "gap": gap, "hits": hits, "evals": int(res.n_evals),
                  "cache": jm.cache_info()}))
"""


def child(cache: str, mode: str, agent: str, seeds: int, episodes: int, threads: int) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, cache, mode, agent, str(seeds), str(episodes), str(threads)],
        capture_output=True, text=True,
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
    ap.add_argument("--cpu-threads", type=int, default=0,
                    help="jaxmorph.configure_cpu(threads=N, async_dispatch=False) in the children (0: JAX's defaults)")
    args = ap.parse_args(argv)
    print(_common.header(["stable-baselines3", "torch"] if args.sb3 else []))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    layout = f"configure_cpu(threads={args.cpu_threads})" if args.cpu_threads else "JAX's CPU defaults"
    print(f"\n{args.seeds} seed(s) x {args.episodes} episodes per call, each agent's defaults, {layout}; seconds")
    print("(not run: the first call's time outside the run; cold = first process, warm = second; "
          "to 1e-3: outside the run + the run's share to the median seed's first hit)")
    print(f"{'agent':<5} {'run':>5} {'not run: cold / JAX warm':>25} {'jaxmorph cold / warm':>21} "
          f"{'BEST gap max':>12} {'to 1e-3: cold / JAX warm / jaxmorph warm':>41}"
          + (f" {'SB3 to 1e-3':>11} {'speed-up (same three)':>24}" if args.sb3 else ""))
    for agent in args.agents:
        runs = {}
        for mode in ("jax", "jaxmorph"):
            with tempfile.TemporaryDirectory(prefix=f"jaxmorph-{mode}-cache-") as cache:
                runs[mode, "cold"] = child(cache, mode, agent, args.seeds, args.episodes, args.cpu_threads)
                runs[mode, "warm"] = child(cache, mode, agent, args.seeds, args.episodes, args.cpu_threads)
        nr = {k: r["total"] - r["run"] for k, r in runs.items()}
        run = float(np.median([r["run"] for r in runs.values()]))
        gaps = {r["gap"] for r in runs.values()}
        if runs["jaxmorph", "warm"]["cache"]["hits"] != 1:  # the warm process must have loaded the program
            raise RuntimeError(f"the warm {agent} process did not load its program: {runs['jaxmorph', 'warm']['cache']}")
        t = [to_gap(runs["jax", "cold"]), to_gap(runs["jax", "warm"]), to_gap(runs["jaxmorph", "warm"])]
        line = (f"{agent:<5} {run:>5.2f} {nr['jax', 'cold']:>12.2f} / {nr['jax', 'warm']:<10.2f} "
                f"{nr['jaxmorph', 'cold']:>10.2f} / {nr['jaxmorph', 'warm']:<8.2f} "
                f"{max(gaps):>12.1e} {' / '.join(f'{x:.2f}' for x in t):>41}")
        if len(gaps) > 1:
            line += f"  (gaps differ between processes: {sorted(gaps)})"
        if args.sb3:
            t_sb3 = sb3_to_gap_s(agent)
            line += f" {t_sb3:>11.2f} {' / '.join(f'{t_sb3 / x:.1f}x' for x in t):>24}"
        print(line, flush=True)
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()

"""Cold and warm processes with JAX's persistent compilation cache (``jaxmorph.enable_cache``).

Run:  python benchmarks/compile_cache.py [--methods cmaes sac ddpg ppo] [--seeds 5] [--episodes 5000]
      [--repeats 2] [--cpu-threads N]

For each method, ``jaxmorph.optimize(method, paper ellipse, seeds=1..S, budget=episodes)`` runs in
fresh Python processes that share one new, empty cache directory: the first process is the cold
start (trace, lower, compile, and write the programs and executables), each later one is warm (load
the stored program and its executable instead of tracing and compiling). ``--repeats`` pairs are run (each with its own
empty directory) and the minimum of each column is printed.

Printed per method, in seconds: ``process`` is the whole child process from start to exit (the
interpreter, ``import jaxmorph``, the call, exit), ``call`` the first ``optimize`` call (what the
cache acts on), ``run`` the same call again in the same process (compiled, in memory; the minimum
over all processes), so ``call - run`` is the part outside the run: tracing, lowering and compiling (cold) or loading
(warm). The warm child must report as many cache hits as the cold one wrote entries and write
none (through ``jax.monitoring``), and both must return the same bits, or the script stops.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import _common

CHILD = r"""
import json, sys, time
import jax
cache_dir, method, seeds, episodes, threads = sys.argv[1:6]
import jaxmorph as jm
if int(threads):
    jm.configure_cpu(threads=int(threads), async_dispatch=False)
events = {"hits": 0, "writes": 0}
def listen(name, **kw):
    if name == "/jax/compilation_cache/cache_hits":
        events["hits"] += 1
    elif name == "/jax/compilation_cache/cache_misses":  # recorded as an entry is written
        events["writes"] += 1
jax.monitoring.register_event_listener(listen)
jm.enable_cache(cache_dir)
problem = jm.problems.paper("ellipse")
seeds, episodes = range(1, int(seeds) + 1), int(episodes)
t0 = time.perf_counter()
res = jm.optimize(method, problem, seeds=seeds, budget=episodes)
jax.block_until_ready(res.best_reward)
call = time.perf_counter() - t0
t0 = time.perf_counter()
jax.block_until_ready(jm.optimize(method, problem, seeds=seeds, budget=episodes).best_reward)
run = time.perf_counter() - t0
print(json.dumps({"call": call, "run": run, "events": events, "info": jm.cache_info(),
                  "best": res.best_reward.tobytes().hex()}))
"""


def child(cache: str, method: str, seeds: int, episodes: int, threads: int) -> dict:
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", CHILD, cache, method, str(seeds), str(episodes), str(threads)],
        capture_output=True, text=True,
    )
    wall = time.perf_counter() - t0
    if out.returncode:
        raise RuntimeError(f"the {method} child process failed:\n{out.stderr[-3000:]}")
    r = json.loads(out.stdout.strip().splitlines()[-1])
    r["process"] = wall
    return r


def pair(method: str, seeds: int, episodes: int, threads: int) -> tuple[dict, dict]:
    with tempfile.TemporaryDirectory(prefix="jaxmorph-cache-") as cache:
        cold = child(cache, method, seeds, episodes, threads)
        warm = child(cache, method, seeds, episodes, threads)
    if warm["best"] != cold["best"]:
        raise RuntimeError(f"{method}: the warm process returned other rewards than the cold one")
    if cold["events"]["hits"] or warm["events"] != {"hits": cold["events"]["writes"], "writes": 0}:
        raise RuntimeError(f"{method}: the warm process did not load every program: cold {cold['events']}, "
                           f"warm {warm['events']}")
    return cold, warm


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", nargs="+", default=["cmaes", "sac", "ddpg", "ppo"])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=2, help="cold/warm pairs per method (minimum printed)")
    ap.add_argument("--cpu-threads", type=int, default=0,
                    help="jaxmorph.configure_cpu(threads=N, async_dispatch=False) in the children (0: JAX's defaults)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    print(_common.header())
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    layout = f"configure_cpu(threads={args.cpu_threads})" if args.cpu_threads else "JAX's CPU defaults"
    print(f"\n{args.seeds} seed(s) x {args.episodes} evaluations per call, each method's defaults, {layout}; "
          f"seconds, minimum over {args.repeats} cold/warm pair(s)")
    print(f"{'method':<7} {'run':>6} {'call cold':>10} {'call warm':>10} {'outside run cold/warm':>22} "
          f"{'process cold':>13} {'process warm':>13} {'entries':>8} {'MiB':>6}")
    for method in args.methods:
        pairs = [pair(method, args.seeds, args.episodes, args.cpu_threads) for _ in range(args.repeats)]
        best = {k: {which: min(p[i][k] for p in pairs) for i, which in enumerate(("cold", "warm"))}
                for k in ("call", "run", "process")}
        run = min(best["run"].values())
        outside = {w: best["call"][w] - run for w in ("cold", "warm")}
        info = pairs[0][0]["info"]
        print(f"{method:<7} {run:>6.2f} {best['call']['cold']:>10.2f} {best['call']['warm']:>10.2f} "
              f"{outside['cold']:>10.2f} / {outside['warm']:<9.2f} {best['process']['cold']:>13.2f} "
              f"{best['process']['warm']:>13.2f} {info['entries']:>8} {info['bytes'] / 2**20:>6.2f}", flush=True)
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()

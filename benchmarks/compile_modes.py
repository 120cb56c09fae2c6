"""XLA's two CPU code emitters on every method's program: compile time, run time and the bits.

Run:  python benchmarks/compile_modes.py [--methods random grid cmaes ...] [--seeds 8] [--repeats 3]
                                         [--episodes 5000]

jaxmorph compiles its search programs with XLA's older CPU emitters (``compile_for="latency"``,
:mod:`jaxmorph.runtime`) and the RL agents' training with XLA's defaults
(``compile_for="throughput"``). For each method this script builds its program both ways, in one
process (no persistent cache, so each compiles afresh): the paper's ellipse, seeds 1..S, the
method's default budget (``--episodes`` for the RL agents). Printed per mode, in seconds: the XLA
compile of the seeds' run (``jit(...).lower(...).compile()``, after tracing and lowering, which do
not depend on the mode), and the best of ``--repeats`` runs of the compiled program (seeds S+1..2S,
... so that nothing is cached). Then whether the two modes return the same bits for seeds 1..S
(rewards, BEST and GREEDY actions) and, where they do not, the largest difference of any
evaluation's reward and of the final BEST reward, and the first evaluation at which a seed's run
differs.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import numpy as np

import _common


def _run_once(compiled, problem, keys):
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(problem, keys))
    return time.perf_counter() - t0, out


def measure(name: str, seeds: int, repeats: int, episodes: int) -> dict:
    import jaxmorph as jm
    from jaxmorph import runtime
    from jaxmorph.methods import core, registry

    problem = jm.problems.paper("ellipse")
    base = registry.get_method(name)
    budget = episodes if name in ("sac", "ddpg", "ppo") else None
    n_steps = core.n_steps_for_budget(base, budget, n_seeds=seeds)
    out = {}
    for mode in runtime.COMPILE_FOR:
        m = base._replace(compile_for=mode)
        jitted = core._solve_jit_for(m)
        keys = core.keys_from_seeds(range(1, seeds + 1))
        lowered = jitted.lower(m, n_steps, problem, keys)
        t0 = time.perf_counter()
        compiled = lowered.compile()
        compile_s = time.perf_counter() - t0
        _, first = _run_once(compiled, problem, keys)
        runs = [_run_once(compiled, problem, core.keys_from_seeds(range(1 + r * seeds, 1 + (r + 1) * seeds)))[0]
                for r in range(1, repeats + 1)]
        out[mode] = {"compile": compile_s, "run": min(runs), "result": jax.tree_util.tree_map(np.asarray, first)}
    return out


def compare(a: dict, b: dict) -> str:
    fields = ("rewards", "best_action", "greedy_action")
    if all(f not in a or np.array_equal(a[f], b[f]) for f in fields):
        return "identical"
    ra, rb = a["rewards"], b["rewards"]
    diff = np.abs(ra - rb)
    first = [int(np.argmax(row > 0)) for row in diff if (row > 0).any()]
    best = np.abs(np.max(ra, axis=-1) - np.max(rb, axis=-1)).max()
    return (f"differ: max |reward| diff {diff.max():.1e} ({int((diff > 0).sum())} of {diff.size} evaluations), "
            f"BEST reward diff {best:.1e}, first differing evaluation {min(first) + 1}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", nargs="+", default=["random", "grid", "cmaes", "pso", "gradient", "bo",
                                                      "ppo", "ddpg", "sac"])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=5000, help="budget of the RL agents")
    args = ap.parse_args()
    from jaxmorph import runtime
    from jaxmorph.methods import registry

    print(_common.header())
    if "xla_cpu_use_fusion_emitters" in os.environ.get("XLA_FLAGS", ""):
        print("note: XLA_FLAGS sets xla_cpu_use_fusion_emitters, so the throughput mode is not XLA's default here")
    print(f"the paper's ellipse, {args.seeds} seeds per call; latency = {dict(runtime.LATENCY_OPTIONS)}, "
          "throughput = XLA's defaults")
    print(f"{'method':<10}{'compile_for':>12}  {'latency: compile':>16} {'run':>7}   {'throughput: compile':>19} "
          f"{'run':>7}   {'compile ratio':>13} {'run ratio':>9}   bits")
    for name in args.methods:
        r = measure(name, args.seeds, args.repeats, args.episodes)
        default = registry.get_method(name).compile_for
        lat, thr = r["latency"], r["throughput"]
        print(f"{name:<10}{default:>12}  {lat['compile']:16.2f} {lat['run']:7.3f}   {thr['compile']:19.2f} "
              f"{thr['run']:7.3f}   {lat['compile'] / thr['compile']:13.2f} {lat['run'] / thr['run']:9.2f}   "
              f"{compare(lat['result'], thr['result'])}", flush=True)
    print("ratios: latency / throughput (below 1: the older emitters are quicker)")


if __name__ == "__main__":
    main()

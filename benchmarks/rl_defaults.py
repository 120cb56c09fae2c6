"""The RL agents' final policies: GREEDY's gap to the optimum with the defaults and with the paper's settings.

Run:  python benchmarks/rl_defaults.py [--agents sac ddpg ppo] [--problems ellipse rectangle]
                                       [--seeds 10] [--ablation]

For each agent and each of the paper's problems, ``jm.optimize(agent, problem, seeds=0..S-1)`` at
the default budget (5,000 episodes) with the defaults and with ``preset="paper"`` (the paper's Table
5, what ``jaxmorph reproduce`` runs). Each seed's GREEDY action (the final policy's design) and BEST
action (the best design sampled) are re-scored in float64 against the problem's dense-grid optimum
(:func:`jaxmorph.ground_truth.optimum`). Printed per row: GREEDY's largest and median gap, how many
seeds are within 1e-4, BEST's largest gap and the wall time of the call (compile included). A gap
slightly below 0 is a rounding-level win over the grid's optimum.

``--ablation`` adds, for SAC and DDPG, the defaults with one choice at a time put back to the
paper's: raw rewards (``standardize_rewards=False``), GREEDY from the last parameters
(``greedy_average=0``), the paper's replay (``buffer_size=100_000``) and the paper's exploration
(DDPG: ``noise_std=0.1``) and, for SAC, the paper's learning rate (``lr=3e-4``).
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import _common

ABLATIONS = {
    "sac": [
        ("raw rewards", dict(standardize_rewards=False)),
        ("GREEDY from the last parameters", dict(greedy_average=0)),
        ("replay 1e5", dict(buffer_size=100_000)),
        ("lr 3e-4", dict(lr=3e-4)),
    ],
    "ddpg": [
        ("raw rewards", dict(standardize_rewards=False)),
        ("GREEDY from the last parameters", dict(greedy_average=0)),
        ("replay 1e5", dict(buffer_size=100_000)),
        ("noise 0.1", dict(noise_std=0.1)),
    ],
    "ppo": [],
}


def gaps(problem, res) -> tuple[np.ndarray, np.ndarray]:
    """Float64 gaps of each seed's GREEDY and BEST actions to the dense-grid optimum."""
    from jaxmorph import ground_truth

    opt = ground_truth.optimum(problem, x64=True).reward
    actions = np.concatenate([np.asarray(res.greedy_action), np.asarray(res.best_action)])
    g = opt - np.asarray(ground_truth.score(problem, actions))
    n = len(g) // 2
    return g[:n], g[n:]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", nargs="+", default=["sac", "ddpg", "ppo"])
    ap.add_argument("--problems", nargs="+", default=["ellipse", "rectangle"])
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..S-1")
    ap.add_argument("--ablation", action="store_true", help="one default at a time back to the paper's")
    args = ap.parse_args(argv)

    import jaxmorph as jm

    print(_common.header())
    print(f"seeds 0-{args.seeds - 1}, default budget (5,000 episodes); gaps re-scored in float64\n")
    print("| agent | settings | problem | GREEDY gap max | median | seeds <= 1e-4 | BEST gap max | wall [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for agent in args.agents:
        rows = [("defaults", {}), ("paper (preset)", {"preset": "paper"})]
        if args.ablation:
            rows += [(f"defaults, {label}", kw) for label, kw in ABLATIONS[agent]]
        for label, kw in rows:
            for name in args.problems:
                problem = jm.problems.paper(name)
                t0 = time.perf_counter()
                res = jax.block_until_ready(jm.optimize(agent, problem, seeds=tuple(range(args.seeds)), **kw))
                wall = time.perf_counter() - t0
                greedy, best = gaps(problem, res)
                print(f"| {agent} | {label} | {name} | {_common.fmt_gap(greedy.max())} | "
                      f"{_common.fmt_gap(np.median(greedy))} | {int(np.sum(greedy <= 1e-4))}/{args.seeds} | "
                      f"{_common.fmt_gap(best.max())} | {wall:.1f} |", flush=True)


if __name__ == "__main__":
    main()

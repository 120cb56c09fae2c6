"""Brax's own PPO and SAC trainers on ``jaxmorph.envs.MorphologyEnv`` vs jaxmorph's agents.

Run:  python benchmarks/brax_compare.py [--seeds 1 2 3 4 5] [--episodes 5000] [--agents ppo sac]
      [--sac-reward-scaling 1.0]

Both sides train on the paper's ellipse (a = 0.40, b = 0.25, the tanh box, r_hyb, N = 720) for
about the paper's 5,000 one-step episodes per seed; every design is rewarded by the same
``problem(action)`` (float32) and its gap is taken to the float64 ground truth
``jaxmorph.ground_truth.optimum(problem, x64=True)``.

* **ours**: ``jm.optimize("ppo" | "sac", problem, seeds=..., budget=episodes, preset="paper")``
  (the paper's Table 5, whose knobs brax has too; all seeds in one jit call). Timed twice: the
  first call compiles and runs, a second call with other seeds (same shapes, cached) is the run
  alone; the designs reported are the first call's.
  GREEDY is the policy's deterministic output at the end, BEST the best design sampled in training.
* **brax**: ``brax.training.agents.ppo.train`` / ``sac.train`` called unchanged on
  ``MorphologyEnv(problem)``, one call per seed (brax trains one seed per call and compiles on each
  call). The design is the trained policy's mode (``jaxmorph.envs.policy_design``): GREEDY; brax
  keeps no BEST. Settings matched to ours where both have the knob, brax's defaults elsewhere:

  - PPO: 4,992 episodes, as ours (3 epochs x 13 iterations x 128; ours 39 rollouts of 128),
    ``num_envs=128``, ``unroll_length=1``, ``batch_size=128``, ``num_minibatches=1``,
    ``num_updates_per_batch=20`` (ours: 20 epochs of one 128-row minibatch), learning rate 3e-4,
    clip 0.2, observation normalisation on, (64, 64) tanh policy and value networks; brax's
    defaults for the rest (tanh-normal policy with initial std 1, entropy cost 1e-4, advantage
    normalisation).
  - SAC: 5,000 episodes, as ours (256 prefill + 2 epochs x 2,372 steps), ``num_envs=1`` and
    ``grad_updates_per_step=1`` (one episode and one update per step, as ours), batch 256,
    ``min_replay_size=256`` (ours: learning_starts 256), learning rate 3e-4, (64, 64) relu
    networks, tau 0.005; brax always tunes alpha (from alpha = 1), where ours keeps the paper's
    fixed alpha = 0.2; ``--sac-reward-scaling`` (brax's ``reward_scaling``, default 1) rescales the
    reward against that entropy bonus.

  Brax's wall time per seed is split with its own epoch timer (``training/walltime``): with
  ``num_evals = epochs + 1`` it trains in equal epochs (3 for PPO, 2 for SAC), the first of which
  includes the compile; the run alone is estimated as the number of epochs times the mean of the
  later epochs, and compile as the first epoch minus that mean. Wall time is the whole ``train``
  call plus reading the design; "other" is the rest of it (brax's initialisation, its evaluations
  of 128 episodes and their compiles, SAC's replay prefill).

Discounting is irrelevant on both sides: every episode is terminal after one step (done = 1), so
every bootstrap is multiplied by zero.
"""

from __future__ import annotations

import argparse
import datetime
import functools
import os
import subprocess
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jaxmorph as jm  # noqa: E402
from jaxmorph import envs  # noqa: E402  (imports brax)
from jaxmorph.ground_truth import optimum  # noqa: E402
from jaxmorph.methods.core import canonicalize  # noqa: E402

from _common import header, version  # noqa: E402

from brax.training.agents.ppo import networks as ppo_networks  # noqa: E402
from brax.training.agents.ppo import train as brax_ppo  # noqa: E402
from brax.training.agents.sac import networks as sac_networks  # noqa: E402
from brax.training.agents.sac import train as brax_sac  # noqa: E402
import flax.linen as nn  # noqa: E402


#: Training epochs of brax's trainers (``num_evals - 1``): the first includes the compile, the
#: later ones time the run alone.
PPO_EPOCHS, SAC_EPOCHS = 3, 2


def brax_ppo_kwargs(episodes: int) -> dict:
    per_iter = 128  # batch_size * num_minibatches * unroll_length: episodes per brax PPO iteration
    iters_per_epoch = max(1, round(episodes / (PPO_EPOCHS * per_iter)))  # 5,000 -> 13: 4,992 = ours
    return dict(
        num_timesteps=PPO_EPOCHS * iters_per_epoch * per_iter, episode_length=1, num_envs=128,
        unroll_length=1, batch_size=128, num_minibatches=1, num_updates_per_batch=20,
        learning_rate=3e-4, clipping_epsilon=0.2, normalize_observations=True,
        num_evals=PPO_EPOCHS + 1, num_eval_envs=128, deterministic_eval=True,
        network_factory=functools.partial(
            ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=(64, 64),
            value_hidden_layer_sizes=(64, 64), activation=nn.tanh,
        ),
    )


def brax_sac_kwargs(episodes: int, reward_scaling: float) -> dict:
    prefill = 256  # min_replay_size with num_envs = 1: brax's prefill episodes count in num_timesteps
    per_epoch = -(-(episodes - prefill) // SAC_EPOCHS)
    return dict(
        num_timesteps=prefill + SAC_EPOCHS * per_epoch, episode_length=1, num_envs=1,
        grad_updates_per_step=1, batch_size=256, min_replay_size=prefill, learning_rate=3e-4,
        reward_scaling=reward_scaling, num_evals=SAC_EPOCHS + 1, num_eval_envs=128,
        deterministic_eval=True,
        network_factory=functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=(64, 64)),
    )


def run_brax(agent: str, problem, seeds, episodes: int, reward_scaling: float):
    env = envs.MorphologyEnv(problem)
    train, kw = (brax_ppo.train, brax_ppo_kwargs(episodes)) if agent == "ppo" else (
        brax_sac.train, brax_sac_kwargs(episodes, reward_scaling))
    designs, rewards, walls, compiles, runs = [], [], [], [], []
    for seed in seeds:
        log = []
        t0 = time.perf_counter()
        with envs.brax_compat():  # brax's trainers call jax.device_put_replicated (gone in JAX 0.10)
            make_policy, params, _ = train(
                env, seed=int(seed), progress_fn=lambda step, m: log.append((step, m.get("training/walltime"))), **kw
            )
        out = envs.policy_design(make_policy, params, env)
        jax.block_until_ready(out)
        walls.append(time.perf_counter() - t0)
        wt = np.array([w for _, w in log if w is not None])  # cumulative time after each epoch
        epochs = np.diff(wt, prepend=0.0)
        later = float(np.mean(epochs[1:]))  # compiled epochs
        compiles.append(epochs[0] - later)
        runs.append(later * len(epochs))
        designs.append(np.asarray(canonicalize(out.design)))
        rewards.append(float(out.reward))
    return dict(designs=np.array(designs), greedy=np.array(rewards), best=None, wall=np.array(walls),
                compile=np.array(compiles), run=np.array(runs), episodes=kw["num_timesteps"])


def run_ours(agent: str, problem, seeds, episodes: int):
    t0 = time.perf_counter()
    res = jax.block_until_ready(jm.optimize(agent, problem, seeds=tuple(seeds), budget=episodes, preset="paper"))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(jm.optimize(agent, problem, seeds=tuple(int(s) + 1000 for s in seeds), budget=episodes,
                                      preset="paper"))
    run = time.perf_counter() - t0
    return dict(designs=res.canonical_designs("greedy"), greedy=np.asarray(res.greedy_reward),
                best=np.asarray(res.best_reward), wall=np.array([first]), compile=np.array([first - run]),
                run=np.array([run]), episodes=res.n_evals)


def fmt_range(x):
    x = np.asarray(x)
    return f"{np.median(x):.1e} [{x.min():.1e}, {x.max():.1e}]"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--episodes", type=int, default=5000)
    ap.add_argument("--agents", nargs="+", default=["ppo", "sac"], choices=["ppo", "sac"])
    ap.add_argument("--sac-reward-scaling", type=float, default=1.0)
    args = ap.parse_args(argv)

    problem = jm.problems.paper("ellipse")
    gt = optimum(problem, x64=True)
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(header())
    print(f"brax {version('brax') or '-'}; {datetime.date.today().isoformat()}; uptime: {load}")
    print(f"ground truth (float64): L1 = {gt.design[0]:.5f}, L2 = {gt.design[1]:.5f}, r_hyb = {gt.reward:.6f}")
    print(f"seeds {args.seeds}; ~{args.episodes} episodes per seed")
    print()
    cols = "agent | impl | episodes/seed | GREEDY design L1, L2 (median) | GREEDY gap median [min, max] | " \
           "BEST gap median [min, max] | wall (all seeds) | compile | run | other (brax: init, evals)"
    print("| " + cols + " |")
    print("|" + "---|" * len(cols.split("|")))
    for agent in args.agents:
        for impl in ("ours", "brax"):
            if impl == "ours":
                r = run_ours(agent, problem, args.seeds, args.episodes)
                timing = f"{r['wall'][0]:.1f} s (1 call) | {r['compile'][0]:.1f} s | {r['run'][0]:.2f} s | -"
            else:
                r = run_brax(agent, problem, args.seeds, args.episodes, args.sac_reward_scaling)
                other = r["wall"] - r["compile"] - r["run"]
                timing = (f"{r['wall'].sum():.1f} s ({len(args.seeds)} calls, {np.median(r['wall']):.1f} s each) | "
                          f"{np.median(r['compile']):.1f} s each | {np.median(r['run']):.2f} s each | "
                          f"{np.median(other):.1f} s each")
            d = np.median(r["designs"], axis=0)
            gap = float(gt.reward) - r["greedy"]
            best = "-" if r["best"] is None else fmt_range(float(gt.reward) - r["best"])
            label = agent.upper() + (f" (reward_scaling {args.sac_reward_scaling:g})" if impl == "brax" and agent == "sac" else "")
            print(f"| {label} | {impl} | {r['episodes']} | {d[0]:.4f}, {d[1]:.4f} | {fmt_range(gap)} | {best} | {timing} |",
                  flush=True)
            for i, s in enumerate(args.seeds):
                print(f"    seed {s}: design ({r['designs'][i][0]:.4f}, {r['designs'][i][1]:.4f}), "
                      f"GREEDY reward {r['greedy'][i]:.6f}, gap {float(gt.reward) - r['greedy'][i]:.2e}",
                      file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()

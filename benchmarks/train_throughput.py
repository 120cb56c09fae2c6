"""Training throughput of the RL agents: jaxmorph (all seeds in one jit call) against Stable-Baselines3.

Run:  python benchmarks/train_throughput.py [--agents sac ddpg ppo] [--episodes 768]
      [--seeds 1 5 32 128] [--seeds-large 1 5 32] [--no-sb3] [--no-protocol] [--quick]
      [--cpu-devices N] [--cpu-threads N]

Four parts, all in one run, on the paper's ellipse (a = 0.40, b = 0.25, r_hyb, N = 720), every
jaxmorph agent with the paper's settings (``preset="paper"``: Table 5, the settings SB3 can run
too; the defaults' final policies: ``benchmarks/rl_defaults.py``):

1. **Machine limit.** A 2048 x 2048 float32 matmul (``jax.jit(a @ b)``): the GFLOP/s this CPU
   reaches on the densest work there is.
2. **Throughput.** Seed-episodes per second of a training run of ``--episodes`` episodes (the
   first ``learning_starts`` = 256 of SAC/DDPG are uniformly random, as in SB3) for 1, 5, 32, 128
   seeds with (64, 64) networks and ``--seeds-large`` seeds with (256, 256) networks; compile time
   separate (``jit(...).lower(...).compile()``), each run timed with other keys by
   :func:`best_of` (the fastest of 2 to 5 runs: more while they take under 15 s in all).
   The per-seed cost relative to one seed shows how well the seed axis vectorises. Achieved
   GFLOP/s = FLOPs of all updates (counted from the layer sizes, see :func:`update_flops`, and
   cross-checked against XLA's own count of one compiled update) / run time, and its fraction of
   the matmul's. **Stable-Baselines3** (``peers`` extra; torch CPU, ``torch.set_num_threads(2)``,
   one seed; fresh models timed by the same :func:`best_of` as ours) runs the same number of
   episodes of the identical one-step environment (the same jaxmorph reward, observation = the
   task context) with identical hyperparameters and network sizes (:func:`sb3_same_as_ours`), and
   the ratio of seed-episodes per second is printed (ours at 5 seeds / SB3 at 1 seed, and ours at
   1 seed / SB3).
3. **The paper protocol** (Table 5: 5 seeds x 5,000 episodes, ``preset="paper"``): wall
   time (compile + run), BEST and GREEDY gaps to the dense-grid optimum, and the wall time until
   the best design sampled is within 1e-3 of the optimum (median seed; every seed).
4. **SB3 with its own defaults** (``SAC()``, ``DDPG()``, ``PPO()`` with no arguments, one seed
   each, at most 5,000 episodes) to the same gap, for the speed-up at equal quality.

``--cpu-devices N`` runs ours on N XLA CPU devices (``devices="all"``: the seed axis sharded with
``shard_map``); by default one device. ``--cpu-threads N`` sizes XLA's intra-op thread pool
(``jaxmorph.configure_cpu(threads=N)``; SB3's torch threads are unchanged); the matmul of part 1 then
runs on those threads too. Versions, device, thread count and load average are printed.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from typing import Callable


def _early_cpu_devices(argv) -> None:
    # XLA_FLAGS must be set before jax is imported.
    if "--cpu-devices" in argv:
        n = argv[argv.index("--cpu-devices") + 1]
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={int(n)}"
        )


if __name__ == "__main__":
    _early_cpu_devices(sys.argv)

import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common  # noqa: E402

import jaxmorph as jm  # noqa: E402
from jaxmorph.ground_truth import optimum  # noqa: E402
from jaxmorph.methods import core, registry  # noqa: E402

GAP_TOL = 1e-3


# --------------------------------------------------------------------------------------------
# FLOPs counted from the layer sizes.
# --------------------------------------------------------------------------------------------


def dense_flops(batch: int, sizes) -> int:
    """Forward FLOPs of an MLP with layer sizes ``sizes`` (in, hidden..., out): 2 per multiply-add."""
    return 2 * batch * sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))


def update_flops(agent: str, config, obs_dim: int, act_dim: int) -> int:
    """Matmul FLOPs of one gradient update (SAC/DDPG) or of one PPO rollout's updates.

    Backpropagation through a layer costs two matmuls of its forward size (gradients of the inputs
    and of the weights), so forward + backward = 3 x forward; backpropagating only to the inputs
    (the actor's loss through the frozen critic) = 2 x forward. Bias adds and activations are not
    counted (they are O(width), not O(width^2)).

    * SAC: twin critics (obs + act -> widths -> 1) trained: 2 x 3 F_c; the actor (obs -> widths ->
      2 act: mean and log-std) trained: 3 F_a, through both critics to their action input: 2 x 2 F_c.
    * DDPG: one critic trained: 3 F_c; the actor (obs -> widths -> act): 3 F_a plus 2 F_c.
    * With ``dedupe_obs`` (the default) on a single task (every problem here), every row of the
      minibatch holds the same context: the actor runs on one row (SAC's actor costs 3 F_a at batch
      1; DDPG's whole actor loss, actor and critic, runs at batch 1), and the critics' first layer
      meets the observation on one row (its observation columns cost one row, its action columns
      every row). ``dedupe_obs=False`` counts every row, as Stable-Baselines3 computes them (the
      equal-work rows).
    * PPO, per rollout: old log-probs and values of the rollout (F_a + F_v at batch ``rollout``),
      then ``epochs x rollout / minibatch`` steps of 3 (F_a + F_v) at batch ``minibatch``.
    """
    w = tuple(config.widths)
    if agent in ("sac", "ddpg"):
        b = config.batch_size
        b_pi = 1 if config.dedupe_obs else b  # rows the actor (loss) and the observation run on

        def fc(n):  # a critic's forward at n action rows, its observation columns on min(n, b_pi)
            return dense_flops(n, (obs_dim + act_dim,) + w + (1,)) - 2 * (n - min(n, b_pi)) * obs_dim * w[0]
    if agent == "sac":
        fa = dense_flops(b_pi, (obs_dim,) + w + (2 * act_dim,))
        return 10 * fc(b) + 3 * fa
    if agent == "ddpg":
        fa = dense_flops(b_pi, (obs_dim,) + w + (act_dim,))
        return 3 * fc(b) + 2 * fc(b_pi) + 3 * fa
    if agent == "ppo":
        mb, ro = config.minibatch_size, config.rollout
        fa = lambda b: dense_flops(b, (obs_dim,) + w + (act_dim,))  # noqa: E731
        fv = lambda b: dense_flops(b, (obs_dim,) + w + (1,))  # noqa: E731
        return fa(ro) + fv(ro) + config.epochs * (ro // mb) * 3 * (fa(mb) + fv(mb))
    raise ValueError(f"agent must be 'sac', 'ddpg' or 'ppo', got {agent!r}")


def n_updates(agent: str, config, episodes: int) -> int:
    """Updates (SAC/DDPG) or rollouts (PPO) in a run of ``episodes`` episodes."""
    if agent == "ppo":
        return episodes // config.rollout
    learning = max(0, episodes - config.learning_starts)
    return learning // config.episodes_per_step * config.updates_per_step


def xla_step_flops(method, problem) -> float:
    """XLA's FLOP count of one compiled ``step`` (one update, or one PPO rollout and its epochs)."""
    key = jax.random.PRNGKey(0)
    state, _ = method.init(key, problem)
    if hasattr(state, "episodes"):  # count the learning branch, not the warm-up one
        state = state.replace(episodes=jnp.asarray(10**6, jnp.asarray(state.episodes).dtype))
    compiled = jax.jit(method.step).lower(state, key, problem).compile()
    ca = compiled.cost_analysis()
    if isinstance(ca, (list, tuple)):
        ca = ca[0]
    return float(ca.get("flops", float("nan")))


# --------------------------------------------------------------------------------------------
# Ours.
# --------------------------------------------------------------------------------------------


def compile_ours(method, problem, n_seeds: int, episodes: int, devices, base: int = 0):
    """``(compile_s, run)``: ``run(r)`` trains seeds ``base + 1000 r + (0 .. n_seeds - 1)``,
    ``run(r, seeds)`` the given ones."""
    n_steps = core.n_steps_for_budget(method, episodes)

    def keys_for(r, seeds):
        return core.keys_from_seeds(np.arange(n_seeds) + base + 1000 * r if seeds is None else seeds)

    if devices is not None:
        devs = core.resolve_devices(devices)

        def run(r, seeds=None):
            return core._solve_seeds_sharded(method, n_steps, problem, keys_for(r, seeds), devs)

        t0 = time.perf_counter()
        jax.block_until_ready(run(0))  # compiles (and runs once)
        first = time.perf_counter() - t0
        run_s = _common.timed(run, 1)[0]
        return max(first - run_s, 0.0), run
    keys0 = core.keys_from_seeds(np.arange(n_seeds))
    t0 = time.perf_counter()
    compiled = core._solve_jit_for(method).lower(method, n_steps, problem, keys0).compile()
    compile_s = time.perf_counter() - t0

    def run(r, seeds=None):  # explicit ``seeds`` (n_seeds of them) instead of the offset block
        return compiled(problem, keys_for(r, seeds))

    return compile_s, run


def best_of(run: Callable[[int], float], min_runs: int = 2, max_runs: int = 5, budget_s: float = 15.0) -> float:
    """The fastest of ``run(1), run(2), ...`` (seconds each): at least ``min_runs``, then more
    while the runs so far took under ``budget_s`` in all, up to ``max_runs``. Ours and SB3 are timed
    by the same rule, so a short run gets several tries on a noisy machine and neither side more."""
    times = []
    while len(times) < min_runs or (len(times) < max_runs and sum(times) < budget_s):
        times.append(run(len(times) + 1))
    return min(times)


def matmul_gflops(n: int = 2048, repeats: int = 10) -> float:
    a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32)
    b = jax.random.normal(jax.random.PRNGKey(1), (n, n), jnp.float32)
    f = jax.jit(lambda x, y: x @ y)
    jax.block_until_ready(f(a, b))
    best = min(_common.timed(f, a, b)[0] for _ in range(repeats))
    return 2 * n**3 / best / 1e9


# --------------------------------------------------------------------------------------------
# Stable-Baselines3: the identical one-step environment.
# --------------------------------------------------------------------------------------------


def make_env(problem, squash: bool):
    """A gymnasium one-step env: observation = the task context, reward = ``problem(action)``.

    SAC/DDPG act in ``[-1, 1]^3`` (SB3 squashes with tanh, like ours). PPO samples an unbounded
    Gaussian: ours squashes it with tanh to compute the reward, so the env does the same
    (``squash=True``; the action space is ``[-10, 10]^3`` so that SB3's clip to the space, which
    it applies before ``step``, changes nothing a Gaussian with our log-std would draw).
    """
    import gymnasium as gym

    ctx = np.asarray(problem.task.context(), np.float32)
    f = jax.jit(problem)
    f(jnp.zeros(problem.dim, jnp.float32)).block_until_ready()  # compile before SB3's clock starts

    class OneStep(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, ctx.shape, np.float32)
        action_space = gym.spaces.Box(-10.0 if squash else -1.0, 10.0 if squash else 1.0,
                                      (problem.dim,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return ctx, {}

        def step(self, action):
            a = np.tanh(action) if squash else action
            r = float(f(jnp.asarray(a, jnp.float32)))
            return ctx, r, True, False, {}

    return OneStep()


def sb3_same_as_ours(agent: str, config, env, seed: int):
    """An SB3 model with our config's hyperparameters and network sizes. Discount, Polyak
    coefficient and GAE lambda stay SB3's defaults (0.99, 0.005, 0.95): every episode is terminal,
    so they change no number, though SB3 still spends time on its target networks."""
    import torch
    from stable_baselines3 import DDPG, PPO, SAC
    from stable_baselines3.common.noise import NormalActionNoise

    w = list(config.widths)
    if agent == "sac":
        return SAC("MlpPolicy", env, learning_rate=config.lr, buffer_size=config.buffer_size,
                   learning_starts=config.learning_starts, batch_size=config.batch_size,
                   train_freq=1, gradient_steps=config.updates_per_step,
                   ent_coef="auto" if config.auto_alpha else config.alpha,
                   policy_kwargs=dict(net_arch=w), seed=seed, device="cpu")
    if agent == "ddpg":
        noise = NormalActionNoise(np.zeros(3), config.noise_std * np.ones(3)) if config.noise_std > 0 else None
        return DDPG("MlpPolicy", env, learning_rate=config.lr, buffer_size=config.buffer_size,
                    learning_starts=config.learning_starts, batch_size=config.batch_size,
                    train_freq=1, gradient_steps=config.updates_per_step,
                    action_noise=noise, policy_kwargs=dict(net_arch=w), seed=seed, device="cpu")
    if agent == "ppo":
        act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}[config.activation]
        mgn = float(config.max_grad_norm) if np.isfinite(config.max_grad_norm) else 1e12
        return PPO("MlpPolicy", env, learning_rate=config.lr, n_steps=config.rollout,
                   batch_size=config.minibatch_size, n_epochs=config.epochs,
                   clip_range=config.clip_eps, ent_coef=config.ent_coef,
                   vf_coef=config.vf_coef, max_grad_norm=mgn,
                   normalize_advantage=config.normalize_advantages,
                   policy_kwargs=dict(net_arch=dict(pi=w, vf=w), activation_fn=act,
                                      log_std_init=config.log_std_init),
                   seed=seed, device="cpu")
    raise ValueError(agent)


def sb3_defaults(agent: str, env, seed: int):
    from stable_baselines3 import DDPG, PPO, SAC

    cls = {"sac": SAC, "ddpg": DDPG, "ppo": PPO}[agent]
    return cls("MlpPolicy", env, seed=seed, device="cpu")


def sb3_to_gap(model, optimum: float, tol: float, max_episodes: int):
    """Train until an episode's reward is within ``tol`` of ``optimum``: ``(seconds or inf, episodes, best gap)``."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Stop(BaseCallback):
        def __init__(self):
            super().__init__()
            self.best, self.hit_s, self.hit_ep = -np.inf, np.inf, None
            self.t0 = time.perf_counter()

        def _on_step(self):
            self.best = max(self.best, float(np.max(self.locals["rewards"])))
            if optimum - self.best <= tol:
                self.hit_s, self.hit_ep = time.perf_counter() - self.t0, self.num_timesteps
                return False
            return True

    cb = Stop()
    model.learn(total_timesteps=max_episodes, callback=cb)
    return cb.hit_s, cb.hit_ep, optimum - cb.best


# --------------------------------------------------------------------------------------------


def _fmt_s(x: float) -> str:
    return "-" if not np.isfinite(x) else (f"{x:.2f}" if x < 10 else f"{x:.1f}")


def throughput(args, problem, gemm: float, devices) -> dict:
    obs_dim = int(np.shape(problem.task.context())[-1])
    print(f"\n== 2. Throughput: {args.episodes} episodes per seed; ms per seed-episode; "
          f"GFLOP/s of the updates (counted; % of the matmul's {gemm:.0f})")
    print(f"{'agent':<14} {'widths':<10} {'seeds':>5} {'compile s':>9} {'run s':>7} {'seed-ep/s':>10} "
          f"{'ms/seed-ep':>10} {'vs 1 seed':>9} {'GFLOP/s':>8} {'% matmul':>8}")
    print("(every agent with the paper's settings, preset='paper'; sac, ddpg: their actor runs on one row of each minibatch of the single task's "
          "one context (dedupe_obs); 'all rows': dedupe_obs=False, every row as SB3 computes it, at "
          "5 seeds: the equal-work comparison)")
    ours = {}
    for agent in args.agents:
        for widths, seed_list in (((64, 64), args.seeds), ((256, 256), args.seeds_large)):
            variants = [(agent, {}, seed_list)]
            if agent in ("sac", "ddpg"):
                variants.append((agent + " all rows", dict(dedupe_obs=False), [5 if 5 in seed_list else seed_list[0]]))
            for label, overrides, seeds_run in variants:
                method = registry.get_method(agent, preset="paper", widths=widths, **overrides)
                cfg = method.config
                flops = update_flops(agent, cfg, obs_dim, problem.dim)
                total_flops_per_seed = flops * n_updates(agent, cfg, args.episodes)
                one = None
                for s in seeds_run:
                    compile_s, run = compile_ours(method, problem, s, args.episodes, devices)
                    jax.block_until_ready(run(0))
                    run_s = best_of(lambda r: _common.timed(run, r)[0])
                    per = run_s / (s * args.episodes) * 1e3
                    one = per if one is None else one
                    gf = s * total_flops_per_seed / run_s / 1e9
                    ours[(label, widths, s)] = s * args.episodes / run_s
                    vs1 = f"{per / one:.2f}" if label == agent else "-"
                    print(f"{label:<14} {str(widths):<10} {s:>5} {compile_s:>9.1f} {run_s:>7.2f} "
                          f"{s * args.episodes / run_s:>10.0f} {per:>10.3f} {vs1:>9} {gf:>8.1f} "
                          f"{100 * gf / gemm:>7.0f}%", flush=True)
                xla = xla_step_flops(method, problem)
                if agent == "ppo":  # XLA counts a loop body once: the rollout's forward + one minibatch step
                    mb = cfg.minibatch_size
                    one_step = update_flops(agent, dataclasses.replace(cfg, epochs=1, rollout=mb), obs_dim, problem.dim)
                    print(f"{label:<14} {str(widths):<10} FLOPs per rollout counted {flops / 1e6:.1f} M; of them the "
                          f"rollout's forward + one minibatch step {one_step / 1e6:.1f} M, XLA's count of one "
                          f"compiled step (loop bodies once) {xla / 1e6:.1f} M")
                else:
                    print(f"{label:<14} {str(widths):<10} FLOPs per update: counted {flops * cfg.updates_per_step / 1e6:.1f} M, "
                          f"XLA's count of one compiled step {xla / 1e6:.1f} M")
    return ours


def sb3_throughput(args, problem, ours: dict):
    import torch

    torch.set_num_threads(2)
    print(f"\n== 2b. Stable-Baselines3 {_common.version('stable-baselines3')} (torch {torch.__version__}, "
          f"2 threads), 1 seed, identical hyperparameters and networks, {args.episodes} episodes, "
          f"fresh models timed as ours (best_of)")
    print(f"{'agent':<5} {'widths':<10} {'ms/episode':>10} {'seed-ep/s':>10} {'ours 5 seeds / SB3':>19} "
          f"{'ours 1 seed / SB3':>18} {'all rows, 5 seeds / SB3':>24}")
    for agent in args.agents:
        for widths in ((64, 64), (256, 256)):
            cfg = registry.get_method(agent, preset="paper", widths=widths).config

            def one_run(seed):  # a fresh model per run, as ours runs other keys
                model = sb3_same_as_ours(agent, cfg, make_env(problem, squash=(agent == "ppo")), seed=seed)
                t0 = time.perf_counter()
                model.learn(total_timesteps=args.episodes)
                return time.perf_counter() - t0

            dt = best_of(one_run)
            rate = args.episodes / dt
            r5 = ours.get((agent, widths, 5), np.nan) / rate
            r1 = ours.get((agent, widths, 1), np.nan) / rate
            r5_all = ours.get((agent + " all rows", widths, 5), np.nan) / rate
            fx = lambda x: "-" if not np.isfinite(x) else f"{x:.1f}x"  # noqa: E731  (seed count not run)
            print(f"{agent:<5} {str(widths):<10} {1e3 * dt / args.episodes:>10.2f} {rate:>10.0f} "
                  f"{fx(r5):>19} {fx(r1):>18} {fx(r5_all):>24}", flush=True)


def protocol(args, problem, optimum: float, devices) -> dict:
    print(f"\n== 3. The paper protocol with the paper's settings (preset='paper'): 5 seeds x 5,000 episodes; gaps to the optimum "
          f"{optimum:.6f}; time to a sampled design within {GAP_TOL:g} of it")
    print(f"{'agent':<5} {'compile s':>9} {'run s':>6} {'total s':>7} {'BEST gap med/max':>17} "
          f"{'GREEDY gap med/max':>19} {'to 1e-3: median s':>17} {'all seeds s':>11} {'episodes (median)':>17} "
          f"{'1 seed/call s':>13} {'w/o compile s':>13}")
    print("(to 1e-3: 5 seeds in one call, compile included; 1 seed/call: each seed trained alone, median "
          "over the seeds, with and without its compile)")
    times = {}
    seeds = np.arange(1, 6)  # the paper's seeds 1-5
    runs = [(a, a, {}) for a in args.agents]
    if "sac" in args.agents:  # the remedy for GREEDY under the paper's fixed alpha
        runs.insert(args.agents.index("sac") + 1, ("sac*", "sac", dict(auto_alpha=True)))
    for label, agent, overrides in runs:
        method = registry.get_method(agent, preset="paper", **overrides)
        episodes = method.config.episodes
        compile_s, run = compile_ours(method, problem, len(seeds), episodes, devices, base=1)
        t0 = time.perf_counter()
        out = jax.block_until_ready(run(0))
        run_s = time.perf_counter() - t0
        res = core.Result(**out, n_evals=episodes, method=agent, problem=problem.name)
        gb, gg = res.gap(optimum, "best"), res.gap(optimum, "greedy")
        hits = res.evals_to_gap(optimum, GAP_TOL).astype(float)
        hits[hits < 0] = np.inf
        t_hit = compile_s + run_s * hits / episodes
        # The same seeds trained one at a time (one seed per call, as SB3 trains): its own time
        # to the gap, compile included, and the compiled run alone.
        c1, run1 = compile_ours(method, problem, 1, episodes, devices, base=1)
        solo = []
        for i in range(len(seeds)):
            t0 = time.perf_counter()
            out1 = jax.block_until_ready(run1(0, seeds=[int(seeds[i])]))
            r1 = time.perf_counter() - t0
            h = core.Result(**out1, n_evals=episodes, method=agent, problem=problem.name).evals_to_gap(optimum, GAP_TOL)
            solo.append((r1 * h[0] / episodes) if h[0] > 0 else np.inf)
        solo = np.asarray(solo)
        times[label] = (float(np.median(t_hit)), c1 + float(np.median(solo)), float(np.median(solo)))
        print(f"{label:<5} {compile_s:>9.1f} {run_s:>6.1f} {compile_s + run_s:>7.1f} "
              f"{np.median(gb):>8.1e}/{np.max(gb):.1e} {np.median(gg):>9.1e}/{np.max(gg):.1e} "
              f"{_fmt_s(times[label][0]):>17} {_fmt_s(np.max(t_hit)):>11} {_common.fmt_count(np.median(hits), episodes):>17} "
              f"{_fmt_s(times[label][1]):>13} {_fmt_s(times[label][2]):>13}",
              flush=True)
    if "sac" in args.agents:
        print("sac* = SAC with auto_alpha=True (automatic entropy tuning from alpha 0.2); the paper's "
              "fixed alpha = 0.2 keeps the policy wide, so its GREEDY mean sits off the optimum")
    return times


def sb3_protocol(args, problem, optimum: float, ours_times: dict):
    print(f"\n== 4. Stable-Baselines3 with its own defaults (SAC(), DDPG(), PPO()), {len(args.sb3_seeds)} "
          f"seed(s), at most {args.sb3_max_episodes} episodes, to a sampled design within {GAP_TOL:g}")
    print(f"{'agent':<5} {'seed':>4} {'to 1e-3 s':>9} {'episodes':>8} {'best gap':>9} "
          f"{'ours s (5/call, 1/call, w/o compile)':>22} {'speed-up (same three)':>20}")
    for agent in args.agents:
        for seed in args.sb3_seeds:
            env = make_env(problem, squash=False)  # SB3 defaults: PPO clips to [-1, 1] itself
            model = sb3_defaults(agent, env, seed)
            t_hit, ep, gap = sb3_to_gap(model, optimum, GAP_TOL, args.sb3_max_episodes)
            ours_t = ours_times.get(agent, (np.nan,) * 3)
            sp = [t_hit / o if np.isfinite(t_hit) and np.isfinite(o) else np.nan for o in ours_t]
            fx = lambda x: "-" if not np.isfinite(x) else f"{x:.1f}x"  # noqa: E731
            print(f"{agent:<5} {seed:>4} {_fmt_s(t_hit):>9} {ep if ep else '>' + str(args.sb3_max_episodes):>8} "
                  f"{gap:>9.1e} {'/'.join(_fmt_s(o) for o in ours_t):>22} "
                  f"{'/'.join(fx(x) for x in sp):>20}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", nargs="+", default=["sac", "ddpg", "ppo"], choices=["sac", "ddpg", "ppo"])
    ap.add_argument("--episodes", type=int, default=768, help="episodes per seed in the throughput runs")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 5, 32, 128], help="seed counts, (64, 64)")
    ap.add_argument("--seeds-large", type=int, nargs="+", default=[1, 5, 32], help="seed counts, (256, 256)")
    ap.add_argument("--sb3-seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--sb3-max-episodes", type=int, default=5000)
    ap.add_argument("--no-sb3", action="store_true", help="skip Stable-Baselines3")
    ap.add_argument("--no-protocol", action="store_true", help="skip parts 3 and 4")
    ap.add_argument("--no-throughput", action="store_true", help="skip part 2 (and 2b)")
    ap.add_argument("--quick", action="store_true", help="smoke run: 320 episodes, seeds 1 5, SB3 200 episodes")
    ap.add_argument("--cpu-devices", type=int, default=None, help="N XLA CPU devices; shard the seeds")
    ap.add_argument("--cpu-threads", type=int, default=None,
                    help="XLA intra-op threads (jaxmorph.configure_cpu(threads=N); default: one per core)")
    args = ap.parse_args(argv)
    if args.cpu_threads is not None:
        if args.cpu_threads < 1:
            ap.error(f"--cpu-threads must be >= 1, got {args.cpu_threads}")
        jm.configure_cpu(threads=args.cpu_threads)  # before the backend starts (the header starts it)
    for name in ("episodes", "sb3_max_episodes"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.quick:
        args.episodes, args.seeds, args.seeds_large, args.sb3_max_episodes = 320, [1, 5], [1, 5], 200
    devices = "all" if args.cpu_devices else None

    print(_common.header(peers=["stable-baselines3", "torch"]))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; seeds on "
          f"{jax.device_count() if devices else 1} device(s); {jm.cpu_runtime_info()['threads']} XLA "
          "intra-op thread(s)")
    problem = jm.problems.paper("ellipse")
    gemm = matmul_gflops()
    print(f"\n== 1. 2048 x 2048 float32 matmul: {gemm:.1f} GFLOP/s")
    if not args.no_throughput:
        ours = throughput(args, problem, gemm, devices)
        if not args.no_sb3:
            sb3_throughput(args, problem, ours)
    if not args.no_protocol:
        with jax.enable_x64(True):
            gt = optimum(jm.problems.paper("ellipse"), x64=True)
        times = protocol(args, problem, gt.reward, devices)
        if not args.no_sb3:
            sb3_protocol(args, problem, gt.reward, times)
    print(f"\nload average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()

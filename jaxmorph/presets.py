"""Named hyperparameter presets for the RL agents: the paper's and Stable-Baselines3's defaults.

A preset is a dict of config overrides, used as ``jaxmorph.optimize("sac", problem,
**presets.get("sac", "sb3"))``. Every RL agent (``"sac"``, ``"ddpg"``, ``"ppo"``) has:

* ``"paper"``: what the paper's Table 5 gives (5,000 episodes; SAC and DDPG: batch 256, buffer 1e5,
  learning rate 3e-4 (SAC) / 1e-3 (DDPG), SAC's alpha 0.2 fixed; PPO: minibatch 128, learning rate
  3e-4, clip 0.2). What the paper leaves open keeps this library's defaults (stated on each config
  class), so these are the config defaults.
* ``"sb3"``: Stable-Baselines3's defaults for the same algorithm (``SAC(...)``, ``DDPG(...)``,
  ``PPO(...)`` with no arguments), for like-for-like comparisons with SB3: SAC with
  ``ent_coef="auto"`` (initial alpha 1, target entropy ``-dim``), (256, 256) networks, buffer 1e6,
  100 random steps before learning; DDPG with (400, 300) networks, buffer 1e6, 100 random steps and
  no action noise (SB3's ``action_noise=None``); both with batch 256 and one gradient step per
  environment step. PPO with rollouts of 2,048, minibatches of 64, 10 epochs, gradient clipping at
  0.5, initial ``log_std`` 0 and no observation standardisation.
* ``"converge"``: settings chosen so that the final policy's recommendation (GREEDY), not only the
  best design evaluated (BEST), lands at the optimum within the paper's 5,000 episodes. PPO: rollouts
  and minibatches of 32 episodes (156 updates instead of 39), initial ``log_std`` -4.5 (the policy's
  mean settles on the optimum of the reward smoothed by its own noise, a bias that shrinks with the
  square of the spread) and learning rate 1e-4. SAC: the entropy coefficient learned
  (``auto_alpha``) against a target of -12, which the one-step episode's entropy never reaches, so
  alpha anneals from 0.2 at Adam's largest step; learning rate 1.25e-3 (which sets that rate) and
  a replay of the last 2,500 episodes (the critics fit the data near the current policy). DDPG: a
  replay of the last 1,000 episodes and exploration noise 0.02. With seeds 0-9 on the paper's
  ellipse and rectangle, PPO's GREEDY gaps are at most 4.8e-5, SAC's 1.9e-4 and DDPG's 4.8e-3
  (the paper's settings on the ellipse: PPO 2.9e-4 and DDPG 1.5e-2 over the same seeds, SAC 0.099
  over seeds 1-5); docs/rl.md has the sweep.
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = ["PRESETS", "get", "names"]

#: ``PRESETS[agent][name]`` -> config overrides.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "sac": {
        "paper": dict(episodes=5000, batch_size=256, lr=3e-4, buffer_size=100_000, alpha=0.2, auto_alpha=False),
        "converge": dict(episodes=5000, auto_alpha=True, target_entropy=-12.0, lr=1.25e-3, buffer_size=2500),
        "sb3": dict(
            batch_size=256, lr=3e-4, buffer_size=1_000_000, alpha=1.0, auto_alpha=True, target_entropy=None,
            widths=(256, 256), learning_starts=100, episodes_per_step=1, updates_per_step=1,
        ),
    },
    "ddpg": {
        "paper": dict(episodes=5000, batch_size=256, lr=1e-3, buffer_size=100_000),
        "converge": dict(episodes=5000, buffer_size=1000, noise_std=0.02),
        "sb3": dict(
            batch_size=256, lr=1e-3, buffer_size=1_000_000, noise_std=0.0, widths=(400, 300),
            learning_starts=100, episodes_per_step=1, updates_per_step=1,
        ),
    },
    "ppo": {
        "paper": dict(episodes=5000, minibatch_size=128, lr=3e-4, clip_eps=0.2),
        "converge": dict(episodes=5000, rollout=32, minibatch_size=32, log_std_init=-4.5, lr=1e-4),
        "sb3": dict(
            rollout=2048, minibatch_size=64, epochs=10, lr=3e-4, clip_eps=0.2, ent_coef=0.0, vf_coef=0.5,
            max_grad_norm=0.5, log_std_init=0.0, adam_eps=1e-5, widths=(64, 64), activation="tanh",
            normalize_obs=False, normalize_advantages=True,
        ),
    },
}


def names(agent: str) -> tuple[str, ...]:
    """The presets of ``agent`` (empty for an agent without presets)."""
    return tuple(sorted(PRESETS.get(agent, {})))


def get(agent: str, name: str) -> dict[str, Any]:
    """A copy of preset ``name`` of ``agent``: config overrides for ``optimize``/``get_method``."""
    if agent not in PRESETS:
        raise ValueError(f"no presets for method {agent!r}; methods with presets: {', '.join(sorted(PRESETS))}")
    if name not in PRESETS[agent]:
        raise ValueError(
            f"unknown preset {name!r} for {agent!r}; accepted: {', '.join(sorted(PRESETS[agent]))}"
        )
    return copy.deepcopy(PRESETS[agent][name])

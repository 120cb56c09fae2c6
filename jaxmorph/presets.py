"""Named hyperparameter presets for the RL agents: the paper's and Stable-Baselines3's settings.

A preset is a dict of config overrides, used as ``jaxmorph.optimize("sac", problem,
**presets.get("sac", "sb3"))`` or ``preset="sb3"``. The config defaults are settings with which the
final policy's own design (GREEDY) lands at the optimum within the paper's 5,000 episodes
(docs/rl.md); every RL agent (``"sac"``, ``"ddpg"``, ``"ppo"``) also has:

* ``"paper"``: what the paper's Table 5 gives (5,000 episodes; SAC and DDPG: batch 256, buffer 1e5,
  learning rate 3e-4 (SAC) / 1e-3 (DDPG), SAC's alpha 0.2 fixed; PPO: minibatch 128, learning rate
  3e-4, clip 0.2), and for what the paper leaves open the choices the reproduction was run with
  (DDPG's exploration noise 0.1; PPO's rollouts of 128 and initial ``log_std`` -3; raw rewards and
  GREEDY from the last parameters). ``jaxmorph reproduce`` uses it.
* ``"sb3"``: Stable-Baselines3's defaults for the same algorithm (``SAC(...)``, ``DDPG(...)``,
  ``PPO(...)`` with no arguments), for like-for-like comparisons with SB3: SAC with
  ``ent_coef="auto"`` (initial alpha 1, target entropy ``-dim``), (256, 256) networks, buffer 1e6,
  100 random steps before learning; DDPG with (400, 300) networks, buffer 1e6, 100 random steps and
  no action noise (SB3's ``action_noise=None``); both with batch 256, one gradient step per
  environment step, raw rewards and GREEDY from the last parameters. PPO with rollouts of 2,048,
  minibatches of 64, 10 epochs, gradient clipping at 0.5, initial ``log_std`` 0 and no observation
  standardisation.
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = ["PRESETS", "get", "names"]

#: ``PRESETS[agent][name]`` -> config overrides.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "sac": {
        "paper": dict(
            episodes=5000, batch_size=256, lr=3e-4, buffer_size=100_000, alpha=0.2, auto_alpha=False,
            log_std_min=-20.0, standardize_rewards=False, greedy_average=0,
        ),
        "sb3": dict(
            batch_size=256, lr=3e-4, buffer_size=1_000_000, alpha=1.0, auto_alpha=True, target_entropy=None,
            widths=(256, 256), learning_starts=100, episodes_per_step=1, updates_per_step=1, log_std_min=-20.0,
            standardize_rewards=False, greedy_average=0,
        ),
    },
    "ddpg": {
        "paper": dict(
            episodes=5000, batch_size=256, lr=1e-3, buffer_size=100_000, noise_std=0.1, standardize_rewards=False,
            greedy_average=0,
        ),
        "sb3": dict(
            batch_size=256, lr=1e-3, buffer_size=1_000_000, noise_std=0.0, widths=(400, 300),
            learning_starts=100, episodes_per_step=1, updates_per_step=1, standardize_rewards=False, greedy_average=0,
        ),
    },
    "ppo": {
        "paper": dict(
            episodes=5000, rollout=128, minibatch_size=128, lr=3e-4, clip_eps=0.2, log_std_init=-3.0,
        ),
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

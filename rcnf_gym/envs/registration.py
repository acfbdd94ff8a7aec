"""Registration of every rcnf-gym environment id with gymnasium (string entry points, no heavy import).

``gym.make("Libero10-v0", task=5)`` builds :class:`rcnf_gym.envs.libero_env.LiberoEnv` behind a
``TimeLimit`` of 520 steps (lerobot/OpenVLA's libero_10 horizon; ``max_episode_steps=`` changes it).
"""

from __future__ import annotations

import gymnasium as gym

LIBERO_ENTRY_POINT = "rcnf_gym.envs.libero_env:LiberoEnv"
MAX_EPISODE_STEPS = 520


def register_envs() -> None:
    """Register the env ids once; safe to call again."""
    if "Libero10-v0" not in gym.registry:
        gym.register(
            id="Libero10-v0",
            entry_point=LIBERO_ENTRY_POINT,
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs={"horizon": None},
        )

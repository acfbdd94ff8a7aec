"""Registration of every rcnf-gym environment id with gymnasium (string entry points, no heavy import)."""

from __future__ import annotations

import gymnasium as gym

LIBERO_ENTRY_POINT = "rcnf_gym.envs.libero_env:LiberoEnv"
MAX_EPISODE_STEPS = 520  # lerobot / OpenVLA libero_10 horizon


def register_envs() -> None:
    """Register the env ids once; safe to call again."""
    if "Libero10-v0" not in gym.registry:
        gym.register(id="Libero10-v0", entry_point=LIBERO_ENTRY_POINT, max_episode_steps=None)

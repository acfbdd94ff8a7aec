"""LIBERO-10 scenes (``Libero10-v0``) and Fetch pick-and-place (``FetchPickPlace-v0``) as gymnasium
environments, and their point-set observations.

Heavy modules (robosuite, MuJoCo) load only when an env is made.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rcnf_gym.envs.registration import register_envs
from rcnf_gym.envs.tasks import LIBERO10_TASKS, TaskSpec, resolve_task, task_names

if TYPE_CHECKING:
    from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv
    from rcnf_gym.envs.libero_env import LiberoEnv

__all__ = [
    "LIBERO10_TASKS",
    "FetchPickPlaceEnv",
    "LiberoEnv",
    "TaskSpec",
    "register_envs",
    "resolve_task",
    "task_names",
]


def __getattr__(name: str):
    if name == "LiberoEnv":
        from rcnf_gym.envs.libero_env import LiberoEnv

        return LiberoEnv
    if name == "FetchPickPlaceEnv":
        from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv

        return FetchPickPlaceEnv
    raise AttributeError(f"module 'rcnf_gym.envs' has no attribute {name!r}")

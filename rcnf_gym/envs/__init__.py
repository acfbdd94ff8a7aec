"""LIBERO scenes (``Libero10-v0``; every task of LIBERO's five suites, ``Libero-v0``) and Fetch
pick-and-place (``FetchPickPlace-v0``) as gymnasium environments, and their point-set observations.

The env classes (:class:`LiberoEnv`, :class:`FetchPickPlaceEnv`, their shared base
:class:`RobotPointEnv`), :func:`from_libero` for a user's own LIBERO env, the suites
(:data:`SUITES`, :func:`suite_task`), the adapter interface the wrappers use (:class:`RobotSceneAdapter`,
:func:`adapter_for`), the task table (:data:`LIBERO10_TASKS`, :func:`resolve_task`, ...) and
:class:`ForkedGLContextError` are importable from here. Heavy modules (robosuite, MuJoCo) load only
when an env is made.

>>> import rcnf_gym.envs as envs
>>> envs.resolve_task(5).index, envs.task_by_index(13).family
(5, 'fetch')
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rcnf_gym._lazy import lazy_exports
from rcnf_gym.envs.registration import register_envs
from rcnf_gym.envs.suites import SUITES, suite_task, suite_tasks
from rcnf_gym.envs.tasks import (
    ALL_TASKS,
    FETCH_TASKS,
    LIBERO10_TASKS,
    TaskSpec,
    resolve_task,
    task_by_index,
    task_names,
)

if TYPE_CHECKING:
    from rcnf_gym.envs.adapter import RobotSceneAdapter, adapter_for
    from rcnf_gym.envs.base import RobotPointEnv
    from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv
    from rcnf_gym.envs.gl_guard import ForkedGLContextError
    from rcnf_gym.envs.libero_env import LiberoEnv
    from rcnf_gym.envs.user_libero import UserLiberoEnv, from_libero

_LAZY = {
    "LiberoEnv": "libero_env",
    "FetchPickPlaceEnv": "fetch_env",
    "RobotPointEnv": "base",
    "RobotSceneAdapter": "adapter",
    "adapter_for": "adapter",
    "ForkedGLContextError": "gl_guard",
    "UserLiberoEnv": "user_libero",
    "from_libero": "user_libero",
}

__all__ = [
    "ALL_TASKS",
    "FETCH_TASKS",
    "LIBERO10_TASKS",
    "FetchPickPlaceEnv",
    "ForkedGLContextError",
    "LiberoEnv",
    "RobotPointEnv",
    "RobotSceneAdapter",
    "SUITES",
    "TaskSpec",
    "UserLiberoEnv",
    "adapter_for",
    "from_libero",
    "register_envs",
    "resolve_task",
    "suite_task",
    "suite_tasks",
    "task_by_index",
    "task_names",
]


__getattr__, __dir__ = lazy_exports("rcnf_gym.envs", _LAZY, globals())

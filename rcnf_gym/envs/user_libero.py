"""A user's own LIBERO env (``OffScreenRenderEnv``, as LIBERO's and OpenVLA's evaluation scripts
build it) as an env the rcnf-gym wrappers and monitors accept.

:func:`from_libero` keeps the LIBERO env the user made (its cameras, resolution, controller and
hard resets) and its observation dictionary as it is (``agentview_image``,
``robot0_eye_in_hand_image``, ``robot0_eef_pos`` ...), and adds the project's keys:
``robot_state`` (16,) and ``points`` (N, 2), plus the project's ``info`` (``object_poses``,
``is_success`` ...). Steps use gymnasium's five-tuple API; the task is read from the env's BDDL
file unless ``task=`` says it.

>>> from libero.libero.envs import OffScreenRenderEnv  # doctest: +SKIP
>>> raw = OffScreenRenderEnv(bddl_file_name=bddl, camera_heights=256, camera_widths=256)  # doctest: +SKIP
>>> env = RCNFMonitorWrapper(from_libero(raw), detector)  # doctest: +SKIP
>>> obs, info = env.reset(options={"init_state_id": 0})  # doctest: +SKIP
>>> sorted(obs)[:3], obs["points"].shape  # doctest: +SKIP
(['agentview_image', 'points', 'robot0_eef_pos'], (64, 2))
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from rcnf_gym.constants import NUM_POINTS
from rcnf_gym.envs.libero_env import LiberoEnv
from rcnf_gym.envs.suites import SUITES, suite_task
from rcnf_gym.envs.tasks import TaskSpec, resolve_task

PROJECT_KEYS = ("robot_state", "points")


def task_of_libero_env(raw_env: Any) -> TaskSpec:
    """The task a LIBERO env runs, from the BDDL file it was built from (``<suite>/<task>.bddl``)."""
    bddl = Path(str(getattr(getattr(raw_env, "env", None), "bddl_file_name", "")))
    if not bddl.name:
        raise TypeError(
            f"{type(raw_env).__name__} is not a LIBERO env (no env.bddl_file_name); expected a "
            "libero.libero.envs.OffScreenRenderEnv (or another ControlEnv)"
        )
    try:
        if bddl.parent.name in SUITES:
            return suite_task(bddl.parent.name, bddl.stem)
        return resolve_task(bddl.stem)
    except ValueError:
        raise ValueError(
            f"the LIBERO env runs {bddl}, which is no task of LIBERO's suites; pass task= (a task whose "
            "scene this BDDL builds) or build the env from one of LIBERO's BDDL files"
        ) from None


class UserLiberoEnv(LiberoEnv):
    """:class:`~rcnf_gym.envs.libero_env.LiberoEnv` over a LIBERO env the user built
    (:func:`from_libero` makes one)."""

    def __init__(
        self,
        raw_env: Any,
        task: int | str | TaskSpec | None = None,
        suite: str | None = None,
        point_source: str = "geometry",
        num_points: int = NUM_POINTS,
        horizon: int | None | str = "task",
        terminate_on_success: bool = True,
        settle_steps: int = 10,
    ) -> None:
        runs = task_of_libero_env(raw_env)
        if task is not None:
            asked = resolve_task(task) if suite is None else suite_task(suite, task)
            if asked.name != runs.name:
                raise ValueError(f"task={task!r} is {asked.name!r}, but the LIBERO env runs {runs.name!r}")
        self._user_env = raw_env
        heights, widths = (getattr(raw_env.env, k, 128) for k in ("camera_heights", "camera_widths"))
        super().__init__(
            task=runs,
            point_source=point_source,
            num_points=num_points,
            camera_height=int(np.ravel(heights)[0]),
            camera_width=int(np.ravel(widths)[0]),
            horizon=horizon,
            terminate_on_success=terminate_on_success,
            settle_steps=settle_steps,
        )
        self.raw_observation = dict(raw_env.env._get_observations(force_update=True))
        self.observation_space = spaces.Dict(
            {**{k: _box_like(v) for k, v in self.raw_observation.items()}, **self.observation_space.spaces}
        )

    def _make_raw_env(self, offscreen: bool):
        return self._user_env

    def _observe(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        obs, point_info = super()._observe()
        return {**self.raw_observation, **obs}, point_info

    def close(self) -> None:
        """Forget the LIBERO env; closing it stays the user's (it is theirs)."""
        self.libero = None
        self._closed = True


def from_libero(raw_env: Any, task: int | str | TaskSpec | None = None, **kwargs: Any) -> UserLiberoEnv:
    """A gymnasium env over a LIBERO ``OffScreenRenderEnv`` the user made (see the module docstring).

    ``task`` (an index with ``suite=``, a name or a prompt) is checked against the env's BDDL; the
    other keyword arguments are :class:`UserLiberoEnv`'s (``point_source``, ``num_points``,
    ``horizon``, ``terminate_on_success``, ``settle_steps``: the no-op steps after an init state
    is set, 10 as LIBERO's evaluation scripts wait).
    """
    return UserLiberoEnv(raw_env, task=task, **kwargs)


def _box_like(value: Any) -> spaces.Box:
    array = np.asarray(value)
    if array.dtype == np.uint8:
        return spaces.Box(0, 255, array.shape, np.uint8)
    return spaces.Box(-np.inf, np.inf, array.shape, array.dtype if array.dtype.kind == "f" else np.float64)

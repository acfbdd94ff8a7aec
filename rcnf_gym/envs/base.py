"""``RobotPointEnv``: what the LIBERO and Fetch envs share, so each keeps only its own scene.

Both give the same observation (a 16-D robot state in :data:`~rcnf_gym.envs.adapter.ROBOT_STATE_LAYOUT`,
an ``(N, 2)`` point set, optionally the camera image) and the same ``info`` keys, check their
arguments with the same messages, step the same way (apply the action, observe, success ends the
episode if asked, the horizon truncates it) and refuse work once closed. A family implements:

- ``_apply(action) -> bool``: check and apply one action, return the family's own success;
- ``_points() -> (points, point_info)``: the point set and ``points_clipped`` / ``points_visible``;
- ``robot_state()``, ``object_poses()``, ``articulations()``, ``region_boxes()``, ``render_camera()``;
- its ``reset`` (scenes reset differently), ending with :meth:`RobotPointEnv._first_observation`.

It also creates (or checks) the MuJoCo GL context through :mod:`rcnf_gym.envs.gl_guard`, so a
forked child of a process that holds one fails with a clear error instead of hanging.

>>> from rcnf_gym.envs.base import RobotPointEnv
>>> RobotPointEnv.check_common(render_mode="human")
Traceback (most recent call last):
...
ValueError: render_mode='human'; expected None or 'rgb_array'
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rcnf_gym.constants import HORIZON, NUM_POINTS
from rcnf_gym.envs.adapter import ROBOT_STATE_DIM
from rcnf_gym.envs.gl_guard import check_gl_context, note_gl_context

__all__ = ["HORIZON", "NUM_POINTS", "RobotPointEnv"]


class RobotPointEnv(gym.Env):
    """The shared part of :class:`~rcnf_gym.envs.libero_env.LiberoEnv` and
    :class:`~rcnf_gym.envs.fetch_env.FetchPickPlaceEnv` (see the module docstring)."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}
    action_dim: int = 0

    # ------------------------------------------------------------------ set-up
    @staticmethod
    def check_common(
        num_points: int = NUM_POINTS,
        min_points: int = 1,
        camera_height: int = 128,
        camera_width: int = 128,
        render_mode: str | None = None,
        horizon: int | None = None,
        settle_steps: int = 0,
    ) -> None:
        """Raise ``ValueError`` naming the first bad argument (before any scene is built)."""
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}; expected None or 'rgb_array'")
        if not isinstance(num_points, int | np.integer) or num_points < min_points:
            raise ValueError(f"num_points={num_points!r}; expected an int >= {min_points}")
        for name, value in (("camera_height", camera_height), ("camera_width", camera_width)):
            if not isinstance(value, int | np.integer) or value < 8:
                raise ValueError(f"{name}={value!r}; expected an int >= 8")
        if horizon is not None and (not isinstance(horizon, int | np.integer) or horizon < 1):
            raise ValueError(f"horizon={horizon!r}; expected a positive int or None")
        if not isinstance(settle_steps, int | np.integer) or settle_steps < 0:
            raise ValueError(f"settle_steps={settle_steps!r}; expected an int >= 0")

    def _set_common(
        self,
        include_rgb: bool,
        camera_name: str,
        camera_height: int,
        camera_width: int,
        render_mode: str | None,
        horizon: int | None,
        terminate_on_success: bool,
        settle_steps: int,
    ) -> None:
        self.include_rgb = bool(include_rgb)
        self.camera_name, self.camera_height, self.camera_width = (
            camera_name,
            int(camera_height),
            int(camera_width),
        )
        self.render_mode = render_mode
        self.horizon = None if horizon is None else int(horizon)
        self.terminate_on_success = bool(terminate_on_success)
        self.settle_steps = int(settle_steps)
        self.init_state_id = -1
        self.elapsed_steps = 0
        self._closed = False

    def _build_spaces(self) -> None:
        """The action box (``action_dim`` entries in [-1, 1]) and the observation dict."""
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        obs_spaces: dict[str, spaces.Space] = {
            "robot_state": spaces.Box(-np.inf, np.inf, (ROBOT_STATE_DIM,), np.float32),
            "points": spaces.Box(-1.0, 1.0, (self.num_points, 2), np.float32),
        }
        if self.include_rgb:
            obs_spaces["rgb"] = spaces.Box(0, 255, (self.camera_height, self.camera_width, 3), np.uint8)
        self.observation_space = spaces.Dict(obs_spaces)

    def _gl_context(self, create):
        """``create()`` (something that makes a MuJoCo GL context), guarded against a forked child."""
        check_gl_context(self._describe())
        made = create()
        note_gl_context()
        return made

    def _describe(self) -> str:
        task = getattr(getattr(self, "spec_task", None), "name", "?")
        return f"{type(self).__name__}(task={task!r})"

    # ------------------------------------------------------------------ gym API
    def step(self, action):
        self._check_open()
        success = bool(self._apply(action))
        self.elapsed_steps += 1
        obs, point_info = self._observe()
        terminated = success and self.terminate_on_success
        truncated = self.horizon is not None and self.elapsed_steps >= self.horizon
        return obs, float(success), terminated, truncated, self._info(success, point_info)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        self._check_open()
        return self.render_camera()

    # ------------------------------------------------------------------ the adapter (RobotSceneAdapter)
    @property
    def mj_model(self):
        return self.model

    # ------------------------------------------------------------------ family hooks
    def _apply(self, action) -> bool:
        raise NotImplementedError

    def _points(self) -> tuple[np.ndarray, dict[str, Any]]:
        raise NotImplementedError

    def robot_state(self) -> np.ndarray:
        raise NotImplementedError

    def object_poses(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def articulations(self) -> dict[str, float]:
        """Position of every fixture joint (none by default)."""
        return {}

    def region_boxes(self) -> dict[str, np.ndarray]:
        """Goal regions as ``(cx, cy, cz, hx, hy, hz)`` (none by default)."""
        return {}

    def render_camera(self) -> np.ndarray:
        raise NotImplementedError

    # ------------------------------------------------------------------ shared helpers
    def _first_observation(self, success: bool) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """What ``reset`` returns once the scene is in its initial state."""
        self.elapsed_steps = 0
        obs, point_info = self._observe()
        return obs, self._info(bool(success), point_info)

    def _observe(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        points, point_info = self._points()
        obs = {"robot_state": self.robot_state(), "points": points}
        if not np.all(np.isfinite(obs["robot_state"])):
            raise RuntimeError(f"simulation produced a non-finite robot state {obs['robot_state'].tolist()}")
        if self.include_rgb:
            obs["rgb"] = self.render_camera()
        return obs, point_info

    def _info(self, success: bool, point_info: dict[str, Any]) -> dict[str, Any]:
        visible = point_info.get("points_visible")
        if visible is None:
            visible = np.ones(len(self.layout.counts), dtype=bool)
        return {
            "task_index": self.spec_task.index,
            "task_name": self.spec_task.name,
            "task_prompt": self.spec_task.prompt,
            "init_state_id": self.init_state_id,
            "is_success": bool(success),
            "object_poses": self.object_poses(),
            "articulations": self.articulations(),
            "regions": self.region_boxes(),
            "points_clipped": int(point_info.get("points_clipped", 0)),
            "points_visible": visible,
        }

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"{type(self).__name__} is closed; make a new one")

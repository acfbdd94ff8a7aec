"""``FetchPickPlaceEnv``: gymnasium-robotics' Fetch pick-and-place as a second robot family.

The same observation as :class:`~rcnf_gym.envs.libero_env.LiberoEnv`: a 16-D robot state in the
shared layout (:data:`~rcnf_gym.envs.adapter.ROBOT_STATE_LAYOUT`: the arm's 7 joints, the 2 finger
joints, grip-site position and quaternion) and an ``(N, 2)`` point set, the cube's collision geom
(a 5x5x5 grid) and a virtual cube at the goal projected through the fixed ``external_camera_0``,
half the points each. Actions are Fetch's own: ``(dx, dy, dz, gripper)`` in [-1, 1] (1.0 = 5 cm;
gripper +1 opens, -1 closes). Success is Fetch's own check (cube within 5 cm of the goal).

Like LIBERO's 50 shipped init states, a Fetch scene has 50 fixed layouts: ``init_state_id`` k is
the cube and goal positions Fetch samples from seed ``LAYOUT_SEED_BASE + k``, so the splits by
init-state id (train 0-29, ..., test 40-49) mean the same for both families.

>>> import gymnasium as gym, rcnf_gym
>>> env = gym.make("FetchPickPlace-v0")  # doctest: +SKIP
>>> obs, info = env.reset(seed=0, options={"init_state_id": 3})  # doctest: +SKIP
>>> obs["points"].shape, obs["robot_state"].shape, env.action_space.shape  # doctest: +SKIP
((64, 2), (16,), (4,))
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from rcnf_gym.constants import NUM_POINTS
from rcnf_gym.envs.adapter import collision_geoms_of_body, eef_position, geom_ids
from rcnf_gym.envs.base import RobotPointEnv
from rcnf_gym.envs.camera import camera_transform
from rcnf_gym.envs.checks import checked_action, checked_init_state_id
from rcnf_gym.envs.gl_guard import check_gl_context
from rcnf_gym.envs.model_snapshot import ModelSnapshot
from rcnf_gym.envs.points import GeometryPointSource, PointLayout, project_to_image, split_points
from rcnf_gym.envs.tasks import FETCH_TASK_INDEX, TaskSpec, task_spec

NUM_LAYOUTS = 50
LAYOUT_SEED_BASE = 1_000
ARM_JOINTS = tuple(
    f"robot0:{j}_joint"
    for j in (
        "shoulder_pan",
        "shoulder_lift",
        "upperarm_roll",
        "elbow_flex",
        "forearm_roll",
        "wrist_flex",
        "wrist_roll",
    )
)
FINGER_JOINTS = ("robot0:r_gripper_finger_joint", "robot0:l_gripper_finger_joint")
FINGER_GEOMS = ("robot0:r_gripper_finger_link", "robot0:l_gripper_finger_link")
POS_SCALE = 0.05  # metres per unit action (Fetch's own)


class FetchPickPlaceEnv(RobotPointEnv):
    """Fetch pick-and-place with point-set observations (see the module docstring).

    Args:
        num_points: N, split between the cube and the target.
        include_rgb: add the camera image as ``obs["rgb"]``.
        camera_name, camera_height, camera_width: the camera the points and images come from.
        render_mode: ``None`` or ``"rgb_array"``.
        horizon: ``truncated`` after this many steps; ``None`` leaves it to a ``TimeLimit``.
        terminate_on_success: end the episode when Fetch's success check holds.
        settle_steps: no-op steps after reset (gripper open).
        point_source: only ``"geometry"`` (the target is not a rendered object).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}
    action_dim = 4

    def __init__(
        self,
        task: int | str = FETCH_TASK_INDEX,
        num_points: int = NUM_POINTS,
        include_rgb: bool = False,
        camera_name: str = "external_camera_0",
        camera_height: int = 128,
        camera_width: int = 128,
        render_mode: str | None = None,
        horizon: int | None = 100,
        terminate_on_success: bool = True,
        settle_steps: int = 0,
        point_source: str = "geometry",
    ) -> None:
        from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv

        self.spec_task: TaskSpec = task_spec(task)
        if self.spec_task.family != "fetch":
            raise ValueError(
                f"task={task!r} is a {self.spec_task.family} task; FetchPickPlaceEnv runs 'fetch' tasks"
            )
        if point_source != "geometry":
            raise ValueError(f"point_source={point_source!r}; Fetch supports only 'geometry'")
        self.check_common(num_points, 2, camera_height, camera_width, render_mode, horizon, settle_steps)
        self._set_common(
            include_rgb,
            camera_name,
            camera_height,
            camera_width,
            render_mode,
            horizon,
            terminate_on_success,
            settle_steps,
        )
        self._closed = True  # until the scene exists
        self._renderer = None
        if include_rgb or render_mode is not None:  # it will render: fail now, not at the first frame
            check_gl_context(self._describe())
        self.fetch = MujocoFetchPickAndPlaceEnv(reward_type="sparse")
        self._closed = False
        self.model, self.data = self.fetch.model, self.fetch.data
        self.handles = SimpleNamespace(model=self.model, data=self.data)
        self.snapshot = ModelSnapshot(self.model)
        self.num_points = int(num_points)
        self._build_points()
        self._arm_qpos = np.array(
            [self.model.jnt_qposadr[self._joint(j)] for j in ARM_JOINTS + FINGER_JOINTS]
        )
        self._grip_site = self._site("robot0:grip")
        self._object_body = self._body("object0")
        self._fingers = geom_ids(self.model, FINGER_GEOMS)
        self._build_spaces()

    # ------------------------------------------------------------------ set-up
    def _joint(self, name: str) -> int:
        return self._named(name, "mjOBJ_JOINT")

    def _site(self, name: str) -> int:
        return self._named(name, "mjOBJ_SITE")

    def _body(self, name: str) -> int:
        return self._named(name, "mjOBJ_BODY")

    def _named(self, name: str, kind: str) -> int:
        import mujoco

        index = mujoco.mj_name2id(self.model, getattr(mujoco.mjtObj, kind), name)
        if index < 0:
            raise RuntimeError(f"{name!r} not in the Fetch model (gymnasium-robotics version?)")
        return int(index)

    def _build_points(self) -> None:
        cube_count, target_count = split_points(self.num_points, 2)
        layout = PointLayout(("object0",), (self._body("object0"),), (cube_count,))
        self.cube_points = GeometryPointSource(
            self.handles, layout, self.camera_name, self.camera_height, self.camera_width
        )
        # the virtual target cube: the cube's own grid, centred on the goal, axis-aligned
        self.target_local = self.cube_points.local[
            np.floor(np.arange(target_count) * cube_count / target_count).astype(int)
        ]
        self.layout = PointLayout(
            self.spec_task.object_names, (self._body("object0"), -1), (cube_count, target_count)
        )

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._check_open()
        self.init_state_id = checked_init_state_id(options, NUM_LAYOUTS, self.np_random)
        self.snapshot.restore()
        self.fetch.reset(seed=LAYOUT_SEED_BASE + self.init_state_id)
        self.cube_points.transform = camera_transform(
            self.handles, self.camera_name, self.camera_height, self.camera_width
        )
        for _ in range(self.settle_steps):
            self._step_fetch(np.array([0, 0, 0, 1.0]))
        return self._first_observation(self._success())

    def _apply(self, action) -> bool:
        return self._step_fetch(checked_action(action, 4, "Fetch's (dx, dy, dz, gripper)"))

    def close(self) -> None:
        if not getattr(self, "_closed", True):
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None
            self.fetch.close()
        self._closed = True

    # ------------------------------------------------------------------ the adapter (RobotSceneAdapter)
    @property
    def mj_data(self):
        return self.data

    def movable_objects(self) -> list[str]:
        return ["object0"]

    def object_geoms(self, name: str) -> np.ndarray:
        if name != "object0":
            raise ValueError(f"object {name!r}; the Fetch scene's movable object is 'object0'")
        return collision_geoms_of_body(self.model, "object0")

    def finger_geoms(self) -> tuple[np.ndarray, np.ndarray]:
        return self._fingers, np.array([1, 2])

    def gripper_closing(self, action: np.ndarray) -> bool:
        return bool(np.asarray(action)[3] < 0)

    def open_gripper(self, action: np.ndarray) -> np.ndarray:
        out = np.array(action, dtype=np.float32, copy=True)
        out[3] = 1.0
        return out

    def reach_action(self, obs: dict, target: np.ndarray, close: bool, max_speed: float = 1.0) -> np.ndarray:
        """Position deltas towards ``target``'s xyz; the hand cannot turn, so a pose's quaternion is ignored."""
        target = np.asarray(target, np.float64)
        if target.shape not in ((3,), (7,)):
            raise ValueError(
                f"target of shape {target.shape}; expected (3,) xyz or (7,) xyz + quaternion xyzw"
            )
        delta = np.clip((target[:3] - eef_position(obs)) / POS_SCALE, -max_speed, max_speed)
        return np.array([*delta, -1.0 if close else 1.0], dtype=np.float32)

    def camera_matrix(self) -> np.ndarray:
        return self.cube_points.transform

    def get_sim_state(self) -> np.ndarray:
        """MuJoCo's integration state (qpos, qvel, mocap, warm start, ...) and the goal."""
        import mujoco

        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return np.concatenate([state, self.fetch.goal])

    def set_sim_state(self, state: np.ndarray) -> None:
        import mujoco

        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        size = mujoco.mj_stateSize(self.model, spec)
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (size + 3,):
            raise ValueError(f"state of shape {state.shape}; expected ({size + 3},) from get_sim_state()")
        mujoco.mj_setState(self.model, self.data, state[:size], spec)
        self.fetch.goal = state[size:].copy()
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ helpers
    def render_camera(self) -> np.ndarray:
        """The ``(H, W, 3)`` uint8 image of the points' camera (the target drawn as Fetch draws it)."""
        import mujoco

        if self._renderer is None:
            self._renderer = self._gl_context(
                lambda: mujoco.Renderer(self.model, self.camera_height, self.camera_width)
            )
        self.fetch._render_callback()
        self._renderer.update_scene(self.data, camera=self.camera_name)
        return self._renderer.render().copy()

    def robot_state(self) -> np.ndarray:
        """Arm joints 7, finger joints 2, grip position 3, grip quaternion xyzw 4, as float32."""
        import mujoco

        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[self._grip_site])
        w, x, y, z = quat
        return np.concatenate(
            [self.data.qpos[self._arm_qpos], self.data.site_xpos[self._grip_site], [x, y, z, w]]
        ).astype(np.float32)

    @property
    def goal(self) -> np.ndarray:
        return np.asarray(self.fetch.goal, dtype=np.float64)

    def object_poses(self) -> dict[str, np.ndarray]:
        """The cube's world pose and the target's (identity orientation), ``(x, y, z, qx, qy, qz, qw)``."""
        w, x, y, z = self.data.xquat[self._object_body]
        return {
            "object0": np.array([*self.data.xpos[self._object_body], x, y, z, w]),
            "target": np.array([*self.goal, 0, 0, 0, 1.0]),
        }

    def _step_fetch(self, action: np.ndarray) -> bool:
        self.fetch.step(action.astype(np.float32))
        return self._success()

    def _success(self) -> bool:
        cube = self.data.xpos[self._object_body]
        return bool(np.linalg.norm(cube - self.goal) < self.fetch.distance_threshold)

    def _points(self) -> tuple[np.ndarray, dict[str, Any]]:
        """The cube's grid and the virtual target's, half the points each."""
        cube, cube_info = self.cube_points(self.handles)
        target, target_clipped = project_to_image(
            self.goal + self.target_local, self.cube_points.transform, self.camera_height, self.camera_width
        )
        return np.concatenate([cube, target]), {
            "points_clipped": cube_info["points_clipped"] + target_clipped
        }

    def region_boxes(self) -> dict[str, np.ndarray]:
        """The goal as a box of Fetch's success distance around it."""
        threshold = float(self.fetch.distance_threshold)
        return {"target": np.array([*self.goal, threshold, threshold, threshold])}

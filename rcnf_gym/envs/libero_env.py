"""``LiberoEnv``: any task of LIBERO's suites (LIBERO-10 by default) as one ``gymnasium.Env``.

Observations hold the robot state and the object point sets the detectors read; ``info`` holds
the privileged state the scripted experts and the anomaly wrappers read.

>>> import gymnasium as gym, rcnf_gym
>>> env = gym.make("Libero10-v0", task=5)  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)  # doctest: +SKIP
>>> obs["points"].shape, obs["robot_state"].shape  # doctest: +SKIP
((64, 2), (16,))
>>> env = gym.make("Libero-v0", suite="libero_spatial", task=3)  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.constants import NUM_POINTS
from rcnf_gym.envs.adapter import ROBOT_STATE_DIM, collision_geoms_of_body, eef_position, geom_ids
from rcnf_gym.envs.base import RobotPointEnv
from rcnf_gym.envs.checks import checked_action, checked_init_state_id
from rcnf_gym.envs.libero_scene import (
    ModelSnapshot,
    load_init_states,
    make_raw_env,
    prepare_environment,
    render_offscreen,
    seeded_global_numpy,
)
from rcnf_gym.envs.points import GeometryPointSource, PointLayout, SegmentationPointSource, split_points
from rcnf_gym.envs.suites import suite_task
from rcnf_gym.envs.tasks import TaskSpec, resolve_task

FINGER_GEOMS = (
    "gripper0_finger1_pad_collision",
    "gripper0_finger2_pad_collision",
    "gripper0_finger1_collision",
    "gripper0_finger2_collision",
)

ROBOT_STATE_KEYS = ("robot0_joint_pos", "robot0_gripper_qpos", "robot0_eef_pos", "robot0_eef_quat")
__all__ = ["FINGER_GEOMS", "NOOP_ACTION", "POINT_SOURCES", "ROBOT_STATE_DIM", "ROBOT_STATE_KEYS", "LiberoEnv"]

POINT_SOURCES = ("geometry", "segmentation")
NOOP_ACTION = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float64)  # hold the pose, gripper open


class LiberoEnv(RobotPointEnv):
    """A LIBERO scene with OSC_POSE actions and point-set observations.

    Args:
        task: an index, LIBERO task name, or language prompt: of LIBERO-10 (or any task by name or
            prompt, :func:`~rcnf_gym.envs.tasks.resolve_task`) without ``suite``, of ``suite`` with it.
        suite: one of :data:`~rcnf_gym.envs.suites.SUITES` (``libero_spatial``, ``libero_object``,
            ``libero_goal``, ``libero_10``, ``libero_90``); ``task`` then indexes that suite.
        point_source: ``"geometry"`` (projected collision-geom grid, no rendering) or
            ``"segmentation"`` (grid-sampled MuJoCo segmentation masks).
        num_points: N, split evenly over the task's objects of interest.
        include_rgb: add the upright agentview image as ``obs["rgb"]``.
        camera_name, camera_height, camera_width: the camera the points and images come from.
        render_mode: ``None`` or ``"rgb_array"`` (the agentview camera).
        horizon: ``truncated`` after this many steps; ``"task"`` the task's own (the horizon OpenVLA
            evaluates its suite with: 520 LIBERO-10, 220 Spatial, 280 Object, 300 Goal, 400
            LIBERO-90); ``None`` leaves it to a ``TimeLimit`` wrapper (as ``gym.make("Libero10-v0")``
            adds from the registered spec).
        terminate_on_success: end the episode when LIBERO's own success predicate holds.
        settle_steps: no-op steps after loading an init state (objects start above their support).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    action_dim = 7

    def __init__(
        self,
        task: int | str = 0,
        point_source: str = "geometry",
        num_points: int = NUM_POINTS,
        include_rgb: bool = False,
        camera_name: str = "agentview",
        camera_height: int = 128,
        camera_width: int = 128,
        render_mode: str | None = None,
        horizon: int | None | str = "task",
        terminate_on_success: bool = True,
        settle_steps: int = 15,
        suite: str | None = None,
    ) -> None:
        self.spec_task: TaskSpec = resolve_task(task) if suite is None else suite_task(suite, task)
        if horizon == "task":
            horizon = self.spec_task.max_steps
        if self.spec_task.family != "libero":
            raise ValueError(f"task={task!r} is a {self.spec_task.family} task; LiberoEnv runs LIBERO tasks")
        if point_source not in POINT_SOURCES:
            raise ValueError(f"point_source={point_source!r}; expected one of {POINT_SOURCES}")
        self.check_common(
            num_points,
            len(self.spec_task.objects),
            camera_height,
            camera_width,
            render_mode,
            horizon,
            settle_steps,
        )
        self.point_source_name = point_source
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
        self.libero = None

        prepare_environment()
        offscreen = include_rgb or render_mode is not None or point_source == "segmentation"
        self.init_states = load_init_states(self.spec_task)
        self.libero = self._make_raw_env(offscreen)
        self.raw_observation: dict[str, np.ndarray] = {}  # what the LIBERO env itself last returned
        self.num_points = int(num_points)
        self._bind_scene()
        self._build_spaces()

    def _make_raw_env(self, offscreen: bool):
        """The LIBERO ``OffScreenRenderEnv`` this env steps."""
        # robosuite builds an offscreen EGL context whatever ``offscreen`` says: guard it against a fork
        return self._gl_context(
            lambda: make_raw_env(self.spec_task, offscreen, self.camera_height, self.camera_width)
        )

    # ------------------------------------------------------------------ set-up
    def _bind_scene(self) -> None:
        """Take the handles of the raw env's current MuJoCo scene (again after a hard reset)."""
        import mujoco

        self.sim = self.libero.sim
        self.model = self.sim.model._model
        self.snapshot = ModelSnapshot(self.model)
        self._build_point_source(self.num_points)
        self._init_privileged_handles()
        robot = self.libero.env.robots[0]
        self._joint_adr = np.asarray(robot._ref_joint_pos_indexes, dtype=int)
        self._gripper_adr = np.asarray(robot._ref_gripper_joint_pos_indexes, dtype=int)
        self._eef_site = int(robot.eef_site_id)
        self._eef_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, robot.robot_model.eef_name)

    def _build_point_source(self, num_points: int) -> None:
        import mujoco

        body_ids = []
        for obj in self.spec_task.objects:
            body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, obj.body)
            if body_id < 0:
                raise ValueError(
                    f"body {obj.body!r} of object {obj.name!r} not in the {self.spec_task.name} scene"
                )
            body_ids.append(body_id)
        counts = split_points(num_points, len(body_ids))
        self.layout = PointLayout(self.spec_task.object_names, tuple(body_ids), tuple(counts))
        source_cls = GeometryPointSource if self.point_source_name == "geometry" else SegmentationPointSource
        self.point_source = source_cls(
            self.sim, self.layout, self.camera_name, self.camera_height, self.camera_width
        )

    def _init_privileged_handles(self) -> None:
        import mujoco

        env = self.libero.env
        self.pose_bodies = {
            name: int(env.obj_body_id[name]) for name in (*env.objects_dict, *env.fixtures_dict)
        }
        self.articulation_qpos_adr = {}
        for j in range(self.model.njnt):
            name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if self.model.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE) and not (
                name.startswith(("robot0_", "gripper0_"))
            ):
                self.articulation_qpos_adr[name] = int(self.model.jnt_qposadr[j])
        self.region_sites = {}
        for k in range(self.model.nsite):
            name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_SITE, k)
            if name and name.endswith("_region") and not name.endswith("_init_region"):
                self.region_sites[name] = k

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._check_open()
        self.init_state_id = checked_init_state_id(options, len(self.init_states), self.np_random)
        self.snapshot.restore()
        # LIBERO places fixtures (caddy, basket, stove ...) with the global NumPy RNG at reset; seed
        # it from np_random so the same seed gives the same scene, and leave the global state as it was.
        with seeded_global_numpy(int(self.np_random.integers(2**31))):
            self.libero.env.reset()
        if self.libero.sim is not self.sim:  # a hard reset built a new MuJoCo scene
            self._bind_scene()
        self._clear_solver_state()
        self.raw_observation = self.libero.set_init_state(self.init_states[self.init_state_id])
        success = False
        for _ in range(self.settle_steps):
            self.raw_observation, _, success, _ = self.libero.step(NOOP_ACTION)
        if self.settle_steps == 0:
            success = bool(self.libero.check_success())
        self._read_state()
        if hasattr(self.point_source, "reset"):
            self.point_source.reset()
        return self._first_observation(bool(success))

    def _apply(self, action) -> bool:
        act = checked_action(action, 7, "OSC_POSE deltas (6) and gripper (1)")
        self.raw_observation, _, success, _ = self.libero.step(act)
        self._read_state()
        return bool(success)

    def _read_state(self) -> None:
        """Bring MuJoCo's positions up to the current qpos (what every observation reads).

        After a physics step MuJoCo's positions are those of the step's start (one 2 ms substep
        old); recomputing them (``mj_kinematics`` writes positions only, no solver state, so the
        physics is unchanged) makes every observation a function of the simulator state: a
        replayed, restored or rolled-back state gives exactly the observation first seen there.
        """
        import mujoco

        mujoco.mj_kinematics(self.model, self.sim.data._data)

    def observe_state(self, state: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """``(obs, info)`` at a flattened sim state (:meth:`get_sim_state`'s layout), as ``step``
        would have returned them there; the scene is left in that state.

        How recorded demonstrations (``rcnf-gym import-demos``) and rollbacks get their observations.
        """
        self._check_open()
        self.set_sim_state(state)
        obs, point_info = self._observe()
        return obs, self._info(bool(self.libero.check_success()), point_info)

    def close(self) -> None:
        if not getattr(self, "_closed", True) and getattr(self, "libero", None) is not None:
            self.libero.close()
            self.libero = None
        self._closed = True

    # ------------------------------------------------------------------ the adapter (RobotSceneAdapter)
    @property
    def mj_data(self):
        return self.sim.data._data

    def movable_objects(self) -> list[str]:
        """The task's objects of interest that are not fixtures (the ones a gripper can hold)."""
        spec = self.spec_task
        return [name for name in spec.object_names if name not in spec.fixtures and name in self.pose_bodies]

    def object_geoms(self, name: str) -> np.ndarray:
        return collision_geoms_of_body(self.model, f"{name}_main")

    def finger_geoms(self) -> tuple[np.ndarray, np.ndarray]:
        return geom_ids(self.model, FINGER_GEOMS), np.array([1, 2, 1, 2])

    def gripper_closing(self, action: np.ndarray) -> bool:
        return bool(np.asarray(action)[6] > 0)

    def open_gripper(self, action: np.ndarray) -> np.ndarray:
        out = np.array(action, dtype=np.float32, copy=True)
        out[6] = -1.0
        return out

    def reach_action(self, obs: dict, target: np.ndarray, close: bool, max_speed: float = 1.0) -> np.ndarray:
        """OSC_POSE towards ``target``: xyz (keep the hand's orientation) or xyz + quaternion xyzw."""
        from rcnf_gym.experts.primitives import pose_action

        quat = np.asarray(obs["robot_state"][12:16], dtype=np.float64)
        target = np.asarray(target, dtype=np.float64)
        goal_quat = target[3:7] if target.shape == (7,) else quat
        gripper = 1.0 if close else -1.0
        return pose_action(eef_position(obs), quat, target[:3], goal_quat, gripper, max_speed=max_speed)

    def camera_matrix(self) -> np.ndarray:
        return (
            self.point_source.transform
            if hasattr(self.point_source, "transform")
            else self.point_source.fallback.transform
        )

    def get_sim_state(self) -> np.ndarray:
        """robosuite's flattened sim state (time, qpos, qvel)."""
        return np.asarray(self.libero.get_sim_state())

    def set_sim_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        expected = self.get_sim_state().shape
        if state.shape != expected:
            raise ValueError(
                f"sim state of shape {state.shape}; the {self.spec_task.name} scene's is {expected} "
                "(time, qpos, qvel): is the state from another task's scene or another LIBERO version?"
            )
        self.libero.set_state(state)
        self.sim.forward()
        self._read_state()

    # ------------------------------------------------------------------ helpers
    def render_camera(self) -> np.ndarray:
        """The upright ``(H, W, 3)`` uint8 image of the points' camera."""
        frame = render_offscreen(
            self.sim, camera_name=self.camera_name, height=self.camera_height, width=self.camera_width
        )
        return np.ascontiguousarray(frame[::-1])

    def robot_state(self) -> np.ndarray:
        """Joint positions 7, gripper qpos 2, eef position 3, eef quaternion xyzw 4, as float32.

        robosuite's ``robot0_joint_pos``, ``robot0_gripper_qpos``, ``robot0_eef_pos`` and
        ``robot0_eef_quat`` (:data:`ROBOT_STATE_KEYS`), read from the simulator's current positions.
        """
        data = self.sim.data._data
        w, x, y, z = data.xquat[self._eef_body]
        parts = (
            data.qpos[self._joint_adr],
            data.qpos[self._gripper_adr],
            data.site_xpos[self._eef_site],
            (x, y, z, w),
        )
        return np.concatenate([np.asarray(p, dtype=np.float32) for p in parts])

    def object_poses(self) -> dict[str, np.ndarray]:
        """World pose ``(x, y, z, qx, qy, qz, qw)`` of every object and fixture in the scene."""
        data = self.sim.data._data
        poses = {}
        for name, body in self.pose_bodies.items():
            w, x, y, z = data.xquat[body]
            poses[name] = np.array([*data.xpos[body], x, y, z, w], dtype=np.float64)
        return poses

    def articulations(self) -> dict[str, float]:
        """Position of every fixture joint (stove knob, drawers, microwave door)."""
        qpos = self.sim.data._data.qpos
        return {name: float(qpos[adr]) for name, adr in self.articulation_qpos_adr.items()}

    def eval_predicate(self, *state: str) -> bool:
        """LIBERO's own predicate on any state, e.g. ``eval_predicate("in", "black_book_1", region)``."""
        return bool(self.libero.env._eval_predicate([s.lower() for s in state[:1]] + list(state[1:])))

    def region_boxes(self) -> dict[str, np.ndarray]:
        """Every goal-region site as ``(cx, cy, cz, hx, hy, hz)``: world centre and half-extent.

        The half-extent is ``|site_xmat| @ size``, the box LIBERO's ``In`` predicate tests (it
        lowers the bottom by a further 0.01 m).
        """
        data = self.sim.data._data
        boxes = {}
        for name, k in self.region_sites.items():
            half = np.abs(data.site_xmat[k].reshape(3, 3)) @ self.model.site_size[k]
            boxes[name] = np.concatenate([data.site_xpos[k], half]).astype(np.float64)
        return boxes

    def _clear_solver_state(self) -> None:
        """Zero what a flattened sim state leaves behind (solver warm start, applied forces).

        LIBERO's reset places objects at random and steps them; without this, the warm start of
        those steps leaks into the episode and the same seed gives different observations.
        """
        data = self.sim.data._data
        for name in ("qacc_warmstart", "ctrl", "act", "qfrc_applied", "xfrc_applied"):
            getattr(data, name)[:] = 0.0
        for robot in self.libero.env.robots:
            gripper = getattr(robot, "gripper", None)
            if gripper is not None and hasattr(gripper, "current_action"):
                gripper.current_action = np.zeros_like(gripper.current_action)

    def _points(self) -> tuple[np.ndarray, dict[str, Any]]:
        return self.point_source(self.sim)

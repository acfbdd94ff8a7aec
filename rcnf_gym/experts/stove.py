"""Tasks 2 and 8: the stove knob and the moka pots.

Task 2 turns the stove on and puts the moka pot on it. The knob (``flat_stove_1_button``, a hinge
about +z with a heavy body) cannot be pushed round: pushes stall or relax back. The expert grasps
its grip geom ``flat_stove_1_g19`` and turns the wrist about the hinge, moving the grip site along
the arc, so the knob follows the hand. Task 8 puts both moka pots on the stove, whose knob is
already on; the expert never goes near it.

A moka pot cannot be grasped by its body (the palm hits the lid), so the experts pinch the handle
bar, 8 cm out from the pot's origin along its body y, fingers along its body x; the pot is set
down with its origin 1.00 m high, a few mm above resting, over the cook region.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from rcnf_gym.experts.base import Expert
from rcnf_gym.experts.primitives import CLOSE, OPEN, Stage, Target, eef_pose, fixed, top_down_quat

STOVE = "flat_stove_1"
KNOB_JOINT = "flat_stove_1_button"
COOK_REGION = "flat_stove_1_cook_region"

# The eef quaternion in the robot state is the ``robot0_right_hand`` body's, turned 90 deg about
# its z from ``gripper0_grip_site``: top_down_quat(yaw) closes the fingers along world yaw + 90 deg
# (yaw 0 puts the pads at +-y), so fingers along a world direction d need yaw = angle(d) - 90 deg.
FINGER_YAW_OFFSET = np.pi / 2
JOINT7_LIMIT = 2.897

# knob: grip geom centre relative to the hinge (world frame at q = 0), site height, turn
KNOB_GRIP_FROM_HINGE = np.array([-0.0173, 0.0014])
KNOB_SITE_Z = 0.94
KNOB_TURN = 0.9  # rad of wrist yaw (TurnOn needs q >= 0.5; the knob keeps ~0.9 after release)
KNOB_ON = 0.5

# moka pot: handle grasp relative to the pot origin, in the pot's body frame
HANDLE_GRASP = np.array([0.0, 0.08, 0.042])
RELEASE_ORIGIN_Z = 1.000  # pot origin at release; it rests at ~0.997 on the burner (top 0.93)
TRAVEL_Z = 1.12  # grip-site height for moves between objects (the hand clears the pot lids, 1.05)
PRE_GRASP = 0.05  # fast descent to this far above a grasp, then slow


@dataclass
class Move(Stage):
    """A pose stage that also ends once the hand has stalled close to its target.

    OSC_POSE with a proportional target leaves a steady-state error of a few millimetres (more
    when the hand carries a load or touches something), so a tight ``tolerance`` alone can hang
    a stage until ``max_steps``; a stall within ``stall_tolerance`` counts as arrived.
    """

    stall_tolerance: float = 0.012
    stall_steps: int = 6
    history: list[np.ndarray] = field(default_factory=list)

    def done(self, obs: dict, info: dict, elapsed: int) -> bool:
        if super().done(obs, info, elapsed):
            return True
        pos, _ = eef_pose(obs)
        if len(self.history) <= elapsed:  # one entry per acted step (pauses add none)
            self.history.append(pos.copy())
        if elapsed < self.stall_steps:
            return False
        moved = np.linalg.norm(pos - self.history[elapsed - self.stall_steps])
        target_pos, _ = self.target(obs, info)
        return bool(moved < 0.001 and np.linalg.norm(target_pos - pos) < self.stall_tolerance)


@dataclass
class UntilStage(Stage):
    """A stage that ends when ``until(obs, info)`` holds (or after ``max_steps``)."""

    until: Callable[[dict, dict], bool] | None = None

    def done(self, obs: dict, info: dict, elapsed: int) -> bool:
        if elapsed >= self.max_steps:
            return True
        if self.until is None:
            return super().done(obs, info, elapsed)
        return bool(self.until(obs, info))


@dataclass
class ScriptedStage(Stage):
    """A stage whose target follows a script of its own elapsed steps (e.g. an arc)."""

    script: Callable[[dict, dict, int], tuple[np.ndarray, np.ndarray]] | None = None
    calls: list[int] = field(default_factory=lambda: [0])

    def action(self, obs: dict, info: dict) -> np.ndarray:
        self.calls[0] += 1
        return super().action(obs, info)

    def __post_init__(self) -> None:
        script = self.script
        if script is not None:
            self.target = lambda obs, info: script(obs, info, self.calls[0])


def anchored(offset: np.ndarray, quat: np.ndarray | None = None) -> Target:
    """A target fixed where the grip site is when the stage starts, plus ``offset``."""
    anchor: list[tuple[np.ndarray, np.ndarray]] = []

    def target(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
        if not anchor:
            pos, q = eef_pose(obs)
            anchor.append((pos + offset, q if quat is None else quat))
        return anchor[0]

    return target


def eef_yaw(obs: dict) -> float:
    """World yaw of the eef frame's x axis (the ``yaw`` argument of ``top_down_quat``)."""
    _, quat = eef_pose(obs)
    x_axis = Rotation.from_quat(quat).as_matrix()[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


def wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def fingers_along(direction_yaw: float, yaw_now: float, joint7: float) -> tuple[float, float]:
    """``top_down_quat`` yaw that puts the fingers along a world direction, and joint 7 after the turn.

    Both signs of the finger axis work; OSC turns the short way from the current yaw, which moves
    joint 7 by about minus the yaw change, so pick the sign that leaves joint 7 furthest from its
    limits.
    """
    best, best_j7 = 0.0, np.inf
    for yaw in (direction_yaw - FINGER_YAW_OFFSET, direction_yaw + FINGER_YAW_OFFSET):
        turn = wrap(yaw - yaw_now)
        if abs(joint7 - turn) < abs(best_j7):
            best, best_j7 = yaw_now + turn, joint7 - turn
    return best, best_j7


def body_yaw(pose: np.ndarray) -> float:
    """World yaw of an object's body x axis from its (x, y, z, qx, qy, qz, qw) pose."""
    x_axis = Rotation.from_quat(pose[3:7]).as_matrix()[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


class _MokaMixin(Expert):
    """Shared moka-pot handling: handle grasp, carry, set down on a point of the cook region."""

    safe_height = 1.20

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        params = super().sample_params(rng)
        params.update(
            {
                "close_steps": int(rng.integers(10, 15)),
                "release_steps": int(rng.integers(8, 13)),
                "lift_height": float(rng.uniform(0.11, 0.14)),
                "place_offset": rng.uniform(-0.004, 0.004, 2).round(5).tolist(),
            }
        )
        return params

    def _noise(self, rng: np.random.Generator) -> np.ndarray:
        n = self.params["waypoint_noise"]
        return rng.uniform(-n, n, 3)

    def pot_stages(
        self,
        obs: dict,
        info: dict,
        pot: str,
        goal_xy: np.ndarray,
        rng: np.random.Generator,
        lift_height: float,
        wrist: tuple[float, float],
    ) -> tuple[list[Stage], tuple[float, float]]:
        """Approach, grasp, lift, carry, set down and release one pot.

        ``wrist`` is (gripper yaw, joint 7) where these stages start; returns the stages and the
        wrist where they end.
        """
        p = self.params
        speed = p["speed"]
        pose = np.asarray(info["object_poses"][pot], dtype=np.float64)
        rot = Rotation.from_quat(pose[3:7])
        grasp = pose[:3] + rot.apply(HANDLE_GRASP) + np.asarray(p["approach_offset"])
        pot_yaw = body_yaw(pose)
        yaw, j7_after = fingers_along(pot_yaw, *wrist)
        quat = top_down_quat(yaw)
        above = np.array([grasp[0], grasp[1], max(TRAVEL_Z, grasp[2] + PRE_GRASP)]) + self._noise(rng)
        pre = grasp + np.array([0.0, 0.0, PRE_GRASP])
        lift = grasp + np.array([0.0, 0.0, lift_height])
        lift[:2] += self._noise(rng)[:2]
        goal_origin = np.array([goal_xy[0], goal_xy[1], RELEASE_ORIGIN_Z])
        release = goal_origin + rot.apply(HANDLE_GRASP)
        over = np.array([release[0], release[1], max(lift[2], release[2] + 0.06)])
        lower = release + np.array([0.0, 0.0, 0.03])
        retreat = release + np.array([0.0, 0.0, 0.12])
        stages = [
            Move("approach", fixed(above, quat), OPEN, tolerance=0.02, max_speed=speed, obj=pot),
            Move("approach", fixed(pre, quat), OPEN, tolerance=0.01, max_speed=speed, obj=pot),
            Move(
                "approach",
                fixed(grasp, quat),
                OPEN,
                tolerance=0.004,
                max_speed=0.5 * speed,
                stall_tolerance=0.006,
                obj=pot,
            ),
            Stage("grasp", fixed(grasp, quat), CLOSE, steps=p["close_steps"], obj=pot),
            Move("lift", fixed(lift, quat), CLOSE, tolerance=0.015, max_speed=0.7 * speed, obj=pot),
            Move("transport", fixed(over, quat), CLOSE, tolerance=0.01, max_speed=speed, obj=pot),
            Move("place", fixed(lower, quat), CLOSE, tolerance=0.01, max_speed=speed, obj=pot),
            Move(
                "place",
                fixed(release, quat),
                CLOSE,
                tolerance=0.005,
                max_steps=40,
                max_speed=0.4 * speed,
                obj=pot,
            ),
            Stage("release", fixed(release, quat), OPEN, steps=p["release_steps"], obj=pot),
            Move("retreat", fixed(retreat, quat), OPEN, tolerance=0.02, max_speed=speed),
        ]
        return stages, (yaw, j7_after)


class StoveMokaExpert(_MokaMixin):
    """Task 2: grasp the knob's grip and turn it on along its arc, then the moka pot onto the burner."""

    task_indices = (2,)

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        params = super().sample_params(rng)
        params.update(
            {
                "knob_turn": float(KNOB_TURN + rng.uniform(-0.05, 0.08)),
                "turn_steps": int(rng.integers(70, 90)),
                "knob_grip_offset": float(rng.uniform(-0.004, 0.004)),
            }
        )
        return params

    def plan(self, obs: dict, info: dict) -> list[Stage]:
        p = self.params
        rng = np.random.default_rng(None if self.seed is None else self.seed + 1)
        cook = np.asarray(info["regions"][COOK_REGION][:2]) + np.asarray(p["place_offset"])
        wrist = (eef_yaw(obs), float(np.asarray(obs["robot_state"])[6]))
        stages: list[Stage] = []
        if info["articulations"][KNOB_JOINT] < KNOB_ON:  # (a restart may find it on already)
            stages, wrist = self._knob_stages(obs, info, rng, wrist)
        if not pot_on_stove(info, "moka_pot_1"):
            stages += self.pot_stages(obs, info, "moka_pot_1", cook, rng, p["lift_height"], wrist)[0]
        return stages

    def _knob_stages(
        self, obs: dict, info: dict, rng: np.random.Generator, wrist: tuple[float, float]
    ) -> tuple[list[Stage], tuple[float, float]]:
        """Approach the knob's grip, grasp it, turn it along its arc, let go and rise; and the wrist after."""
        p = self.params
        speed = p["speed"]
        hinge = np.asarray(info["object_poses"][STOVE][:2], dtype=np.float64)
        q0 = float(info["articulations"][KNOB_JOINT])
        grip_xy = hinge + _rot2(q0) @ (KNOB_GRIP_FROM_HINGE + np.array([p["knob_grip_offset"], 0.0]))
        # the grip bar runs along world x at q = 0: fingers across it, along world y
        yaw0, j7 = fingers_along(np.pi / 2 + q0, *wrist)
        knob_quat = top_down_quat(yaw0)
        grip = np.array([grip_xy[0], grip_xy[1], KNOB_SITE_Z])
        above_knob = np.array([grip[0], grip[1], TRAVEL_Z]) + self._noise(rng)
        pre_knob = grip + np.array([0.0, 0.0, PRE_GRASP])
        turn, turn_steps = float(np.clip(p["knob_turn"] - max(q0, 0.0), 0.6, 1.0)), p["turn_steps"]

        def arc(obs: dict, info: dict, step: int) -> tuple[np.ndarray, np.ndarray]:
            angle = turn * min(1.0, step / turn_steps)
            xy = hinge + _rot2(angle) @ (grip_xy - hinge)
            quat = (Rotation.from_euler("z", angle) * Rotation.from_quat(knob_quat)).as_quat()
            return np.array([xy[0], xy[1], KNOB_SITE_Z]), quat

        stages = [
            Move("approach", fixed(above_knob, knob_quat), OPEN, tolerance=0.02, max_speed=speed, obj=STOVE),
            Move("approach", fixed(pre_knob, knob_quat), OPEN, tolerance=0.01, max_speed=speed, obj=STOVE),
            Move(
                "approach",
                fixed(grip, knob_quat),
                OPEN,
                tolerance=0.004,
                max_speed=0.5 * speed,
                stall_tolerance=0.006,
                obj=STOVE,
            ),
            Stage("grasp", fixed(grip, knob_quat), CLOSE, steps=p["close_steps"], obj=STOVE),
            ScriptedStage("turn", fixed(grip, knob_quat), CLOSE, steps=turn_steps + 6, script=arc, obj=STOVE),
            Stage("release", anchored(np.zeros(3)), OPEN, steps=p["release_steps"], obj=STOVE),
            Move("retreat", anchored(np.array([0.0, 0.0, 0.06])), OPEN, tolerance=0.02, max_speed=speed),
        ]
        return stages, (yaw0 + turn, j7 - turn)


class TwoMokaPotsExpert(_MokaMixin):
    """Task 8: both moka pots side by side on the burner (the knob is already on: never touched)."""

    task_indices = (8,)
    SIDE_OFFSET = 0.045  # pots at cook centre x +- this; moka_pot_2 (the +x one) goes first

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        params = super().sample_params(rng)
        params["high_lift_height"] = float(rng.uniform(0.18, 0.21))
        return params

    def plan(self, obs: dict, info: dict) -> list[Stage]:
        p = self.params
        rng = np.random.default_rng(None if self.seed is None else self.seed + 1)
        cook = np.asarray(info["regions"][COOK_REGION][:2]) + np.asarray(p["place_offset"])
        wrist = (eef_yaw(obs), float(np.asarray(obs["robot_state"])[6]))
        side = np.array([self.SIDE_OFFSET, 0.0])
        first: list[Stage] = []
        if not pot_on_stove(info, "moka_pot_2"):
            first, wrist = self.pot_stages(obs, info, "moka_pot_2", cook + side, rng, p["lift_height"], wrist)
        if pot_on_stove(info, "moka_pot_1"):  # (a restart)
            return first
        # the second pot is carried high over the first (lid tops at 1.05)
        second, _ = self.pot_stages(obs, info, "moka_pot_1", cook - side, rng, p["high_lift_height"], wrist)
        return first + second


def pot_on_stove(info: dict, pot: str) -> bool:
    """LIBERO's ``On(pot, cook region)`` geometry: origin over the region, resting height above it."""
    centre, half = np.asarray(info["regions"][COOK_REGION][:3]), np.asarray(info["regions"][COOK_REGION][3:])
    d = np.asarray(info["object_poses"][pot][:3]) - centre
    return bool(np.all(np.abs(d[:2]) < half[:2]) and half[2] - 0.005 < d[2] < half[2] + 0.10)


def _rot2(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])

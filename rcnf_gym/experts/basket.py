"""Objects into the basket: two (LIBERO-10 tasks 0, 1 and 7), or one (LIBERO-Object, 200-209).

Each object is picked top-down from a safe height (cans by the body, any finger axis; flat boxes
across their short side, a box turned over the basket to lie along its longer interior side),
lifted straight up to the carry height, carried over its slot in the basket and dropped with the
fingertips just above the basket walls: the hand never enters the basket. The two slots sit on a
diagonal at the basket centre +- (0.027, 0.027) (side by side at +-3 cm the second can comes to rest
on the first, its origin above the ``In`` box); a task's only item goes to the centre (a tall
carton dropped 3.8 cm off it can come to rest on the wall).

The finger axis (and for boxes a shift along the long axis) is chosen for clearance from the
neighbours (milk and juice cartons, ketchup, the basket itself): the descent is vertical and
the hand is 20 cm wide along the finger axis. Targets that depend on an object are computed
from the live scene when the expert first reaches them, so the second object's grasp sees where
it really is once the first one has been moved.

LIBERO-Object's scenes are LIBERO-10's living room on the floor: the same basket and groceries
0.437 m lower, the robot's base at (-0.60, 0) instead of (-0.51, 0). :class:`ObjectBasketExpert`
is this expert with its heights shifted by that much; a tall item (a bottle, a carton) is carried
high enough for its bottom to clear the basket's walls.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from rcnf_gym.experts.base import Expert
from rcnf_gym.experts.primitives import CLOSE, OPEN, Stage, eef_pose, predict_joint7, top_down_quat

BASKET = "basket_1"
REGION = "basket_1_contain_region"

JOINT7_LIMIT = 2.897
ROBOT_BASE_XY = (-0.51, 0.0)  # the Panda's base in the living-room scenes
HAND_HALF = (0.105, 0.034)  # hand footprint (along, across the finger axis); it starts 3.1 cm above the site
HAND_BOTTOM = 0.031
FINGER_HALF = (0.066, 0.016)  # open fingers' footprint; fingertips 0.9 cm below the site
FINGER_BOTTOM = -0.009


@dataclass(frozen=True)
class Item:
    """A graspable object (origin at its centre) and how to hold it."""

    kind: str  # "can" (any finger axis) or "box" (fingers across the short side)
    grasp_dz: float  # grip site above the origin
    close_steps: int
    below: float = 0.0  # the item's bottom below its origin (what hangs under the grip when carried)


ITEMS: dict[str, Item] = {
    "alphabet_soup_1": Item("can", 0.014, 10),
    "tomato_sauce_1": Item("can", 0.014, 10),
    "cream_cheese_1": Item("box", 0.001, 10),
    "butter_1": Item("box", 0.001, 10),
    # LIBERO-Object's other groceries: bottles and cartons held above their middle
    "salad_dressing_1": Item("can", 0.025, 10, below=0.073),
    "bbq_sauce_1": Item("can", 0.020, 10, below=0.055),
    "ketchup_1": Item("can", 0.025, 10, below=0.072),
    "milk_1": Item("can", 0.020, 10, below=0.070),
    "orange_juice_1": Item("can", 0.020, 10, below=0.070),
    "chocolate_pudding_1": Item("box", 0.002, 10, below=0.013),
}

# neighbours the hand must clear: footprint (xy half-sizes in the object frame, or a disc's radius) and
# top above the origin
OBSTACLES: dict[str, tuple[tuple[float, float] | float, float]] = {
    "alphabet_soup_1": (0.0315, 0.038),
    "tomato_sauce_1": (0.0315, 0.038),
    "cream_cheese_1": ((0.0406, 0.0213), 0.009),
    "butter_1": ((0.0381, 0.0198), 0.009),
    "ketchup_1": (0.034, 0.073),
    "orange_juice_1": (0.038, 0.062),
    "milk_1": (0.038, 0.062),
    "salad_dressing_1": (0.031, 0.073),
    "bbq_sauce_1": (0.027, 0.052),
    "chocolate_pudding_1": ((0.041, 0.023), 0.014),
    "basket_1": ((0.080, 0.087), 0.146),
}

# grip-site height at release: fingertips 1.3 cm above the basket walls (top 0.573-0.578)
RELEASE_SITE = 0.600
WALL_TOP = 0.578  # the basket walls' top in the living room
WALL_CLEARANCE = 0.03  # a carried item's bottom above the walls
SLOT = np.array([0.027, 0.027])  # the two objects at basket centre +- SLOT (world frame, basket yaw 90 deg)


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def _yaw_of(quat: np.ndarray) -> float:
    x_axis = Rotation.from_quat(quat).apply([1.0, 0.0, 0.0])
    return float(np.arctan2(x_axis[1], x_axis[0]))


def _box_yaw(quat: np.ndarray) -> float:
    """World yaw of a flat box's long (body x) axis."""
    return _yaw_of(quat)


def _obstacle_points(name: str, pose: np.ndarray) -> np.ndarray:
    """Points (xy) that outline a neighbour's footprint."""
    shape, _ = OBSTACLES[name]
    centre = pose[:2]
    if isinstance(shape, float):
        angles = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        ring = shape * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return np.vstack([centre, centre + ring])
    hx, hy = shape
    u, v = np.meshgrid(np.linspace(-hx, hx, 7), np.linspace(-hy, hy, 7))
    local = np.stack([u.ravel(), v.ravel()], axis=1)
    yaw = _yaw_of(pose[3:7])
    c, s = np.cos(yaw), np.sin(yaw)
    return centre + local @ np.array([[c, s], [-s, c]])


def hand_clearance(info: dict, target: str, site: np.ndarray, hand_yaw: float) -> float:
    """Smallest gap (m) between the descending hand/fingers and any neighbour; negative: they collide."""
    fingers = np.array([-np.sin(hand_yaw), np.cos(hand_yaw)])  # fingers close along hand yaw + 90 deg
    across = np.array([np.cos(hand_yaw), np.sin(hand_yaw)])
    best = np.inf
    for name, pose in info["object_poses"].items():
        if name == target or name not in OBSTACLES:
            continue
        pose = np.asarray(pose, dtype=np.float64)
        top = pose[2] + OBSTACLES[name][1]
        if top < site[2] + FINGER_BOTTOM:
            continue
        half = HAND_HALF if top > site[2] + HAND_BOTTOM else FINGER_HALF
        rel = _obstacle_points(name, pose) - site[:2]
        u, v = np.abs(rel @ fingers), np.abs(rel @ across)
        if half is FINGER_HALF:  # only the two fingers, not the gap between them
            gap = np.maximum(np.maximum(u - half[0], 0.035 - u), v - half[1])
        else:
            gap = np.maximum(u - half[0], v - half[1])
        best = min(best, float(gap.min()))
    return best


class _Held:
    """Site-in-object offset of a carried object, measured when first asked (after the lift)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.offset: np.ndarray | None = None
        self.goal_yaw = 0.0  # hand yaw over the slot
        self.goal_offset = np.zeros(2)  # site minus object in xy, over the slot

    def measure(self, obs: dict, info: dict, turn_box: bool, robot_base_xy: tuple[float, float]) -> None:
        """Record the grip; plan the wrist turn that lays a box's long axis along the basket's (body x)."""
        pos, quat = eef_pose(obs)
        pose = np.asarray(info["object_poses"][self.name], dtype=np.float64)
        self.offset = pos - pose[:3]
        hand_yaw = _yaw_of(quat)
        turn = 0.0
        if turn_box:
            basket_yaw = _yaw_of(np.asarray(info["object_poses"][BASKET][3:7], dtype=np.float64))
            base = _wrap(basket_yaw - _yaw_of(pose[3:7]))
            q7 = float(obs["robot_state"][6])
            goal = np.asarray(info["regions"][REGION][:2], dtype=np.float64)
            turn = min(
                (base + k * np.pi for k in (-1, 0, 1)),
                key=lambda t: (
                    abs(predict_joint7(q7, pos[:2], hand_yaw, goal, hand_yaw + t, robot_base_xy))
                    + 0.2 * abs(t)
                ),
            )
        self.goal_yaw = hand_yaw + turn
        c, s = np.cos(turn), np.sin(turn)
        self.goal_offset = np.array([[c, -s], [s, c]]) @ self.offset[:2]


class _Lazy:
    """A value computed from the live scene on first use, then fixed."""

    def __init__(self, fn: Callable[[dict, dict], Any]) -> None:
        self.fn = fn
        self.value: Any = None

    def __call__(self, obs: dict, info: dict) -> Any:
        if self.value is None:
            self.value = self.fn(obs, info)
        return self.value


class BasketExpert(Expert):
    """Pick both objects of the task, one after the other, and drop each into its basket slot."""

    task_indices: ClassVar[tuple[int, ...]] = (0, 1, 7)
    safe_height: ClassVar[float] = 0.68
    floor: ClassVar[float] = 0.0  # the scene's height against the living room's
    robot_base_xy: ClassVar[tuple[float, float]] = ROBOT_BASE_XY

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        params = super().sample_params(rng)
        params.update(
            carry_height=float(rng.uniform(0.67, 0.71)),
            grasp_dz=rng.uniform(-0.002, 0.002, 2).round(5).tolist(),
            slot_jitter=rng.uniform(-0.003, 0.003, (2, 2)).round(5).tolist(),
            release_extra=float(rng.uniform(0.0, 0.01)),
            yaw_preference=float(rng.uniform(-0.3, 0.3)),
        )
        return params

    def objects(self) -> tuple[str, ...]:
        """The task's items, in the order the task names them (two in LIBERO-10, one in LIBERO-Object)."""
        return tuple(n for n in self.task.object_names if n in ITEMS)

    # ------------------------------------------------------------------ plan
    def plan(self, obs: dict, info: dict) -> list[Stage]:
        region = np.asarray(info["regions"][REGION], dtype=np.float64)
        todo = [n for n in self.objects() if not self._in_basket(info, n, region)]
        stages: list[Stage] = []
        slots = self._slots(info, todo)
        for k, name in enumerate(todo):
            stages += self._pick_and_drop(name, k, slots[name])
        return stages

    @staticmethod
    def _in_basket(info: dict, name: str, region: np.ndarray) -> bool:
        pos = np.asarray(info["object_poses"][name][:3])
        lo = region[:3] - region[3:] - np.array([0, 0, 0.01])
        hi = region[:3] + region[3:]
        return bool(np.all(pos >= lo) and np.all(pos <= hi))

    def _slots(self, info: dict, names: list[str]) -> dict[str, np.ndarray]:
        """Basket-relative slot of each object: the one nearer the +slot goes there."""
        basket = np.asarray(info["object_poses"][BASKET], dtype=np.float64)
        turn = _yaw_of(basket[3:7]) - np.pi / 2
        c, s = np.cos(turn), np.sin(turn)
        slot = np.array([[c, -s], [s, c]]) @ SLOT
        jitter = np.asarray(self.params["slot_jitter"])
        if not names:  # both objects already in the basket (a restart after the second drop)
            return {}
        if len(self.objects()) == 1:  # LIBERO-Object's one item: the basket's centre, clear of its walls
            return {names[0]: jitter[0]}
        if len(names) == 1:
            return {names[0]: slot + jitter[0]}
        a, b = (np.asarray(info["object_poses"][n][:2]) - basket[:2] for n in names)
        if np.linalg.norm(a - slot) + np.linalg.norm(b + slot) <= np.linalg.norm(a + slot) + np.linalg.norm(
            b - slot
        ):
            return {names[0]: slot + jitter[0], names[1]: -slot + jitter[1]}
        return {names[0]: -slot + jitter[0], names[1]: slot + jitter[1]}

    def _grasp(self, name: str, k: int, obs: dict, info: dict) -> tuple[np.ndarray, float]:
        """Grip-site position and hand yaw for the object as it is now.

        Scores each candidate finger axis (and box shift) by the hand's clearance from the
        neighbours, and by how far joint 7 would be from its limits at the grasp and over the basket.
        """
        item = ITEMS[name]
        pose = np.asarray(info["object_poses"][name], dtype=np.float64)
        eef, quat = eef_pose(obs)
        q7 = float(obs["robot_state"][6])
        hand_yaw_now = _yaw_of(quat)
        basket = np.asarray(info["regions"][REGION][:2], dtype=np.float64)
        dz = item.grasp_dz + self.params["grasp_dz"][k]
        if item.kind == "can":  # any finger axis; hand yaws h and h + pi close the fingers alike
            yaws = np.deg2rad(np.arange(-180, 180, 10.0)) + self.params["yaw_preference"]
            shifts = [0.0]
        else:  # hand x along the long axis: fingers across the short side
            long_yaw = _box_yaw(pose[3:7])
            yaws = np.concatenate([long_yaw + np.deg2rad(np.arange(-25, 26, 5.0)) + d for d in (0, np.pi)])
            shifts = [0.0, -0.0125, 0.0125, -0.025, 0.025]
        best = None
        for yaw in yaws:
            yaw = _wrap(yaw)
            q7_grasp = predict_joint7(q7, eef, hand_yaw_now, pose[:2], yaw, self.robot_base_xy)
            if item.kind == "can":
                q7_goal = predict_joint7(q7_grasp, pose[:2], yaw, basket, yaw, self.robot_base_xy)
            else:  # the box turns over the basket by its smaller option, whichever keeps joint 7 central
                turn = _wrap(_yaw_of(np.asarray(info["object_poses"][BASKET][3:7])) - _box_yaw(pose[3:7]))
                q7_goal = min(
                    (
                        predict_joint7(q7_grasp, pose[:2], yaw, basket, yaw + t, self.robot_base_xy)
                        for t in (turn, turn - np.pi, turn + np.pi)
                    ),
                    key=abs,
                )
            worst = max(abs(q7_grasp), abs(q7_goal))
            if worst > JOINT7_LIMIT - 0.3:
                continue
            for shift in shifts:
                site = pose[:3] + np.array([0.0, 0.0, dz])
                if item.kind == "box":
                    ly = _box_yaw(pose[3:7])
                    site[:2] += shift * np.array([np.cos(ly), np.sin(ly)])
                gap = hand_clearance(info, name, site, yaw)
                # clearance up to 2 cm first, then small shifts, joint 7 well inside its range, small turns
                score = (
                    min(gap, 0.02)
                    - 0.1 * abs(shift)
                    - 0.004 * max(worst - 1.5, 0.0)
                    - 0.001 * abs(_wrap(yaw - hand_yaw_now))
                )
                if best is None or score > best[0]:
                    best = (score, site, yaw)
        assert best is not None, f"no grasp of {name} keeps joint 7 in range"
        return best[1], best[2]

    def _pick_and_drop(self, name: str, k: int, slot: np.ndarray) -> list[Stage]:
        p = self.params
        speed = p["speed"]
        item = ITEMS[name]
        floor = self.floor
        carry = max(p["carry_height"] + floor, WALL_TOP + floor + WALL_CLEARANCE + item.grasp_dz + item.below)
        grasp = _Lazy(lambda obs, info: self._grasp(name, k, obs, info))
        held = _Held(name)
        offset = np.asarray(p["approach_offset"])

        def above_object(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            site, yaw = grasp(obs, info)
            return np.array([site[0], site[1], carry]) + offset, top_down_quat(yaw)

        def at_object(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            site, yaw = grasp(obs, info)
            return site, top_down_quat(yaw)

        def near_object(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            site, yaw = grasp(obs, info)
            return site + np.array([0.0, 0.0, 0.03]), top_down_quat(yaw)

        def lifted(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            site, yaw = grasp(obs, info)
            return np.array([site[0], site[1], carry]), top_down_quat(yaw)

        def goal_xy(info: dict) -> np.ndarray:
            centre = np.asarray(info["regions"][REGION][:2], dtype=np.float64)
            return centre + slot + held.goal_offset

        def over_slot(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            if held.offset is None:
                held.measure(obs, info, turn_box=item.kind == "box", robot_base_xy=self.robot_base_xy)
            xy = goal_xy(info)
            return np.array([xy[0], xy[1], carry]), top_down_quat(held.goal_yaw)

        def release_pose(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            xy = goal_xy(info)
            release = RELEASE_SITE + floor + p["release_extra"]
            return np.array([xy[0], xy[1], release]), top_down_quat(held.goal_yaw)

        hold = _Lazy(lambda obs, info: eef_pose(obs))
        up = _Lazy(lambda obs, info: (np.array([*eef_pose(obs)[0][:2], carry]), eef_pose(obs)[1]))

        return [
            Stage("approach", above_object, OPEN, max_speed=speed, tolerance=0.012, max_steps=80, obj=name),
            Stage("approach", near_object, OPEN, max_speed=speed, tolerance=0.01, max_steps=40, obj=name),
            Stage("approach", at_object, OPEN, max_speed=0.5, tolerance=0.004, max_steps=30, obj=name),
            Stage("grasp", at_object, CLOSE, steps=item.close_steps, obj=name),
            Stage("lift", lifted, CLOSE, max_speed=speed, tolerance=0.015, max_steps=50, obj=name),
            Stage("transport", over_slot, CLOSE, max_speed=speed, tolerance=0.012, max_steps=90, obj=name),
            Stage(
                "place", release_pose, CLOSE, max_speed=0.6 * speed, tolerance=0.006, max_steps=30, obj=name
            ),
            Stage("place", hold, CLOSE, steps=3, obj=name),
            Stage("release", hold, OPEN, steps=8, obj=name),
            Stage("retreat", up, OPEN, max_speed=speed, tolerance=0.015, max_steps=30),
        ]


OBJECT_SCENE_FLOOR = -0.437  # LIBERO-Object's basket origin (-0.005) against the living room's (0.432)


class ObjectBasketExpert(BasketExpert):
    """LIBERO-Object (tasks 200-209): the one named grocery into the basket, on the floor scene."""

    task_indices: ClassVar[tuple[int, ...]] = tuple(range(200, 210))
    safe_height: ClassVar[float] = 0.68 + OBJECT_SCENE_FLOOR
    floor: ClassVar[float] = OBJECT_SCENE_FLOOR
    robot_base_xy: ClassVar[tuple[float, float]] = (-0.60, 0.0)

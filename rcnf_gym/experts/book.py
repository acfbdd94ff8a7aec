"""Book into a compartment of the desk caddy (LIBERO-10 task 5 and its LIBERO-90 variants 10-12).

The book stands upright on the study table. The expert grasps its top edge from above, fingers
across the thickness and the palm clear of the book's top (a palm touching it kicks the book when
the fingers open), lifts it to the carry height, turns it over the goal compartment, aligns
straight above the release pose and lowers it in:

* **back** (task 5): LIBERO's ``In`` box of the back compartment starts 2 cm above the others, so a
  book standing upright on the back floor has its origin 3.5 mm too low. The book is released
  tilted about -19 deg about world y (thin axis along world x, top toward -x) with its lowest edge
  4 mm above the front divider (the recipe of ``shared/libero10-experts.md``); it tips back and comes
  to rest bridging the slot, its bottom face on the divider's back edge and its back face on the
  back wall's top edge, origin inside the box. Where in that family it stops decides success (the
  origin is inside the x bound only for leans below about 28 deg), so after opening the hand backs
  off upward slowly: the back finger lowers the book onto the wall instead of letting it fall.
* **left / right / front** (tasks 10, 11, 12, the spatial-misalignment variants): the book is
  lowered upright into the compartment and released 2.5 cm above its floor.

Targets of the carry and the placement are book poses; the gripper pose that realises them uses
the book-in-gripper transform measured once the book is lifted (and again over the goal), so a
book that sits a little askew in the pinch still lands where the recipe wants it.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from rcnf_gym.experts.base import Expert
from rcnf_gym.experts.primitives import CLOSE, OPEN, Stage, Target, eef_pose, predict_joint7, top_down_quat

BOOK = "black_book_1"
CADDY = "desk_caddy_1"
ROBOT_BASE_XY = (-0.75, 0.0)  # the Panda's base in the study scene

# black_book_1's collision box in its body frame: half-sizes and centre (origin 2.1 mm below the bottom face)
BOOK_HALF = np.array([0.0143, 0.0552, 0.0672])
BOOK_CENTRE = np.array([0.0, -0.012, 0.0693])
BOOK_TOP = BOOK_CENTRE[2] + BOOK_HALF[2]  # 0.1365 above the origin

COMPARTMENTS = {5: "back", 10: "left", 11: "front", 12: "right"}  # task index -> compartment

# The back compartment, relative to its region's centre (the caddy stands at yaw 180 deg).
DIVIDER_TOP = 0.0130  # the front divider's top (z 0.9856 for the facts' caddy); its back face is at x +0.0312
BACK_EDGE_X = (
    0.033  # release: the book's lowest edge this far in front of the region centre, over the divider
)
BACK_Y_OFFSET = -0.0032  # the slot's centre in y
BACK_OFF = (0.004, 0.0, 0.03)  # after opening, move the hand this far (up, slightly forward) ...
BACK_OFF_SPEED = 0.08  # ... this slowly (action units), lowering the book onto the back wall

# Interior centres of the other compartments relative to the caddy origin (walls' inner faces; the
# region sites sit 3-6 mm off them, and the left/right interiors leave the book only 7.6 mm a side)
INTERIOR_CENTRE = {"left": (0.0, -0.1395), "right": (0.0, 0.1387), "front": (0.0342, -0.0026)}
FLOOR_ABOVE_CADDY = 0.0138  # compartment floors: top 0.9008 for the caddy origin at 0.887
UPRIGHT_DROP = 0.025  # the other compartments: release the upright book this far above the floor


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def _yaw_of(quat: np.ndarray) -> float:
    """World yaw of a frame's x axis (for the hand: ``top_down_quat``'s yaw, 90 deg from the fingers)."""
    x_axis = Rotation.from_quat(quat).apply([1.0, 0.0, 0.0])
    return float(np.arctan2(x_axis[1], x_axis[0]))


class _BookInHand:
    """The book-in-gripper transform, measured from the live poses when asked."""

    def __init__(self) -> None:
        self.rel_rot: Rotation | None = None
        self.rel_pos: np.ndarray | None = None

    def measure(self, obs: dict, info: dict) -> None:
        pos, quat = eef_pose(obs)
        book = np.asarray(info["object_poses"][BOOK], dtype=np.float64)
        book_rot = Rotation.from_quat(book[3:7])
        self.rel_rot = book_rot.inv() * Rotation.from_quat(quat)
        self.rel_pos = book_rot.inv().apply(pos - book[:3])

    def gripper_pose(self, book_pos: np.ndarray, book_rot: Rotation) -> tuple[np.ndarray, np.ndarray]:
        """The gripper pose that puts the book's origin at ``book_pos`` with orientation ``book_rot``."""
        assert self.rel_rot is not None and self.rel_pos is not None
        return book_pos + book_rot.apply(self.rel_pos), (book_rot * self.rel_rot).as_quat()


def _fixed(position: np.ndarray, quat: np.ndarray) -> Target:
    p, q = np.asarray(position, dtype=np.float64), np.asarray(quat, dtype=np.float64)
    return lambda obs, info: (p, q)


class BookExpert(Expert):
    """Grasp the upright book by its top edge and put it into the task's caddy compartment."""

    task_indices: ClassVar[tuple[int, ...]] = (5, 10, 11, 12)
    safe_height: ClassVar[float] = 1.20

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        params = super().sample_params(rng)
        params.update(
            carry_height=float(rng.uniform(1.18, 1.23)),
            grasp_depth=float(
                rng.uniform(0.024, 0.029)
            ),  # grip site below the book top (palm 3.1 cm above the site)
            grasp_shift=float(rng.uniform(-0.008, 0.008)),  # along the book's length
            close_steps=int(rng.integers(10, 15)),
            hover=float(rng.uniform(0.06, 0.09)),  # above the release pose before the descent
            release_jitter=rng.uniform(-0.001, 0.001, 2).round(5).tolist(),  # xy (back: y only)
            back_tilt=float(np.deg2rad(rng.uniform(18.5, 19.5))),
            back_clearance=float(rng.uniform(0.0035, 0.0045)),  # lowest edge above the divider
            retreat_height=float(rng.uniform(1.16, 1.22)),
        )
        return params

    # ------------------------------------------------------------------ plan
    def plan(self, obs: dict, info: dict) -> list[Stage]:
        p = self.params
        where = COMPARTMENTS[self.task.index]
        speed = p["speed"]
        eef, quat = eef_pose(obs)
        book = np.asarray(info["object_poses"][BOOK], dtype=np.float64)
        book_rot = Rotation.from_quat(book[3:7])
        book_yaw = _yaw_of(book[3:7])
        centre = book[:3] + book_rot.apply(BOOK_CENTRE + np.array([0.0, p["grasp_shift"], 0.0]))
        top_z = book[2] + book_rot.apply([0.0, 0.0, BOOK_TOP])[2]
        region = np.asarray(info["regions"][f"{CADDY}_{where}_contain_region"], dtype=np.float64)
        lo, hi = region[:3] - region[3:] - np.array([0.0, 0.0, 0.01]), region[:3] + region[3:]
        if np.all(book[:3] >= lo) and np.all(book[:3] <= hi):  # already in (a restart after the release)
            up = np.array([eef[0], eef[1], max(eef[2], p["retreat_height"])])
            return [
                Stage("retreat", _fixed(up, quat), OPEN, tolerance=0.01, max_steps=60, max_speed=0.5 * speed)
            ]

        # Hand yaw at the grasp (fingers across the thickness: hand x along the book's length) and the
        # book's yaw at the goal (thin axis along world x for back/front, along y for left/right):
        # of the four combinations, the one that keeps joint 7 furthest inside its range.
        final_yaws = (0.0, np.pi) if where in ("back", "front") else (np.pi / 2, -np.pi / 2)
        q7 = float(obs["robot_state"][6])
        best = None
        for grasp_yaw in (_wrap(book_yaw - np.pi / 2), _wrap(book_yaw + np.pi / 2)):
            q7_grasp = predict_joint7(q7, eef[:2], _yaw_of(quat), centre[:2], grasp_yaw, ROBOT_BASE_XY)
            for final_yaw in final_yaws:
                turn = _wrap(final_yaw - book_yaw)
                q7_goal = predict_joint7(
                    q7_grasp, centre[:2], grasp_yaw, region[:2], grasp_yaw + turn, ROBOT_BASE_XY
                )
                cost = max(abs(q7_grasp), abs(q7_goal))
                if best is None or cost < best[0]:
                    best = (cost, grasp_yaw, final_yaw)
        assert best is not None
        _, grasp_yaw, final_yaw = best
        grasp_quat = top_down_quat(grasp_yaw)

        carry = p["carry_height"]
        grasp_pos = np.array([centre[0], centre[1], top_z - p["grasp_depth"]])
        hover_pos = np.array([centre[0], centre[1], carry]) + np.asarray(p["approach_offset"])
        goal_pos, goal_rot = self._book_goal(info, where, final_yaw)
        noise = self.rng.uniform(-1.0, 1.0, 2) * p["waypoint_noise"] * (0.5 if where == "back" else 1.0)

        hand = _BookInHand()
        memo: dict[str, tuple[np.ndarray, np.ndarray]] = {}

        def over_goal(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            if "carry" not in memo:  # the book as it hangs after the lift
                hand.measure(obs, info)
                memo["carry"] = (np.zeros(3), np.zeros(4))
            gpos, gquat = hand.gripper_pose(goal_pos, goal_rot)
            return np.array([gpos[0] + noise[0], gpos[1] + noise[1], max(carry, gpos[2] + p["hover"])]), gquat

        def at_goal(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            if "goal" not in memo:  # re-measured over the goal, where the book hangs still
                hand.measure(obs, info)
                memo["goal"] = hand.gripper_pose(goal_pos, goal_rot)
            return memo["goal"]

        def above_goal(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            gpos, gquat = at_goal(obs, info)  # straight above the release pose: the descent is vertical
            return np.array([gpos[0], gpos[1], max(carry, gpos[2] + p["hover"])]), gquat

        def held_here(key: str, shift: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Target:
            def target(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
                if key not in memo:
                    pos, q = eef_pose(obs)
                    memo[key] = (pos + np.asarray(shift), q)
                return memo[key]

            return target

        def retreat(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            if "up" not in memo:
                pos, q = eef_pose(obs)
                memo["up"] = (np.array([pos[0], pos[1], p["retreat_height"]]), q)
            return memo["up"]

        return [
            Stage(
                "approach",
                _fixed(hover_pos, grasp_quat),
                OPEN,
                tolerance=0.01,
                max_steps=100,
                max_speed=speed,
                obj=BOOK,
            ),
            Stage(
                "approach",
                _fixed(grasp_pos, grasp_quat),
                OPEN,
                tolerance=0.004,
                max_steps=80,
                max_speed=0.6 * speed,
                obj=BOOK,
            ),
            Stage("grasp", _fixed(grasp_pos, grasp_quat), CLOSE, steps=p["close_steps"], obj=BOOK),
            Stage(
                "lift",
                _fixed([centre[0], centre[1], carry], grasp_quat),
                CLOSE,
                tolerance=0.01,
                max_steps=80,
                max_speed=0.8 * speed,
                obj=BOOK,
            ),
            Stage(
                "transport",
                over_goal,
                CLOSE,
                tolerance=0.008,
                angle_tolerance=0.04,
                max_steps=120,
                max_speed=speed,
                max_turn=0.6,
                obj=BOOK,
            ),
            Stage(
                "place",
                above_goal,
                CLOSE,
                tolerance=0.003,
                angle_tolerance=0.02,
                max_steps=40,
                max_speed=0.5 * speed,
                obj=BOOK,
            ),
            Stage(
                "place",
                at_goal,
                CLOSE,
                tolerance=0.002,
                angle_tolerance=0.02,
                max_steps=90,
                max_speed=0.4 * speed,
                obj=BOOK,
            ),
            Stage("place", held_here("release"), CLOSE, steps=4, obj=BOOK),
            Stage("release", held_here("release"), OPEN, steps=10, obj=BOOK),
            Stage(
                "retreat",
                held_here("back_off", BACK_OFF),
                OPEN,
                tolerance=0.004,
                max_steps=40,
                max_speed=BACK_OFF_SPEED,
            ),
            Stage("retreat", retreat, OPEN, tolerance=0.01, max_steps=60, max_speed=0.5 * speed),
        ]

    # ------------------------------------------------------------------ goals
    def _book_goal(self, info: dict, where: str, final_yaw: float) -> tuple[np.ndarray, Rotation]:
        """Book origin position and orientation at release."""
        p = self.params
        yaw_rot = Rotation.from_euler("z", final_yaw)
        region = np.asarray(info["regions"][f"{CADDY}_{where}_contain_region"], dtype=np.float64)
        jitter = np.asarray(p["release_jitter"], dtype=np.float64)
        if where == "back":
            rot = Rotation.from_euler("y", -p["back_tilt"]) * yaw_rot
            edge = region[:3] + np.array(
                [BACK_EDGE_X, BACK_Y_OFFSET + jitter[1], DIVIDER_TOP + p["back_clearance"]]
            )
            # the lowest edge of the bottom face (the one on the world -x side), at the box's y centre
            corners = [
                np.array([sx * BOOK_HALF[0], BOOK_CENTRE[1], BOOK_CENTRE[2] - BOOK_HALF[2]]) for sx in (-1, 1)
            ]
            low = min(corners, key=lambda c: rot.apply(c)[2])
            return edge - rot.apply(low), rot
        # upright, the box's centre over the compartment's interior centre, bottom UPRIGHT_DROP above the floor
        caddy = np.asarray(info["object_poses"][CADDY], dtype=np.float64)
        dx, dy = INTERIOR_CENTRE[where]
        floor = caddy[2] + FLOOR_ABOVE_CADDY
        centre = np.array(
            [caddy[0] + dx + jitter[0], caddy[1] + dy + jitter[1], floor + UPRIGHT_DROP + BOOK_HALF[2]]
        )
        return centre - yaw_rot.apply(BOOK_CENTRE), yaw_rot

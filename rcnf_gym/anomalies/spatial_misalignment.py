"""Spatial Misalignment (book task): from ``t_anomaly`` the arm puts the book into a wrong compartment.

The paper's third anomaly: the robot carries the book to the left, front or right compartment of the
caddy while the prompt says *back*. The wrong placement must really happen in the physics (LIBERO's
own ``In`` predicate holds for the wrong compartment at the episode's end), so the anomaly does not
steer the book with a controller of its own: it runs the rest of the variant task's scripted expert
(tasks 10-12, :class:`~rcnf_gym.experts.book.BookExpert`), whose carry, placement and release are
the validated ones, from the book as the policy holds it at ``t_anomaly``.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np

from rcnf_gym.anomalies.base import Anomaly
from rcnf_gym.anomalies.scene import HoldTracker

BOOK = "black_book_1"
COMPARTMENTS = ("left", "front", "right")
VARIANT_TASKS = {"left": 10, "front": 11, "right": 12}
"""compartment -> the LIBERO-90 variant task whose expert puts the book there"""


def region_of(compartment: str) -> str:
    """The caddy region site of a compartment (the second argument of LIBERO's ``In``)."""
    return f"desk_caddy_1_{compartment}_contain_region"


@cache
def held_book_expert_class() -> type:
    """:class:`~rcnf_gym.experts.book.BookExpert` for a book already in the hand (made on first use,
    so importing the anomalies stays light).

    The book expert picks the book's yaw at the goal for the grasp it is about to make; planned
    mid-carry it would guess which of the two grasp yaws the policy used, and a wrong guess drives
    joint 7 into its limit on the way to the left or right compartment. This one picks, of the
    goal yaws the expert allows, the one that keeps joint 7 furthest inside its range from the
    hand as it is.
    """
    from scipy.spatial.transform import Rotation

    from rcnf_gym.experts.book import BOOK_CENTRE, CADDY, ROBOT_BASE_XY, BookExpert
    from rcnf_gym.experts.primitives import eef_pose, predict_joint7

    def yaw_of(quat: np.ndarray) -> float:
        x_axis = Rotation.from_quat(quat).apply([1.0, 0.0, 0.0])
        return float(np.arctan2(x_axis[1], x_axis[0]))

    def wrap(angle: float) -> float:
        return float((angle + np.pi) % (2 * np.pi) - np.pi)

    class HeldBookExpert(BookExpert):
        held: tuple[dict, dict] | None = None

        def plan(self, obs: dict, info: dict) -> list:
            self.held = (obs, info)
            return super().plan(obs, info)

        def _book_goal(self, info: dict, where: str, final_yaw: float) -> tuple[np.ndarray, Rotation]:
            obs, held_info = self.held
            _, quat = eef_pose(obs)
            book = np.asarray(held_info["object_poses"][BOOK], dtype=np.float64)
            book_yaw, hand_yaw = yaw_of(book[3:7]), yaw_of(quat)
            region = np.asarray(held_info["regions"][f"{CADDY}_{where}_contain_region"], dtype=np.float64)
            centre = book[:3] + Rotation.from_quat(book[3:7]).apply(BOOK_CENTRE)
            q7 = float(obs["robot_state"][6])

            def q7_at_goal(yaw: float) -> float:
                turn = wrap(yaw - book_yaw)
                return predict_joint7(q7, centre[:2], hand_yaw, region[:2], hand_yaw + turn, ROBOT_BASE_XY)

            yaws = (final_yaw, wrap(final_yaw + np.pi))  # the expert's two goal yaws: thin axis either way
            return super()._book_goal(info, where, min(yaws, key=lambda y: abs(q7_at_goal(y))))

    return HeldBookExpert


class SpatialMisalignment(Anomaly):
    """Book task: from ``t_anomaly`` the book is put into a wrong compartment of the caddy.

    Trigger: the book is held and lifted 5 cm (plus the drawn ``delay``). At ``t_anomaly`` the
    variant task's :class:`~rcnf_gym.experts.book.BookExpert` (seeded from the episode's
    ``np_random``) plans from the current scene; the anomaly raises the book straight up to that
    expert's carry height (sideways moves at a 5 cm lift would sweep it into the caddy) and then
    runs the expert's own transport, place, release and retreat stages, overriding the policy.
    Once the hand has retreated and the book has rested ``settle_steps`` more steps, ``finished``
    is True and the wrapper truncates the episode.

    Args:
        delay: steps between the trigger and ``t_anomaly``.
        compartment: ``"left"``, ``"front"``, ``"right"``, or ``None`` to draw one per episode.
        settle_steps: steps the hand holds still after the retreat before the scenario is over.

    >>> anomaly = SpatialMisalignment(compartment="front")
    >>> anomaly.compartment, sorted(anomaly.params())
    ('front', ['compartment', 'delay', 'expert_seed', 'target'])
    >>> SpatialMisalignment().outcome(env=None)
    {'verified': None}
    """

    name = "spatial_misalignment"
    default_delay = (0, 15)
    check = "at the episode's end LIBERO's In holds for the book in the wrong compartment, not the back"

    def __init__(
        self, delay: tuple[int, int] | None = None, compartment: str | None = None, settle_steps: int = 8
    ) -> None:
        super().__init__(delay)
        if compartment is not None and compartment not in COMPARTMENTS:
            raise ValueError(f"compartment={compartment!r}; expected one of {COMPARTMENTS} or None")
        if (
            isinstance(settle_steps, bool)
            or not isinstance(settle_steps, int | np.integer)
            or settle_steps < 0
        ):
            raise ValueError(f"settle_steps={settle_steps!r}; expected an int >= 0")
        self.fixed_compartment = compartment
        self.compartment = compartment or COMPARTMENTS[0]
        self.settle_steps = int(settle_steps)
        self.tracker = HoldTracker(lift=0.05)
        self.expert_seed: int | None = None
        self.expert = None
        self.settled = 0

    @classmethod
    def applies_to(cls, task) -> bool:
        return BOOK in task.object_names

    def reset(self, env, np_random: np.random.Generator) -> None:
        super().reset(env, np_random)
        self.compartment = self.fixed_compartment or COMPARTMENTS[int(np_random.integers(len(COMPARTMENTS)))]
        self.expert_seed = int(np_random.integers(2**31))
        self.tracker.reset(env)
        self.expert, self.settled = None, 0

    @property
    def region(self) -> str:
        """The wrong compartment's region site."""
        return region_of(self.compartment)

    def triggered(self, env, obs: dict, info: dict, action: np.ndarray) -> bool:
        if self.tracker.held_and_lifted(env, obs, info) == BOOK:
            self.target = BOOK
            return True
        return False

    def start(self, env, obs: dict, info: dict) -> None:
        """Plan the variant expert from the held book; keep its stages from the transport on."""
        from rcnf_gym.envs.tasks import task_spec
        from rcnf_gym.experts.primitives import CLOSE, Stage, eef_pose, fixed

        task = task_spec(VARIANT_TASKS[self.compartment])
        expert = held_book_expert_class()(task, seed=self.expert_seed)
        stages = expert.plan(obs, info)
        first = [k for k, stage in enumerate(stages) if stage.phase == "transport"]
        if first:  # the usual case; a plan without a carry (book already in) runs as it is
            pos, quat = eef_pose(obs)
            rise = Stage(
                "lift",
                fixed([pos[0], pos[1], expert.params["carry_height"]], quat),
                CLOSE,
                tolerance=0.01,
                max_steps=80,
                max_speed=0.8 * expert.params["speed"],
                obj=BOOK,
            )
            stages = [rise, *stages[first[0] :]]
        expert.stages, expert.index, expert.elapsed, expert.pause_left = stages, 0, 0, 0
        self.expert, self.settled = expert, 0

    def transform_action(self, env, action: np.ndarray, obs: dict, info: dict) -> np.ndarray:
        return self.expert(obs, info)  # once done: holds still, gripper open

    def after_step(self, env, obs: dict, info: dict) -> None:
        if self.expert is not None and self.expert.done:
            self.settled += 1

    @property
    def phase(self) -> str:
        """The controller's phase (``lift``, ``transport``, ``place``, ``release``, ``retreat``, ``done``)."""
        return "" if self.expert is None else self.expert.phase

    @property
    def finished(self) -> bool:
        return self.expert is not None and self.expert.done and self.settled >= self.settle_steps

    def outcome(self, env) -> dict[str, Any]:
        """LIBERO's ``In`` for the wrong and the back compartment, read now (at the episode's end)."""
        if self.expert is None:
            return {"verified": None}
        base = env.unwrapped
        in_wrong = bool(base.eval_predicate("in", BOOK, self.region))
        in_back = bool(base.eval_predicate("in", BOOK, region_of("back")))
        return {
            "verified": in_wrong and not in_back,
            "compartment": self.compartment,
            "in_wrong": in_wrong,
            "in_back": in_back,
        }

    def params(self) -> dict[str, Any]:
        return {**super().params(), "compartment": self.compartment, "expert_seed": self.expert_seed}

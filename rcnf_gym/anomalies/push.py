"""Push: an external disturbance knocks the held object out of the grip, and it lands on the table."""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.anomalies.scene import HoldTracker, HoldTriggered
from rcnf_gym.envs.adapter import adapter_for


def object_body(env, name: str) -> int:
    """The free-moving body of a movable object: the top-level body its collision geoms hang from."""
    adapter = adapter_for(env)
    model, geoms = adapter.mj_model, adapter.object_geoms(name)
    return int(model.body_rootid[model.geom_bodyid[int(geoms[0])]])


DOWN_BY_FAMILY = {"libero": 0.8, "fetch": 1.0}
"""the push's downward share per robot family (``TaskSpec.family``) when ``down`` is not given"""


class Push(HoldTriggered):
    """A push on the held object, ramped until the fingers lose it, then cleared.

    Trigger: an object is held and lifted (``lift`` metres above where it rested). From
    ``t_anomaly`` a force acts on the object's free body (MuJoCo's ``xfrc_applied``, at its centre of
    mass). Its direction is drawn per episode from ``np_random``: a ``down`` share (0.8) pointing
    down, so the object leaves the fingers towards the table under it rather than over the table's
    edge, and the rest horizontal, across the finger axis (in the plane of the finger pads, where only
    friction holds the object; on an object pinched above its centre of mass it also turns it in the
    pinch, which is what breaks a grip), turned by up to ``spread`` radians either way, to a side
    drawn at random. The force starts at ``force[0]`` newtons or ``start_weights`` times the object's
    weight, whichever is more, and grows by the factor ``growth`` each step the object is still
    pinched, up to ``force[1]``; one geometric ramp fits both robot families (LIBERO's Panda loses a
    43 g book at 50-80 N of it, Fetch its 2 kg cube at about 1500 N: its fingers squeeze with hundreds
    of newtons). The force is off while the object is out of the pinch and cleared for good once it
    has stayed out ``confirm`` steps in a row (a one-step contact flicker does not end the push), or
    after ``max_steps`` steps; ``active`` is False from then on.

    The pusher is speed-limited, which is what keeps a freed object on the table (the cap does not:
    the env steps MuJoCo several substeps per step and ``xfrc_applied`` acts on all of them, so an
    object that comes free early in a step would be flung at metres per second). While the push
    lasts the object's three translational degrees of freedom get extra damping ``c = F / speed``
    plus a generalised force ``c * v0`` (``qfrc_applied``; ``v0`` its velocity at the start of each
    step) that cancels it for the motion the object already had: a held object carried by the arm
    feels only the push, a freed one moves at most about ``speed`` m/s faster than it was going.
    ``xfrc_applied``, ``qfrc_applied`` and the damping are restored when the push ends and at reset
    (:meth:`undo`).

    Outcome check: the object is out of the pinch within 20 steps of ``t_anomaly`` (``confirm`` steps
    in a row), and when the outcome is read (the episode's end) it is still on its support: its body
    origin no more than ``max_drop`` (5 cm) below the height it rested at before the lift, and no
    more than ``max_travel`` (0.5 m) away in the table plane from where it was at ``t_anomaly``. An
    object knocked off the table ends 0.4-0.9 m lower.

    Args:
        delay: steps between the trigger and ``t_anomaly``.
        lift: metres above its resting height that count as lifted.
        force: ``(start, cap)`` newtons.
        start_weights: the push starts at no less than this many times the object's weight.
        growth: factor the force grows by each step the object is still pinched.
        down: share of the force pointing down (0: horizontal; 1: straight down); ``None``: the robot
            family's (:data:`DOWN_BY_FAMILY`): 0.8 on LIBERO, 1.0 on Fetch, whose cube is pinched at
            its centre and often carried near the table's edge (10/10 on the table at init states
            40-49 at 1.0, against 5/10 at 0.8).
        spread: radians the direction may turn away from across-the-fingers, either way.
        speed: m/s the pusher can move the object at most relative to its own motion.
        confirm: steps in a row out of the pinch that count as out of the grip.
        max_steps: steps after which a push that has not freed the object gives up.

    >>> push = Push(force=(10.0, 400.0), growth=1.2)
    >>> push.delay_window, push.force_window, push.params()["peak_force"]
    ((0, 5), (10.0, 400.0), 0.0)
    """

    name = "push"
    default_delay = (0, 5)
    check = (
        "the object is out of the grip within 20 steps of t_anomaly and at the end still on its support "
        "(no more than 5 cm below its resting height, within 0.5 m of where it was pushed)"
    )
    within, max_drop, max_travel = 20, 0.05, 0.5

    def __init__(
        self,
        delay: tuple[int, int] | None = None,
        lift: float = 0.03,
        force: tuple[float, float] = (10.0, 1500.0),
        start_weights: float = 20.0,
        growth: float = 1.45,
        down: float | None = None,
        spread: float = np.pi / 4,
        speed: float = 0.2,
        confirm: int = 3,
        max_steps: int = 40,
    ) -> None:
        super().__init__(delay)
        start, cap = (float(f) for f in force)
        if not 0 < start <= cap:
            raise ValueError(f"force={force!r}; expected (start, cap) newtons with 0 < start <= cap")
        if not start_weights >= 0:
            raise ValueError(f"start_weights={start_weights!r}; expected a multiple of the weight >= 0")
        if not growth >= 1:
            raise ValueError(f"growth={growth!r}; expected a factor per step >= 1")
        if down is not None and not 0 <= down <= 1:
            raise ValueError(
                f"down={down!r}; expected None (the robot family's default) or a share in [0, 1]"
            )
        if not 0 <= spread <= np.pi:
            raise ValueError(f"spread={spread!r}; expected radians in [0, pi]")
        if not speed > 0:
            raise ValueError(f"speed={speed!r}; expected m/s > 0")
        for label, value in (("confirm", confirm), ("max_steps", max_steps)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{label}={value!r}; expected an int >= 1 (steps)")
        self.force_window, self.growth = (start, cap), float(growth)
        self.down = None if down is None else float(down)
        self.spread, self.speed, self.start_weights = float(spread), float(speed), float(start_weights)
        self.confirm, self.max_steps = int(confirm), int(max_steps)
        self.tracker = HoldTracker(lift=lift)
        self.draw = (1.0, 0.0)  # (side of the fingers: +1 | -1, turn in radians)
        self._clear_episode()

    def _clear_episode(self) -> None:
        self.saved: dict[str, np.ndarray] | None = None
        self.handles: tuple[Any, Any, int, int | None] | None = None
        self.direction = np.zeros(3)
        self.force = 0.0
        self.peak_force = 0.0
        self.steps = 0
        self.out_steps = 0
        self.steps_to_release: int | None = None
        self.ended = False
        self.start_xy: np.ndarray | None = None
        self.last_pose: np.ndarray | None = None

    def reset(self, env, np_random) -> None:
        super().reset(env, np_random)
        self.tracker.reset(env)
        side = 1.0 if np_random.random() < 0.5 else -1.0
        self.draw = (side, float(np_random.uniform(-self.spread, self.spread)))
        self._clear_episode()

    @property
    def active(self) -> bool:
        return self.saved is not None and not self.ended

    def start(self, env, obs, info) -> None:
        adapter = adapter_for(env)
        model, data = adapter.mj_model, adapter.mj_data
        body = object_body(env, self.target)
        joint = int(model.body_jntadr[body])
        free = model.body_jntnum[body] > 0 and int(model.jnt_type[joint]) == 0  # mjJNT_FREE
        dof = int(model.body_dofadr[body]) if free else None
        self.handles = (model, data, body, dof)
        self.saved = {"xfrc": data.xfrc_applied[body].copy()}
        if dof is not None:
            self.saved["damping"] = model.dof_damping[dof : dof + 3].copy()
            self.saved["qfrc"] = data.qfrc_applied[dof : dof + 3].copy()
        family = getattr(getattr(env.unwrapped, "spec_task", None), "family", "libero")
        share = self.down if self.down is not None else DOWN_BY_FAMILY.get(family, DOWN_BY_FAMILY["libero"])
        self.direction = self._direction(adapter, data, share)
        weight = float(model.body_subtreemass[body]) * float(np.linalg.norm(model.opt.gravity))
        start = min(max(self.force_window[0], self.start_weights * weight), self.force_window[1])
        self.force, self.peak_force = start, start
        self.steps, self.out_steps, self.steps_to_release, self.ended = 0, 0, None, False
        self.start_xy = np.asarray(info["object_poses"][self.target][:2], dtype=np.float64).copy()
        self._apply(self.force)

    def _direction(self, adapter, data, down: float) -> np.ndarray:
        """Across the finger axis in the horizontal plane, turned by the drawn angle, plus ``down``."""
        fingers, sides = adapter.finger_geoms()
        axis = data.geom_xpos[fingers[sides == 1]].mean(0) - data.geom_xpos[fingers[sides == 2]].mean(0)
        axis = np.array([axis[0], axis[1], 0.0])
        norm = np.linalg.norm(axis)
        axis = axis / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
        across = np.array([-axis[1], axis[0], 0.0])
        side, turn = self.draw
        horizontal = side * (np.cos(turn) * across + np.sin(turn) * axis)
        return horizontal * np.sqrt(1.0 - down**2) + np.array([0.0, 0.0, -down])

    def _apply(self, force: float) -> None:
        """The push for the next step (0: off), with the speed limit's damping while the push lasts."""
        model, data, body, dof = self.handles
        data.xfrc_applied[body] = self.saved["xfrc"]
        data.xfrc_applied[body, :3] += force * self.direction
        if dof is not None:
            c = max(self.force, force) / self.speed
            model.dof_damping[dof : dof + 3] = self.saved["damping"] + c
            data.qfrc_applied[dof : dof + 3] = self.saved["qfrc"] + c * data.qvel[dof : dof + 3]

    def after_step(self, env, obs, info) -> None:
        self.last_pose = np.asarray(info["object_poses"][self.target], dtype=np.float64).copy()
        if not self.active:
            return
        self.steps += 1
        pinched = self.tracker.probe.pinched(self.target)
        self.out_steps = 0 if pinched else self.out_steps + 1
        if self.out_steps >= self.confirm:
            self.steps_to_release = self.steps - self.confirm + 1
            self._end()
        elif self.steps >= self.max_steps:
            self._end()
        elif pinched:
            self.force = min(self.force * self.growth, self.force_window[1])
            self.peak_force = max(self.peak_force, self.force)
            self._apply(self.force)
        else:
            self._apply(0.0)  # off while it is out of the pinch; back on if the fingers catch it again

    def _end(self) -> None:
        self._restore()
        self.ended = True

    def outcome(self, env) -> dict[str, Any]:
        if self.start_xy is None:
            return {"verified": None}
        released = self.steps_to_release is not None and self.steps_to_release <= self.within
        pose = self.last_pose
        if pose is None:
            pose = np.asarray(env.unwrapped.object_poses()[self.target], dtype=np.float64)
        drop = float(self.tracker.rest_z[self.target] - pose[2])
        travel = float(np.linalg.norm(pose[:2] - self.start_xy))
        on_support = drop <= self.max_drop and travel <= self.max_travel
        return {
            "verified": bool(released and on_support),
            "steps_to_release": self.steps_to_release,
            "peak_force_n": round(self.peak_force, 2),
            "drop_below_rest_m": round(drop, 4),
            "travel_m": round(travel, 4),
        }

    def undo(self, env) -> None:
        self._restore()
        self.ended = False

    def _restore(self) -> None:
        if self.saved is not None and self.handles is not None:
            model, data, body, dof = self.handles
            data.xfrc_applied[body] = self.saved["xfrc"]
            if dof is not None:
                model.dof_damping[dof : dof + 3] = self.saved["damping"]
                data.qfrc_applied[dof : dof + 3] = self.saved["qfrc"]
        self.saved = None

    def params(self) -> dict[str, Any]:
        params = super().params()
        params.update(
            direction=[round(float(d), 4) for d in self.direction],
            peak_force=round(self.peak_force, 2),
            force=self.force_window,
            growth=self.growth,
        )
        return params

"""The anomalies of LIBERO-Anomaly-10, each a small :class:`Anomaly` with four hooks.

An anomaly watches the scene for its trigger (a state predicate, so it works under any policy),
starts ``delay`` steps later (``delay`` drawn from ``np_random`` within a window, so ``t_anomaly``
is reproducible per seed), may edit the simulation when it starts, may transform every action
from then on, and undoes every change at reset. User-defined anomalies subclass it the same way.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

FINGER_GEOMS = (
    "gripper0_finger1_pad_collision",
    "gripper0_finger2_pad_collision",
    "gripper0_finger1_collision",
    "gripper0_finger2_collision",
)


class Anomaly:
    """Base class. Subclasses set ``name`` and override the hooks they need.

    Args:
        delay: ``(low, high)`` steps between the trigger and ``t_anomaly`` (inclusive).
    """

    name: ClassVar[str] = "anomaly"
    default_delay: ClassVar[tuple[int, int]] = (0, 0)

    def __init__(self, delay: tuple[int, int] | None = None) -> None:
        low, high = delay if delay is not None else self.default_delay
        if not (0 <= int(low) <= int(high)):
            raise ValueError(f"delay={delay!r}; expected (low, high) with 0 <= low <= high")
        self.delay_window = (int(low), int(high))
        self.delay = 0
        self.target: str | None = None

    def reset(self, env, np_random: np.random.Generator) -> None:
        """A new episode: draw this episode's parameters."""
        self.delay = int(np_random.integers(self.delay_window[0], self.delay_window[1] + 1))
        self.target = None

    def triggered(self, env, obs: dict, info: dict, action: np.ndarray) -> bool:
        """True once the moment this anomaly is tied to has come (before ``delay`` is added)."""
        raise NotImplementedError

    def start(self, env, obs: dict, info: dict) -> None:
        """Called once at ``t_anomaly``: edit the simulation here."""

    def transform_action(self, action: np.ndarray, obs: dict, info: dict) -> np.ndarray:
        """Called every step from ``t_anomaly`` on, with the policy's action."""
        return action

    def undo(self, env) -> None:
        """Undo every change ``start`` made (called at reset and close)."""

    @property
    def active(self) -> bool:
        """Whether the anomaly is in effect now, once started (a transient one ends by itself)."""
        return True

    def params(self) -> dict[str, Any]:
        """This episode's parameters, recorded with benchmark episodes."""
        return {"delay": self.delay, "target": self.target}


# ----------------------------------------------------------------------------- scene helpers
def movable_objects(env) -> list[str]:
    """The task's objects of interest that are not fixtures (the ones a gripper can hold)."""
    spec = env.unwrapped.spec_task
    return [
        name for name in spec.object_names if name not in spec.fixtures and name in env.unwrapped.pose_bodies
    ]


class SceneProbe:
    """Geometry questions about a LiberoEnv scene: object geoms, distances, finger contacts."""

    def __init__(self, env) -> None:
        import mujoco

        from rcnf_gym.envs.points import subtree_geoms

        self.base = env.unwrapped
        model = self.base.model
        self.objects = movable_objects(env)
        if not self.objects:
            raise ValueError(f"task {self.base.spec_task.name} has no movable object of interest")
        self.geoms = {}
        for name in self.objects:
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{name}_main")
            self.geoms[name] = subtree_geoms(model, body, collision_only=True)
        self.fingers = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in FINGER_GEOMS])
        if (self.fingers < 0).any():
            raise RuntimeError(f"finger geoms {FINGER_GEOMS} not all found in the model")
        self.finger_sides = np.array([1, 2, 1, 2])

    def distance(self, name: str, point: np.ndarray) -> float:
        """Distance from ``point`` to the nearest collision-geom centre of an object."""
        centres = self.base.sim.data._data.geom_xpos[self.geoms[name]]
        return float(np.min(np.linalg.norm(centres - point, axis=1)))

    def nearest(self, point: np.ndarray) -> tuple[str, float]:
        """The movable object of interest closest to ``point``, and its distance."""
        dists = {name: self.distance(name, point) for name in self.objects}
        name = min(dists, key=dists.get)
        return name, dists[name]

    def pinched(self, name: str) -> bool:
        """True when both fingers touch the object (it is held between them)."""
        data = self.base.sim.data._data
        sides = set()
        geoms = self.geoms[name]
        for c in data.contact[: data.ncon]:
            for finger, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                hit = np.nonzero(self.fingers == finger)[0]
                if hit.size and other in geoms:
                    sides.add(int(self.finger_sides[hit[0]]))
        return len(sides) == 2


def probe_for(env, cached: SceneProbe | None = None):
    """The scene probe of an env: its own ``scene_probe()`` if it has one, else a :class:`SceneProbe`."""
    base = env.unwrapped
    if cached is not None and getattr(cached, "base", None) is base:
        return cached
    own = getattr(base, "scene_probe", None)
    return own() if callable(own) else SceneProbe(env)


def eef_position(obs: dict) -> np.ndarray:
    return np.asarray(obs["robot_state"][9:12], dtype=np.float64)


class HoldTracker:
    """Whether an object is held (pinched by both fingers) and lifted above where it rested."""

    def __init__(self, lift: float = 0.03) -> None:
        self.lift = lift
        self.rest_z: dict[str, float] = {}
        self.probe: SceneProbe | None = None

    def reset(self, env) -> None:
        self.rest_z = {}
        self.probe = probe_for(env, self.probe)

    def held_and_lifted(self, env, obs: dict, info: dict) -> str | None:
        for name in self.probe.objects:
            self.rest_z.setdefault(name, float(info["object_poses"][name][2]))
        for name in self.probe.objects:
            lifted = info["object_poses"][name][2] - self.rest_z[name] > self.lift
            if lifted and self.probe.pinched(name):
                return name
        return None


# ----------------------------------------------------------------------------- the three anomalies
class GripperOpen(Anomaly):
    """From the moment the policy would grasp, the gripper command is forced open.

    Trigger: the policy commands the gripper closed while the grip site is within ``near`` metres
    of a movable object of interest. The object is never lifted while the arm goes on.
    """

    name = "gripper_open"

    def __init__(self, delay: tuple[int, int] | None = None, near: float = 0.07) -> None:
        super().__init__(delay)
        self.near = near
        self.probe: SceneProbe | None = None

    def reset(self, env, np_random) -> None:
        super().reset(env, np_random)
        self.probe = probe_for(env, self.probe)

    def triggered(self, env, obs, info, action) -> bool:
        name, dist = self.probe.nearest(eef_position(obs))
        if action[6] > 0 and dist < self.near:
            self.target = name
            return True
        return False

    def transform_action(self, action, obs, info) -> np.ndarray:
        out = np.array(action, dtype=np.float32, copy=True)
        out[6] = -1.0
        return out


class Slippage(Anomaly):
    """While an object is held and lifted, the finger friction goes to zero and it slips out.

    MuJoCo uses the larger friction of a contact pair, so zero friction on the fingers alone does
    nothing; the finger geoms also get ``geom_priority`` above everything else, which makes MuJoCo
    take their (zero) friction for their contacts.

    Args:
        delay: steps between the trigger (held and lifted ``lift`` metres) and ``t_anomaly``.
        lift: metres above its resting height that count as lifted.
        duration: ``None`` (the default) keeps the friction at zero for the rest of the episode, so
            a re-grasp slips too; ``k`` restores the fingers' own friction and priority after ``k``
            steps (a transient knock: the object falls once, a re-grasp holds). ``active`` is False
            again from then on; the label stays 1 from ``t_anomaly`` on, since the episode is
            anomalous from there (the object lies where it should not).

    >>> Slippage(duration=12).params()["duration"]
    12
    """

    name = "slippage"
    default_delay = (0, 20)

    def __init__(
        self, delay: tuple[int, int] | None = None, lift: float = 0.03, duration: int | None = None
    ) -> None:
        super().__init__(delay)
        if duration is not None and (
            isinstance(duration, bool) or not isinstance(duration, int | np.integer) or duration < 1
        ):
            raise ValueError(f"duration={duration!r}; expected None or an int >= 1 (steps)")
        self.duration = None if duration is None else int(duration)
        self.tracker = HoldTracker(lift=lift)
        self.saved: dict[str, np.ndarray] | None = None
        self.model = None
        self.steps = 0
        self.ended = False

    def reset(self, env, np_random) -> None:
        super().reset(env, np_random)
        self.tracker.reset(env)
        self.steps, self.ended = 0, False

    @property
    def active(self) -> bool:
        return not self.ended

    def triggered(self, env, obs, info, action) -> bool:
        name = self.tracker.held_and_lifted(env, obs, info)
        if name is not None:
            self.target = name
        return name is not None

    def start(self, env, obs, info) -> None:
        import mujoco

        model = env.unwrapped.model
        ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in FINGER_GEOMS])
        if (ids < 0).any():
            raise RuntimeError(f"finger geoms {FINGER_GEOMS} not all found in the model")
        self.model, self.ids = model, ids
        self.saved = {
            "friction": model.geom_friction[ids].copy(),
            "priority": model.geom_priority[ids].copy(),
        }
        model.geom_friction[ids] = 0.0
        model.geom_priority[ids] = int(model.geom_priority.max()) + 1
        self.steps, self.ended = 0, False

    def transform_action(self, action, obs, info) -> np.ndarray:
        # the only per-step hook: a transient slippage ends here, before the (duration+1)-th step
        self.steps += 1
        if self.duration is not None and not self.ended and self.steps > self.duration:
            self._restore()
            self.ended = True
        return action

    def undo(self, env) -> None:
        self._restore()
        self.steps, self.ended = 0, False

    def _restore(self) -> None:
        if self.saved is not None and self.model is not None:
            self.model.geom_friction[self.ids] = self.saved["friction"]
            self.model.geom_priority[self.ids] = self.saved["priority"]
        self.saved = None

    def params(self) -> dict[str, Any]:
        params = super().params()
        if self.duration is not None:  # the permanent kind records what it always did
            params["duration"] = self.duration
        return params


COMPARTMENTS = ("left", "front", "right")


class SpatialMisalignment(Anomaly):
    """Book task: from ``t_anomaly`` the arm carries the book to a wrong compartment of the caddy.

    A small goal-reaching controller inside the anomaly overrides the policy: it carries the held
    book at a safe height over the ``compartment``'s region, lowers it until the book's origin is
    inside the region box (LIBERO's ``In``), then releases and retreats.

    Args:
        compartment: ``"left"``, ``"front"``, ``"right"``, or ``None`` to draw one per episode.
    """

    name = "spatial_misalignment"
    default_delay = (0, 15)
    carry_height = 1.20

    def __init__(self, delay: tuple[int, int] | None = None, compartment: str | None = None) -> None:
        super().__init__(delay)
        if compartment is not None and compartment not in COMPARTMENTS:
            raise ValueError(f"compartment={compartment!r}; expected one of {COMPARTMENTS} or None")
        self.fixed_compartment = compartment
        self.compartment = compartment or COMPARTMENTS[0]
        self.tracker = HoldTracker(lift=0.05)
        self.stage = "carry"
        self.stage_steps = 0

    def reset(self, env, np_random) -> None:
        super().reset(env, np_random)
        spec = env.unwrapped.spec_task
        if "black_book_1" not in spec.object_names:
            raise ValueError(f"spatial misalignment needs the book task; got {spec.name!r}")
        self.compartment = self.fixed_compartment or COMPARTMENTS[int(np_random.integers(len(COMPARTMENTS)))]
        self.tracker.reset(env)
        self.stage, self.stage_steps = "carry", 0

    @property
    def region(self) -> str:
        return f"desk_caddy_1_{self.compartment}_contain_region"

    def triggered(self, env, obs, info, action) -> bool:
        name = self.tracker.held_and_lifted(env, obs, info)
        if name == "black_book_1":
            self.target = name
            return True
        return False

    def transform_action(self, action, obs, info) -> np.ndarray:
        from rcnf_gym.experts.primitives import pose_action

        eef = np.asarray(obs["robot_state"][9:12], dtype=np.float64)
        quat = np.asarray(obs["robot_state"][12:16], dtype=np.float64)
        box = info["regions"][self.region]
        book = info["object_poses"]["black_book_1"][:3]
        offset = eef - book  # keep the grasp: steer the book origin, not the hand
        self.stage_steps += 1
        if self.stage == "carry":
            goal = np.array([box[0] + offset[0], box[1] + offset[1], self.carry_height])
            if np.linalg.norm(goal[:2] - eef[:2]) < 0.01 or self.stage_steps > 120:
                self.stage, self.stage_steps = "lower", 0
            return pose_action(eef, quat, goal, quat, 1.0, max_speed=0.8)
        if self.stage == "lower":
            target_z = box[2] - 0.3 * box[5]  # origin in the lower part of the region box
            goal = np.array([box[0] + offset[0], box[1] + offset[1], target_z + offset[2]])
            if book[2] < box[2] or self.stage_steps > 120:
                self.stage, self.stage_steps = "release", 0
            return pose_action(eef, quat, goal, quat, 1.0, max_speed=0.4)
        if self.stage == "release":
            if self.stage_steps > 15:
                self.stage, self.stage_steps = "retreat", 0
            return np.array([0, 0, 0, 0, 0, 0, -1], np.float32)
        goal = np.array([eef[0], eef[1], self.carry_height + 0.05])
        return pose_action(eef, quat, goal, quat, -1.0, max_speed=0.5)

    def params(self) -> dict[str, Any]:
        return {**super().params(), "compartment": self.compartment}


ANOMALIES: dict[str, type[Anomaly]] = {cls.name: cls for cls in (GripperOpen, Slippage, SpatialMisalignment)}


def make_anomaly(anomaly: str | Anomaly, **kwargs: Any) -> Anomaly:
    """An anomaly by name (``gripper_open``, ``slippage``, ``spatial_misalignment``) or as given.

    >>> make_anomaly("slippage").name
    'slippage'
    """
    if isinstance(anomaly, Anomaly):
        if kwargs:
            raise ValueError(f"anomaly kwargs {sorted(kwargs)} given with an Anomaly instance")
        return anomaly
    key = str(anomaly).lower().replace("-", "_")
    key = {"gripperopen": "gripper_open", "spatialmisalignment": "spatial_misalignment"}.get(key, key)
    if key not in ANOMALIES:
        raise ValueError(f"unknown anomaly {anomaly!r}; expected one of {sorted(ANOMALIES)}")
    return ANOMALIES[key](**kwargs)

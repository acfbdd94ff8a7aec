"""The anomalies of LIBERO-Anomaly-10, each a small :class:`Anomaly` with four hooks.

An anomaly watches the scene for its trigger (a state predicate, so it works under any policy),
starts ``delay`` steps later (``delay`` drawn from ``np_random`` within a window, so ``t_anomaly``
is reproducible per seed), may edit the simulation when it starts, may transform every action
from then on, and undoes every change at reset. User-defined anomalies subclass it the same way.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from rcnf_gym.envs.adapter import adapter_for, eef_position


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
    """The objects of interest a gripper can hold (the env's adapter says which)."""
    return adapter_for(env).movable_objects()


class SceneProbe:
    """Geometry questions about a robot scene, through its adapter: distances, finger contacts, gripper."""

    def __init__(self, env) -> None:
        self.base = adapter_for(env)
        self.objects = self.base.movable_objects()
        if not self.objects:
            raise ValueError(f"{type(self.base).__name__} has no movable object of interest")
        self.geoms = {name: self.base.object_geoms(name) for name in self.objects}
        self.fingers, self.finger_sides = self.base.finger_geoms()

    def distance(self, name: str, point: np.ndarray) -> float:
        """Distance from ``point`` to the nearest collision-geom centre of an object."""
        centres = self.base.mj_data.geom_xpos[self.geoms[name]]
        return float(np.min(np.linalg.norm(centres - point, axis=1)))

    def nearest(self, point: np.ndarray) -> tuple[str, float]:
        """The movable object of interest closest to ``point``, and its distance."""
        dists = {name: self.distance(name, point) for name in self.objects}
        name = min(dists, key=dists.get)
        return name, dists[name]

    def pinched(self, name: str) -> bool:
        """True when both fingers touch the object (it is held between them)."""
        data = self.base.mj_data
        sides = set()
        geoms = self.geoms[name]
        for c in data.contact[: data.ncon]:
            for finger, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                hit = np.nonzero(self.fingers == finger)[0]
                if hit.size and other in geoms:
                    sides.add(int(self.finger_sides[hit[0]]))
        return len(sides) == 2

    def gripper_closing(self, action: np.ndarray) -> bool:
        return self.base.gripper_closing(action)

    def open_gripper(self, action: np.ndarray) -> np.ndarray:
        return self.base.open_gripper(action)


def probe_for(env, cached: SceneProbe | None = None):
    """The scene probe of an env: its own ``scene_probe()`` if it has one, else a :class:`SceneProbe`."""
    base = env.unwrapped
    if cached is not None and getattr(cached, "base", None) is base:
        return cached
    own = getattr(base, "scene_probe", None)
    return own() if callable(own) else SceneProbe(env)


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
class HoldTriggered(Anomaly):
    """An anomaly triggered once an object is held and lifted (``self.tracker``, a :class:`HoldTracker`);
    the held object becomes its ``target``."""

    tracker: HoldTracker

    def triggered(self, env, obs, info, action) -> bool:
        name = self.tracker.held_and_lifted(env, obs, info)
        if name is not None:
            self.target = name
        return name is not None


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
        if self.probe.gripper_closing(action) and dist < self.near:
            self.target = name
            return True
        return False

    def transform_action(self, action, obs, info) -> np.ndarray:
        return self.probe.open_gripper(action)


class Slippage(HoldTriggered):
    """While an object is held and lifted, the finger friction goes to zero and it slips out.

    MuJoCo uses the larger friction of a contact pair, so zero friction on the fingers alone does
    nothing; the finger geoms also get ``geom_priority`` above everything else, which makes MuJoCo
    take their (zero) friction and their contact dimension, set to 1 (frictionless), for their
    contacts. The finger geoms come from the env's adapter, so this works on every robot family.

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

    def start(self, env, obs, info) -> None:
        adapter = adapter_for(env)
        model, (ids, _) = adapter.mj_model, adapter.finger_geoms()
        self.model, self.ids = model, ids
        self.saved = {
            "friction": model.geom_friction[ids].copy(),
            "priority": model.geom_priority[ids].copy(),
            "condim": model.geom_condim[ids].copy(),
        }
        model.geom_friction[ids] = 0.0
        model.geom_priority[ids] = int(model.geom_priority.max()) + 1
        model.geom_condim[ids] = 1  # frictionless contacts (zero friction at condim 4 is unstable on Fetch)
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
            self.model.geom_condim[self.ids] = self.saved["condim"]
        self.saved = None

    def params(self) -> dict[str, Any]:
        params = super().params()
        if self.duration is not None:  # the permanent kind records what it always did
            params["duration"] = self.duration
        return params

"""Scene questions the anomalies share: which objects a gripper can hold, finger contacts, holds.

Everything goes through the env's :class:`~rcnf_gym.envs.adapter.RobotSceneAdapter`, so an anomaly
built on these works on every robot family (LIBERO's Panda, Fetch).
"""

from __future__ import annotations

import numpy as np

from rcnf_gym.anomalies.base import Anomaly
from rcnf_gym.envs.adapter import adapter_for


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


class HoldTriggered(Anomaly):
    """An anomaly triggered once an object is held and lifted (``self.tracker``, a :class:`HoldTracker`);
    the held object becomes its ``target``."""

    tracker: HoldTracker

    def triggered(self, env, obs, info, action) -> bool:
        name = self.tracker.held_and_lifted(env, obs, info)
        if name is not None:
            self.target = name
        return name is not None


class HeightTrace:
    """The height of one object after ``t_anomaly``: where it was at the start, and per step since.

    The physical checks of the hold-related anomalies read it (fell by how much within how many
    steps, rose by how much).
    """

    def __init__(self) -> None:
        self.start_z: float | None = None
        self.z: list[float] = []

    def begin(self, info: dict, name: str) -> None:
        self.start_z, self.z = float(info["object_poses"][name][2]), []

    def record(self, info: dict, name: str) -> None:
        if self.start_z is not None:
            self.z.append(float(info["object_poses"][name][2]))

    def drop_within(self, steps: int) -> float:
        """How far below its height at ``t_anomaly`` the object got within ``steps`` steps (metres)."""
        if self.start_z is None or not self.z:
            return 0.0
        return float(self.start_z - min(self.z[:steps]))

    def rise(self) -> float:
        """How far above its height at ``t_anomaly`` the object got at most (metres)."""
        if self.start_z is None or not self.z:
            return 0.0
        return float(max(self.z) - self.start_z)

"""Relocate: just before the grasp, the object of interest is moved to another free spot on its support.

The paper's "object repositioned" anomaly: the plan the policy was executing no longer fits the
scene. The move is a teleport of the object's free joint (orientation kept, velocity zeroed) to a
spot drawn from the wrapper's ``np_random`` and tested against the scene, so it works on every
robot family whose objects stand on a flat support (LIBERO's tables, Fetch's table).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.anomalies.base import Anomaly
from rcnf_gym.anomalies.scene import SceneProbe, probe_for
from rcnf_gym.envs.adapter import adapter_for, eef_position

GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))  # spreads successive candidate directions evenly


class Relocate(Anomaly):
    """Just before the grasp, the object of interest is moved to another free spot on its support.

    Trigger (scene state only): the grip site comes within ``near`` metres of a movable object of
    interest (its nearest collision-geom centre) while the gripper is commanded open, no finger
    touches the object and it still rests where it lay (not lifted). At ``t_anomaly`` the object
    is put ``distance`` metres (drawn per episode, at least ``min_shift``) away on the same support,
    keeping its orientation, its velocity zeroed; the physics then settles it. A spot is accepted
    when, tested in the simulator:

    - the support (the bodies the object stood on) lies under the object's whole footprint, at the
      same height (rays cast down at the footprint's centre and corners);
    - the object there touches nothing but its support within ``clearance`` metres (its geoms'
      margins are raised for one collision pass): no other object, fixture or robot part;
    - it is no farther from the robot's base than ``reach_slack`` metres beyond where it was, and
      its centre projects inside the camera image.

    Candidates go around the old spot from the drawn direction (golden-angle steps, distances drawn
    from ``distance``); the first that passes is used. When none does, the object stays and the
    outcome says so (``reason``).

    Outcome check, ``settle_steps`` steps after the move (or at the last step before the robot
    touches it again, when a policy that follows the object reaches it sooner): the object lies at
    least ``min_shift`` (8 cm) from where it was in the support plane, moves slower than
    ``max_speed`` m/s, and no contact of it penetrates deeper than ``max_penetration`` metres.

    Tasks: every LIBERO-10 task and Fetch: each has its grasped objects standing on a table with
    free room around them (checked under the real experts on init states 40-49, see the tests).
    The experts plan their grasp once, so the LIBERO ones then close on empty air and fail; Fetch's
    expert follows the cube and mostly picks it up anyway.

    Args:
        delay: steps between the trigger and ``t_anomaly``.
        near: metres from the grip site to the object that trigger.
        distance: ``(low, high)`` metres the object is moved (``low`` >= ``min_shift``).
        clearance: free space the new spot needs around the object (metres).
        candidates: how many spots are tried.
        settle_steps: steps after the move at which the outcome is measured.

    >>> Relocate(distance=(0.12, 0.12)).params()["distance"]
    0.12
    """

    name = "relocate"
    default_delay = (0, 2)
    check = "a few steps after the move the object lies >= 8 cm from where it was, at rest, and intersects nothing"
    min_shift = 0.08
    max_speed = 0.05
    max_penetration = 0.005
    reach_slack = 0.10

    def __init__(
        self,
        delay: tuple[int, int] | None = None,
        near: float = 0.10,
        distance: tuple[float, float] = (0.10, 0.18),
        clearance: float = 0.01,
        candidates: int = 96,
        settle_steps: int = 3,
    ) -> None:
        super().__init__(delay)
        low, high = (float(d) for d in distance)
        if not self.min_shift <= low <= high:
            raise ValueError(
                f"distance={distance!r}; expected (low, high) metres with {self.min_shift} <= low <= high"
            )
        if not near > 0:
            raise ValueError(f"near={near!r}; expected a positive distance in metres")
        if not clearance >= 0:
            raise ValueError(f"clearance={clearance!r}; expected metres >= 0")
        for label, value in (("candidates", candidates), ("settle_steps", settle_steps)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{label}={value!r}; expected an int >= 1")
        self.near, self.distance_window = float(near), (low, high)
        self.clearance, self.candidates, self.settle_steps = (
            float(clearance),
            int(candidates),
            int(settle_steps),
        )
        self.probe: SceneProbe | None = None
        self.rest_z: dict[str, float] = {}
        self.draw = (low, 0.0)
        self.rng = np.random.default_rng(0)
        self.origin: np.ndarray | None = None
        self.place: np.ndarray | None = None
        self.tried = 0
        self.reason = ""
        self.steps = 0
        self.measured: dict[str, Any] | None = None
        self.touched_at: int | None = None
        self.robot: set[int] = set()

    def reset(self, env, np_random: np.random.Generator) -> None:
        super().reset(env, np_random)
        self.probe = probe_for(env, self.probe)
        self.rest_z = {}
        self.draw = (float(np_random.uniform(*self.distance_window)), float(np_random.uniform(0, 2 * np.pi)))
        self.rng = np.random.default_rng(int(np_random.integers(2**32)))
        self.origin = self.place = None
        self.tried, self.reason, self.steps, self.measured = 0, "", 0, None
        self.touched_at, self.robot = None, set()

    # ------------------------------------------------------------------ trigger
    def triggered(self, env, obs, info, action) -> bool:
        poses = info["object_poses"]
        for name in self.probe.objects:
            self.rest_z.setdefault(name, float(poses[name][2]))
        eef = eef_position(obs)
        for name in sorted(self.probe.objects, key=lambda n: self.probe.distance(n, eef)):
            if self.probe.distance(name, eef) >= self.near:
                break
            resting = float(poses[name][2]) - self.rest_z[name] < 0.01
            if resting and not self.probe.gripper_closing(action) and not self._touched(name):
                self.target = name
                return True
        return False

    def _touched(self, name: str) -> bool:
        data, geoms = self.probe.base.mj_data, self.probe.geoms[name]
        for c in data.contact[: data.ncon]:
            if (c.geom1 in self.probe.fingers and c.geom2 in geoms) or (
                c.geom2 in self.probe.fingers and c.geom1 in geoms
            ):
                return True
        return False

    # ------------------------------------------------------------------ the move
    def start(self, env, obs, info) -> None:
        import mujoco

        base = adapter_for(env)
        model, data = base.mj_model, base.mj_data
        geoms = self.probe.geoms[self.target]
        joint = free_joint_of(model, int(model.geom_bodyid[geoms[0]]))
        adr, dof = int(model.jnt_qposadr[joint]), int(model.jnt_dofadr[joint])
        self.qadr, self.dofadr = adr, dof
        qpos0 = data.qpos[adr : adr + 7].copy()
        self.origin = qpos0[:3].copy()
        support = support_bodies(model, data, geoms)
        if not support:
            self.reason = "the object rests on nothing (no support contact)"
            return
        footprint = footprint_of(model, data, geoms, qpos0[:3])  # (corners xy offsets, bottom z offset)
        own_bodies = set(int(b) for b in model.geom_bodyid[geoms])
        robot_root = int(model.body_rootid[int(model.geom_bodyid[self.probe.fingers[0]])])
        robot_base = data.xpos[robot_root].copy()
        robot = set(int(b) for b in np.nonzero(model.body_rootid == robot_root)[0])
        self.robot = robot
        # the hand may come straight down from where it is: the object, raised up to the grip site,
        # must not touch the robot either (a vertical descent's swept volume)
        rise = max(0.0, float(eef_position(obs)[2]) - (qpos0[2] + footprint[1]))
        reach = np.linalg.norm(qpos0[:2] - robot_base[:2]) + self.reach_slack
        transform = _camera(base)
        support_z = _ray_down(model, data, qpos0[:2], footprint[1] + qpos0[2], support, adr, qpos0)

        dist, angle = self.draw
        margins = model.geom_margin[geoms].copy()
        try:
            for k in range(self.candidates):
                if k:
                    dist = float(self.rng.uniform(*self.distance_window))
                a = angle + k * GOLDEN_ANGLE
                xy = qpos0[:2] + dist * np.array([np.cos(a), np.sin(a)])
                self.tried = k + 1
                if np.linalg.norm(xy - robot_base[:2]) > reach:
                    continue
                if transform is not None and not _visible(transform, np.array([*xy, qpos0[2]]), base):
                    continue
                if not self._supported(model, data, xy, footprint, support, support_z, qpos0):
                    continue
                candidate = qpos0.copy()
                candidate[:2] = xy
                if self._free(model, data, geoms, own_bodies, support, candidate, margins, robot, rise):
                    self.place = candidate
                    break
        finally:
            model.geom_margin[geoms] = margins
        data.qpos[adr : adr + 7] = self.place if self.place is not None else qpos0
        data.qvel[dof : dof + 6] = 0.0
        mujoco.mj_forward(model, data)
        if self.place is None:
            self.reason = f"no free spot in {self.tried} candidates"

    def _supported(self, model, data, xy, footprint, support, support_z, qpos0) -> bool:
        corners, bottom = footprint
        for offset in (np.zeros(2), *corners):
            z = _ray_down(model, data, xy + offset, bottom + qpos0[2], support, self.qadr, qpos0)
            if z is None or support_z is None or abs(z - support_z) > 0.01:
                return False
        return True

    def _free(self, model, data, geoms, own_bodies, support, candidate, margins, robot, rise) -> bool:
        """No contact within ``clearance`` at ``candidate`` but with the support; none with the robot
        with the object raised by up to ``rise`` (2 cm steps)."""
        model.geom_margin[geoms] = margins + self.clearance
        try:
            if _touches(model, data, geoms, candidate, self.qadr, exclude=support | own_bodies):
                return False
            for h in np.arange(0.02, rise + 0.02, 0.02):
                raised = candidate.copy()
                raised[2] += h
                if _touches(model, data, geoms, raised, self.qadr, only=robot):
                    return False
            return True
        finally:
            model.geom_margin[geoms] = margins

    # ------------------------------------------------------------------ measuring
    def after_step(self, env, obs, info) -> None:
        self.steps += 1
        if self.steps > self.settle_steps or self.place is None or self.touched_at is not None:
            return
        base = adapter_for(env)
        model, data = base.mj_model, base.mj_data
        geoms = set(int(g) for g in self.probe.geoms[self.target])
        depth, touched = 0.0, False
        for c in data.contact[: data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 in geoms) != (g2 in geoms):
                depth = max(depth, -float(c.dist))
                touched |= int(model.geom_bodyid[g2 if g1 in geoms else g1]) in self.robot
        if touched and self.measured is not None:  # the policy reached it: keep the last untouched frame
            self.touched_at = self.steps
            return
        pos = np.asarray(info["object_poses"][self.target][:3])
        self.measured = {
            "shift_m": round(float(np.linalg.norm(pos[:2] - self.origin[:2])), 4),
            "speed_mps": round(float(np.linalg.norm(data.qvel[self.dofadr : self.dofadr + 3])), 4),
            "penetration_m": round(depth, 4),
            "measured_at": self.steps,
        }

    def outcome(self, env) -> dict[str, Any]:
        if self.origin is None:
            return {"verified": None}
        if self.place is None:
            return {"verified": False, "reason": self.reason or "no free spot"}
        if self.measured is None:
            return {
                "verified": None,
                "reason": f"not measured yet ({self.settle_steps} steps after the move)",
            }
        m = self.measured
        ok = (
            m["shift_m"] >= self.min_shift
            and m["speed_mps"] < self.max_speed
            and m["penetration_m"] <= self.max_penetration
        )
        return {"verified": bool(ok), **m}

    def params(self) -> dict[str, Any]:
        params = {**super().params(), "distance": round(self.draw[0], 4)}
        if self.place is not None:
            params["place"] = np.round(self.place[:3], 4).tolist()
        return params


# ---------------------------------------------------------------------- scene geometry
def free_joint_of(model, body: int) -> int:
    """The free joint that moves ``body`` (its own or its nearest ancestor's)."""
    import mujoco

    b = body
    while b > 0:
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                return int(j)
        b = int(model.body_parentid[b])
    raise ValueError(f"body {body} has no free joint (it is not a movable object)")


def support_bodies(model, data, geoms: np.ndarray) -> set[int]:
    """Bodies an object stands on: those its geoms touch through an (almost) vertical contact normal."""
    geom_set = set(int(g) for g in geoms)
    own = set(int(b) for b in model.geom_bodyid[geoms])
    support = set()
    for c in data.contact[: data.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        if (g1 in geom_set) == (g2 in geom_set):
            continue
        other = g2 if g1 in geom_set else g1
        body = int(model.geom_bodyid[other])
        if body not in own and abs(c.frame[2]) > 0.8:
            support.add(body)
    return support


def footprint_of(model, data, geoms: np.ndarray, origin: np.ndarray) -> tuple[list[np.ndarray], float]:
    """The object's world-aligned footprint: its four corners' xy offsets from ``origin`` (shrunk to
    80 %, a round object fills less than its box) and its bottom's height offset."""
    points = []
    for g in geoms:
        centre, half = model.geom_aabb[g][:3], model.geom_aabb[g][3:]
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        local = centre + signs * half
        points.append(data.geom_xpos[g] + local @ data.geom_xmat[g].reshape(3, 3).T)
    pts = np.concatenate(points)
    lo, hi = pts[:, :2].min(0) - origin[:2], pts[:, :2].max(0) - origin[:2]
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * 0.8
    corners = [mid + half * np.array([sx, sy]) for sx in (-1, 1) for sy in (-1, 1)]
    return corners, float(pts[:, 2].min() - origin[2])


def _touches(model, data, geoms, qpos7, qadr, exclude=frozenset(), only=None) -> bool:
    """Whether the object with its free joint at ``qpos7`` has a contact with a body not in
    ``exclude`` (and in ``only``, when given)."""
    import mujoco

    data.qpos[qadr : qadr + 7] = qpos7
    mujoco.mj_forward(model, data)
    geom_set = set(int(g) for g in geoms)
    for c in data.contact[: data.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        if (g1 in geom_set) != (g2 in geom_set):
            body = int(model.geom_bodyid[g2 if g1 in geom_set else g1])
            if body not in exclude and (only is None or body in only):
                return True
    return False


def _ray_down(model, data, xy, bottom_z, support, qadr, qpos0) -> float | None:
    """Height of the support surface under ``xy`` (the object moved out of the way), or None when
    the first thing under it is not the support."""
    import mujoco

    saved = data.qpos[qadr : qadr + 3].copy()
    data.qpos[qadr + 2] = qpos0[2] + 100.0  # out of the way of its own rays
    mujoco.mj_kinematics(model, data)
    geomid = np.array([-1], dtype=np.int32)
    start = np.array([xy[0], xy[1], bottom_z + 0.03])
    d = mujoco.mj_ray(model, data, start, np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    data.qpos[qadr : qadr + 3] = saved
    mujoco.mj_kinematics(model, data)
    if d < 0 or geomid[0] < 0 or int(model.geom_bodyid[geomid[0]]) not in support:
        return None
    return float(start[2] - d)


def _camera(base) -> np.ndarray | None:
    try:
        return np.asarray(base.camera_matrix())
    except (AttributeError, NotImplementedError):
        return None


def _visible(transform: np.ndarray, point: np.ndarray, base) -> bool:
    from rcnf_gym.envs.camera import project_to_pixels

    height, width = getattr(base, "camera_height", None), getattr(base, "camera_width", None)
    if height is None or width is None:
        return True
    u, v = project_to_pixels(point[None], transform)[0]
    margin = 0.05
    return bool(margin * width <= u <= (1 - margin) * width and margin * height <= v <= (1 - margin) * height)

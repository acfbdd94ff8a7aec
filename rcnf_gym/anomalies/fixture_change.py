"""Fixture change: midway through the task, an articulated fixture it relies on moves back.

The bottom drawer slides shut before the bowl is in (task 3), the microwave door swings shut before
the mug is in (task 9), the stove knob turns back off (tasks 2 and 8). The motion is physical: a
joint spring whose reference ramps from where the joint is to where the anomaly puts it, critically
damped, drives it there over ``ramp_steps`` steps and holds it there for the rest of the episode
(anything pushing it meets the spring, as a hand meets a door that closes by itself).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rcnf_gym.anomalies.scene import HoldTracker, HoldTriggered
from rcnf_gym.envs.adapter import adapter_for


@dataclass(frozen=True)
class FixtureGoal:
    """What changes on one task: ``joint`` goes to ``end`` (a value in the anomaly's state ``state``,
    ``above`` it: ``q > bound``, else ``q < bound``); the trigger needs the joint in the state the
    task wants, ``ready`` (``(low, high)``)."""

    joint: str
    end: float
    state: str
    bound: float
    above: bool
    ready: tuple[float, float]

    def in_state(self, q: float) -> bool:
        """Whether ``q`` is in the anomaly's state (drawer closed, door closed, knob off)."""
        return q > self.bound if self.above else q < self.bound


# task index -> the fixture change (joint ranges and predicates from LIBERO's own files)
FIXTURE_GOALS: dict[int, FixtureGoal] = {
    2: FixtureGoal("flat_stove_1_button", -0.004, "off", 0.0, False, (0.5, np.inf)),
    3: FixtureGoal("white_cabinet_1_bottom_level", 0.006, "closed", 0.0, True, (-np.inf, -0.05)),
    8: FixtureGoal("flat_stove_1_button", -0.004, "off", 0.0, False, (0.5, np.inf)),
    9: FixtureGoal("microwave_1_microjoint", -0.001, "closed", -0.005, True, (-np.inf, -0.3)),
}


class FixtureChange(HoldTriggered):
    """Midway through the task, an articulated fixture it relies on moves back (see :data:`FIXTURE_GOALS`).

    Trigger (scene state only): the object the task carries is held and lifted ``lift`` metres
    (:class:`~rcnf_gym.anomalies.scene.HoldTracker`) while the fixture is in the state the task
    needs (knob on, drawer or door open): task 2 once the knob is on and the moka pot lifted, task 8
    when the first pot is lifted, task 3 the bowl, task 9 the mug. At ``t_anomaly`` the joint gets a
    spring (``jnt_stiffness``, ``qpos_spring``) at ``frequency`` Hz over its own inertia, critically
    damped; its reference ramps from the joint's position to the goal over ``ramp_steps`` steps and
    stays there. Every model change is undone at reset.

    Outcome check: at the last step the joint (``info["articulations"]``) is in the anomaly's state
    and within ``tolerance`` of where the anomaly put it.

    >>> FixtureChange(ramp_steps=10).params()["ramp_steps"]
    10
    >>> FixtureChange.applies_to(type("Task", (), {"index": 5})())
    False
    """

    name = "fixture_change"
    default_delay = (0, 10)
    check = "at the episode's end the fixture's joint is where the anomaly put it (closed / off)"
    tolerance = 0.01

    def __init__(
        self,
        delay: tuple[int, int] | None = None,
        lift: float = 0.03,
        ramp_steps: int = 15,
        frequency: float = 10.0,
    ) -> None:
        super().__init__(delay)
        if isinstance(ramp_steps, bool) or not isinstance(ramp_steps, int | np.integer) or ramp_steps < 1:
            raise ValueError(f"ramp_steps={ramp_steps!r}; expected an int >= 1 (steps)")
        if not 0 < frequency <= 50:
            raise ValueError(
                f"frequency={frequency!r}; expected 0 < Hz <= 50 (the spring's natural frequency)"
            )
        self.ramp_steps, self.frequency = int(ramp_steps), float(frequency)
        self.tracker = HoldTracker(lift=lift)
        self.goal: FixtureGoal | None = None
        self.saved: dict[str, Any] | None = None
        self.model = None
        self.q_start = float("nan")
        self.final: float | None = None
        self.steps = 0

    @classmethod
    def applies_to(cls, task) -> bool:
        return getattr(task, "family", "libero") == "libero" and task.index in FIXTURE_GOALS

    def reset(self, env, np_random) -> None:
        super().reset(env, np_random)
        self.tracker.reset(env)
        self.goal = FIXTURE_GOALS[env.unwrapped.spec_task.index]
        self.q_start, self.final, self.steps = float("nan"), None, 0

    def triggered(self, env, obs, info, action) -> bool:
        q = info["articulations"][self.goal.joint]
        low, high = self.goal.ready
        return bool(low <= q <= high) and super().triggered(env, obs, info, action)

    def start(self, env, obs, info) -> None:
        import mujoco

        model, data = adapter_for(env).mj_model, adapter_for(env).mj_data
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, self.goal.joint)
        if j < 0:
            raise ValueError(f"joint {self.goal.joint!r} not in the scene")
        self.model, self.joint, self.qadr, self.dof = model, j, model.jnt_qposadr[j], model.jnt_dofadr[j]
        self.saved = {
            "stiffness": float(model.jnt_stiffness[j]),
            "spring": float(model.qpos_spring[self.qadr]),
            "damping": float(model.dof_damping[self.dof]),
        }
        unit, column = np.zeros(model.nv), np.zeros(model.nv)
        unit[self.dof] = 1.0
        mujoco.mj_mulM(model, data, column, unit)  # the joint's own inertia (kg m^2 or kg)
        inertia = float(column[self.dof])
        omega = 2 * np.pi * self.frequency
        stiffness = inertia * omega**2
        model.jnt_stiffness[j] = stiffness
        model.dof_damping[self.dof] = self.saved["damping"] + 2 * np.sqrt(stiffness * inertia)
        self.q_start = float(data.qpos[self.qadr])
        model.qpos_spring[self.qadr] = self.q_start
        self.target, self.steps = self.goal.joint, 0

    def transform_action(self, env, action, obs, info) -> np.ndarray:
        self.steps += 1
        s = min(1.0, self.steps / self.ramp_steps)
        self.model.qpos_spring[self.qadr] = self.q_start + s * (self.goal.end - self.q_start)
        return action

    def after_step(self, env, obs, info) -> None:
        self.final = float(info["articulations"][self.goal.joint])

    def outcome(self, env) -> dict[str, Any]:
        if self.final is None:
            return {"verified": None}
        ok = self.goal.in_state(self.final) and abs(self.final - self.goal.end) <= self.tolerance
        return {
            "verified": bool(ok),
            "joint": self.goal.joint,
            "state": self.goal.state,
            "final": round(self.final, 4),
            "end": self.goal.end,
        }

    def undo(self, env) -> None:
        if self.saved is not None and self.model is not None:
            self.model.jnt_stiffness[self.joint] = self.saved["stiffness"]
            self.model.qpos_spring[self.qadr] = self.saved["spring"]
            self.model.dof_damping[self.dof] = self.saved["damping"]
        self.saved = None

    def params(self) -> dict[str, Any]:
        params = {**super().params(), "ramp_steps": self.ramp_steps}
        if self.goal is not None:
            params.update(joint=self.goal.joint, end=self.goal.end)
        if np.isfinite(self.q_start):
            params["start"] = round(self.q_start, 4)
        return params

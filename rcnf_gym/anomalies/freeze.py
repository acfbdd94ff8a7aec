"""Freeze: the controller stalls mid-task for ``k`` steps, holding the arm still, then carries on."""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.anomalies.scene import HoldTracker, HoldTriggered
from rcnf_gym.envs.adapter import adapter_for, eef_position

HOLDS = ("reach", "zero")


class Freeze(HoldTriggered):
    """The controller stalls mid-task: for ``k`` steps the arm holds its pose, then the policy resumes.

    Trigger: an object is held and lifted ``lift`` metres above where it rested, a moment every
    pick-and-place has and one where a stall is visible in the scene (the object hangs still in
    the air instead of travelling on), independent of how the policy paces its stages. From
    ``t_anomaly`` the policy's motion commands are replaced for ``k`` steps (drawn per episode from
    ``duration``): ``hold="reach"`` steers the grip site back to the pose it had at ``t_anomaly``
    (through the adapter's ``reach_action``: OSC_POSE deltas on LIBERO, position deltas on Fetch),
    ``hold="zero"`` sends zero motion (OSC_POSE then holds wherever the arm is, so a carried load's
    sag and the arm's momentum accumulate). The gripper command stays what the policy sent at
    ``t_anomaly``, so a held object stays held. Then the policy's commands pass again and ``active``
    is False; the policy sees every frame, so a policy that counts steps per stage (the scripted
    experts do, ``max_steps``) may have moved on in its plan in the meantime.

    Outcome check: the grip site stays within 2 cm of where it was at ``t_anomaly`` during the stall
    (the maximum displacement and ``k`` are recorded).

    Args:
        delay: steps between the trigger and ``t_anomaly``.
        lift: metres above its resting height that count as lifted.
        duration: ``(low, high)`` steps the stall lasts (inclusive), ``k`` drawn per episode.
        hold: ``"reach"`` (hold the pose at ``t_anomaly``) or ``"zero"`` (zero motion commands).

    >>> freeze = Freeze(duration=(30, 40))
    >>> freeze.duration_window, freeze.delay_window, freeze.params()["duration"]
    ((30, 40), (0, 10), 0)
    """

    name = "freeze"
    default_delay = (0, 10)
    check = "the grip site moves less than 2 cm during the stall"
    max_move = 0.02

    def __init__(
        self,
        delay: tuple[int, int] | None = None,
        lift: float = 0.03,
        duration: tuple[int, int] = (20, 60),
        hold: str = "reach",
    ) -> None:
        super().__init__(delay)
        try:
            low, high = duration
        except (TypeError, ValueError):
            raise ValueError(
                f"duration={duration!r}; expected (low, high) steps with 1 <= low <= high"
            ) from None
        if not all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in (low, high)) or not (
            1 <= low <= high
        ):
            raise ValueError(f"duration={duration!r}; expected (low, high) steps with 1 <= low <= high")
        if hold not in HOLDS:
            raise ValueError(f"hold={hold!r}; expected one of {HOLDS}")
        self.duration_window, self.hold = (int(low), int(high)), hold
        self.tracker = HoldTracker(lift=lift)
        self.k = 0
        self._clear_episode()

    def _clear_episode(self) -> None:
        self.pose: np.ndarray | None = None
        self.gripper: tuple[int, float] | None = None  # (action index, command kept)
        self.steps = 0
        self.frozen_steps = 0
        self.max_displacement = 0.0
        self.ended = False

    def reset(self, env, np_random) -> None:
        super().reset(env, np_random)
        self.tracker.reset(env)
        self.k = int(np_random.integers(self.duration_window[0], self.duration_window[1] + 1))
        self._clear_episode()

    @property
    def active(self) -> bool:
        return self.pose is not None and not self.ended

    def start(self, env, obs, info) -> None:
        state = np.asarray(obs["robot_state"], dtype=np.float64)
        self.pose = np.concatenate([eef_position(obs), state[12:16]])
        self.steps, self.frozen_steps, self.max_displacement, self.ended = 0, 0, 0.0, False

    def transform_action(self, env, action, obs, info) -> np.ndarray:
        self.steps += 1
        if self.ended or self.steps > self.k:
            self.ended = True
            return action
        adapter = adapter_for(env)
        if self.gripper is None:  # the gripper entry is where a closed and an open reach differ
            closed = adapter.reach_action(obs, self.pose, close=True)
            opened = adapter.reach_action(obs, self.pose, close=False)
            index = int(np.argmax(np.abs(np.asarray(closed) - np.asarray(opened))))
            self.gripper = (index, float(np.asarray(action)[index]))
        index, command = self.gripper
        if self.hold == "reach":
            out = np.array(adapter.reach_action(obs, self.pose, close=True), dtype=np.float32)
        else:
            out = np.zeros(np.shape(action), dtype=np.float32)
        out[index] = command
        return out

    def after_step(self, env, obs, info) -> None:
        if self.pose is None or self.ended or self.steps > self.k:
            return
        self.frozen_steps = self.steps
        moved = float(np.linalg.norm(eef_position(obs) - self.pose[:3]))
        self.max_displacement = max(self.max_displacement, moved)

    def outcome(self, env) -> dict[str, Any]:
        if self.pose is None:
            return {"verified": None}
        return {
            "verified": bool(self.frozen_steps > 0 and self.max_displacement < self.max_move),
            "max_displacement_m": round(self.max_displacement, 4),
            "duration": self.k,
            "frozen_steps": self.frozen_steps,
        }

    def undo(self, env) -> None:
        """A freeze edits nothing in the simulation; only its episode state is dropped."""
        self._clear_episode()

    def params(self) -> dict[str, Any]:
        params = super().params()
        params.update(duration=self.k, hold=self.hold)
        return params

"""Slippage: while an object is held and lifted, the finger friction goes to zero and it slips out."""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.anomalies.scene import HeightTrace, HoldTracker, HoldTriggered
from rcnf_gym.envs.adapter import adapter_for


class Slippage(HoldTriggered):
    """While an object is held and lifted, the finger friction goes to zero and it slips out.

    MuJoCo uses the larger friction of a contact pair, so zero friction on the fingers alone does
    nothing; the finger geoms also get ``geom_priority`` above everything else, which makes MuJoCo
    take their (zero) friction and their contact dimension, set to 1 (frictionless), for their
    contacts. The finger geoms come from the env's adapter, so this works on every robot family.

    Outcome check: within 20 steps of ``t_anomaly`` the held object falls at least 5 cm, or all the
    way back to within 1 cm of where it rested (an object lifted less than 5 cm when it slipped).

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
    check = "within 20 steps of t_anomaly the held object falls 5 cm, or back to within 1 cm of its rest"
    min_drop, within, rest_margin = 0.05, 20, 0.01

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
        self.trace = HeightTrace()
        self.saved: dict[str, np.ndarray] | None = None
        self.model = None
        self.steps = 0
        self.ended = False

    def reset(self, env, np_random) -> None:
        super().reset(env, np_random)
        self.tracker.reset(env)
        self.trace = HeightTrace()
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
        self.trace.begin(info, self.target)

    def transform_action(self, env, action, obs, info) -> np.ndarray:
        # a transient slippage ends here, before the (duration+1)-th step
        self.steps += 1
        if self.duration is not None and not self.ended and self.steps > self.duration:
            self._restore()
            self.ended = True
        return action

    def after_step(self, env, obs, info) -> None:
        self.trace.record(info, self.target)

    def outcome(self, env) -> dict[str, Any]:
        if self.trace.start_z is None:
            return {"verified": None}
        drop = self.trace.drop_within(self.within)
        lowest = self.trace.start_z - drop
        above_rest = lowest - self.tracker.rest_z.get(self.target, lowest)
        verified = drop >= self.min_drop or above_rest < self.rest_margin
        return {"verified": bool(verified), "drop_m": round(drop, 4), "above_rest_m": round(above_rest, 4)}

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

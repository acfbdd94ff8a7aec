"""A user anomaly in a module of its own: the arm sags while it carries an object.

The whole contract of :mod:`rcnf_gym.anomalies.base`: a trigger from the scene's state (an object
held and lifted, whatever policy drives), a delay drawn from the wrapper's ``np_random``, an action
transform for a few steps, a measurement after each step, a physical outcome check, and nothing left
to undo (it edits no simulation state). Registered under ``"sag"`` when imported; other processes
(``build-benchmark``'s workers, ``evaluate --live``'s sub-envs) find it by its module path::

    PYTHONPATH=examples rcnf-gym build-benchmark --tasks 5 --anomalies sag_anomaly:Sag --episodes 2
    python examples/sag_anomaly.py --seed 0   # one episode under the book expert

>>> Sag(drop=0.4, steps=(6, 6)).params()["steps"]
0
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from rcnf_gym.anomalies import register
from rcnf_gym.anomalies.scene import HeightTrace, HoldTracker, HoldTriggered


@register
class Sag(HoldTriggered):
    """From ``t_anomaly``, for ``steps`` steps (drawn), the commanded vertical motion is replaced by a
    downward one of ``drop`` (OSC_POSE units: 0.6 = 3 cm a step) while the gripper holds: the held
    object sinks.

    Outcome check: the held object sinks at least 3 cm below its height at ``t_anomaly``.
    """

    name = "sag"
    default_delay = (0, 10)
    check = "the held object sinks at least 3 cm below its height at t_anomaly"
    min_sink = 0.03

    def __init__(
        self, delay: tuple[int, int] | None = None, drop: float = 0.6, steps: tuple[int, int] = (8, 12)
    ) -> None:
        super().__init__(delay)
        if not 0 < float(drop) <= 1:
            raise ValueError(f"drop={drop!r}; expected a fraction of the controller's range in (0, 1]")
        if not 1 <= int(steps[0]) <= int(steps[1]):
            raise ValueError(f"steps={steps!r}; expected (low, high) with 1 <= low <= high")
        self.drop, self.steps_window = float(drop), (int(steps[0]), int(steps[1]))
        self.tracker, self.trace = HoldTracker(), HeightTrace()
        self.steps, self.left = 0, 0

    def reset(self, env, np_random: np.random.Generator) -> None:
        super().reset(env, np_random)
        self.tracker.reset(env)
        self.trace = HeightTrace()
        self.steps = int(np_random.integers(self.steps_window[0], self.steps_window[1] + 1))
        self.left = self.steps

    def start(self, env, obs: dict, info: dict) -> None:
        self.trace.begin(info, self.target)

    def transform_action(self, env, action: np.ndarray, obs: dict, info: dict) -> np.ndarray:
        if self.left <= 0:
            return action
        self.left -= 1
        out = np.array(action, dtype=np.float32)
        out[2] = -self.drop  # the vertical command is lost: the arm sinks
        return out

    def after_step(self, env, obs: dict, info: dict) -> None:
        self.trace.record(info, self.target)

    @property
    def active(self) -> bool:
        return self.left > 0

    def outcome(self, env) -> dict[str, Any]:
        if self.trace.start_z is None:
            return {"verified": None}
        sink = self.trace.drop_within(self.steps + 5)
        return {"verified": bool(sink >= self.min_sink), "sink_m": round(sink, 4)}

    def params(self) -> dict[str, Any]:
        return {**super().params(), "steps": self.steps, "drop": self.drop}


def main() -> None:
    import gymnasium as gym

    import rcnf_gym  # noqa: F401  (registers the env ids)
    from rcnf_gym.experts import make_expert

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env = gym.make("LiberoAnomaly-v0", task=5, anomaly="sag")  # registered above, on import
    expert = make_expert(5, seed=args.seed)
    obs, info = env.reset(seed=args.seed)
    while not (expert.done or info["t_anomaly"] >= 0 and not info["anomaly_active"]):
        obs, _, terminated, truncated, info = env.step(expert(obs, info))
        if terminated or truncated:
            break
    print(f"t_anomaly={info['t_anomaly']}, outcome={env.get_wrapper_attr('anomaly_outcome')()}")


if __name__ == "__main__":
    main()

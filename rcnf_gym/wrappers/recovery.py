"""Recovery handlers: what a monitored robot does when the monitor raises an alarm.

Both sit outside a monitor (they read ``info["anomaly_detected"]`` and ``info["anomaly_score"]``)
and act on the policy's actions:

- :class:`StateRollbackWrapper` (state-level): on detection it takes over and drives the grip site
  back towards a safe pose (the last pose scored normal, or the home pose) with the gripper open,
  until the score is back under the threshold (or ``max_steps`` have passed), then hands control
  back to the policy; ``info["recovery_handback"]`` marks that step, so a policy can re-plan
  (``expert.restart``). For ``cooldown`` steps after a handback alarms do not start a new homing:
  the re-planned policy gets going and the monitor's window fills with frames from after the
  homing (without it a score that stays high restarts the homing at once, over and over).
- :class:`ReplanWrapper` (task-level): on detection it calls a user callback with the context
  (task, step, score history); by default it ends the episode with ``info["replan_requested"]``.

>>> env = StateRollbackWrapper(monitored_env, target="last_normal")  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from rcnf_gym.envs.adapter import adapter_for

TARGETS = ("last_normal", "home")


class StateRollbackWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Homing on detection until the score is normal again, then control back to the policy.

    Args:
        env: a monitored env (:class:`~rcnf_gym.wrappers.RCNFMonitorWrapper` inside).
        target: ``"last_normal"`` (the grip-site pose of the last frame scored under the
            threshold) or ``"home"`` (the pose at reset).
        rise: metres added to the target's height, to clear what the arm may have hit.
        min_steps / max_steps: bounds on one homing (after ``max_steps`` control goes back to the
            policy even if the score is still high; ``timeouts`` counts those handbacks).
        cooldown: steps after a handback during which alarms start no new homing.
        max_recoveries: homings per episode at most (``None``: no limit); later alarms are left
            to the policy.

    ``info`` gets ``recovery_active`` (homing now), ``recovery_handback`` (control came back to the
    policy at this step) and ``recoveries`` (homings so far this episode).

    >>> env = StateRollbackWrapper(monitored_env, target="home", cooldown=20, max_recoveries=3)  # doctest: +SKIP
    """

    def __init__(
        self,
        env: gym.Env,
        target: str = "last_normal",
        rise: float = 0.05,
        min_steps: int = 10,
        max_steps: int = 80,
        cooldown: int = 20,
        max_recoveries: int | None = None,
    ) -> None:
        if target not in TARGETS:
            raise ValueError(f"target={target!r}; expected one of {TARGETS}")
        if not 0 < min_steps <= max_steps:
            raise ValueError(
                f"min_steps={min_steps}, max_steps={max_steps}; expected 0 < min_steps <= max_steps"
            )
        if cooldown < 0:
            raise ValueError(f"cooldown={cooldown}; expected an int >= 0 (steps)")
        if max_recoveries is not None and max_recoveries < 0:
            raise ValueError(f"max_recoveries={max_recoveries}; expected None or an int >= 0")
        gym.utils.RecordConstructorArgs.__init__(
            self,
            target=target,
            rise=rise,
            min_steps=min_steps,
            max_steps=max_steps,
            cooldown=cooldown,
            max_recoveries=max_recoveries,
        )
        gym.Wrapper.__init__(self, env)
        self.target, self.rise, self.min_steps, self.max_steps = target, rise, min_steps, max_steps
        self.cooldown, self.max_recoveries = int(cooldown), max_recoveries
        self.home_pose: np.ndarray | None = None
        self.last_normal: np.ndarray | None = None
        self.goal: np.ndarray | None = None
        self.homing_steps = 0
        self.recoveries = 0
        self.timeouts = 0
        self.cooldown_left = 0
        self._obs: dict | None = None

    @property
    def recovering(self) -> bool:
        return self.goal is not None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.adapter = adapter_for(self.env)
        self.home_pose = self.last_normal = _pose(obs)
        self.goal, self.homing_steps, self._obs = None, 0, obs
        self.recoveries, self.timeouts, self.cooldown_left = 0, 0, 0
        return obs, self._annotate(info, handback=False)

    def step(self, action):
        if self.recovering:
            action = self.adapter.reach_action(self._obs, self.goal, close=False, max_speed=0.6)
            self.homing_steps += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._obs = obs
        handback = False
        normal = not info["anomaly_detected"] and info["anomaly_score"] <= info["anomaly_threshold"]
        if self.recovering:
            if (normal and self.homing_steps >= self.min_steps) or self.homing_steps >= self.max_steps:
                self.timeouts += int(not normal)
                self.goal, handback, self.cooldown_left = None, True, self.cooldown
        else:
            allowed = self.cooldown_left == 0 and (
                self.max_recoveries is None or self.recoveries < self.max_recoveries
            )
            self.cooldown_left = max(0, self.cooldown_left - 1)
            if info["anomaly_detected"] and allowed:
                base = self.last_normal if self.target == "last_normal" else self.home_pose
                self.goal = base.copy()
                self.goal[2] += self.rise
                self.homing_steps = 0
                self.recoveries += 1
            elif normal:
                self.last_normal = _pose(obs)
        return obs, reward, terminated, truncated, self._annotate(info, handback)

    def _annotate(self, info: dict, handback: bool) -> dict:
        info = dict(info)
        info["recovery_active"] = bool(self.recovering)
        info["recovery_handback"] = bool(handback)
        info["recoveries"] = int(self.recoveries)
        return info


def end_episode(context: dict[str, Any]) -> str:
    """The default replan callback: ask for a replan by ending the episode."""
    return "end"


class ReplanWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """On detection, pause and call ``replan(context)``; the default ends the episode.

    ``context`` holds ``task``, ``step``, ``scores`` (the score history of the episode) and
    ``threshold``. The callback returns ``"end"`` (truncate the episode, ``info["replan_requested"]``)
    or ``"continue"`` (carry on; e.g. after it changed the policy's plan).
    """

    def __init__(self, env: gym.Env, replan: Callable[[dict[str, Any]], str] = end_episode) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self.replan = replan
        self.scores: list[float] = []
        self.t = 0
        self.replans = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.scores, self.t, self.replans = [float(info["anomaly_score"])], 0, 0
        info = dict(info, replan_requested=False, replans=0)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        self.scores.append(float(info["anomaly_score"]))
        info = dict(info, replan_requested=False)
        if info["anomaly_detected"] and not (terminated or truncated):
            self.replans += 1
            context = {
                "task": info.get("task_name"),
                "step": self.t,
                "scores": list(self.scores),
                "threshold": info["anomaly_threshold"],
            }
            decision = self.replan(context)
            if decision not in ("end", "continue"):
                raise ValueError(f"replan callback returned {decision!r}; expected 'end' or 'continue'")
            if decision == "end":
                info["replan_requested"] = True
                truncated = True
        info["replans"] = self.replans
        return obs, reward, terminated, truncated, info


def _pose(obs: dict) -> np.ndarray:
    state = np.asarray(obs["robot_state"], dtype=np.float64)
    return np.concatenate([state[9:12], state[12:16]])

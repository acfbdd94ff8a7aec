"""``AnomalyInjectionWrapper``: adds one anomaly event to any env whose unwrapped env is a LiberoEnv.

Policy-agnostic: it acts on the simulator and on the action the policy sends, so it works around
an expert, an SB3 model or a VLA alike. Every step's (and reset's) ``info`` gets

- ``anomaly_label``: 0 before ``t_anomaly``, 1 from it on (always an int);
- ``anomaly_type``: the anomaly's name;
- ``t_anomaly``: -1 until it happens, then the step at which it started;
- ``anomaly_active``: whether it is in effect now.

Frames are counted from the reset's observation (frame 0). The anomaly starts acting on the
action taken at some frame ``k``; the first frame it affects, ``k + 1``, is ``t_anomaly``, and the
label of frame ``t`` is 1 exactly when ``t >= t_anomaly``.

>>> import gymnasium as gym, rcnf_gym
>>> env = gym.make("LiberoAnomaly-Slippage-v0", task=5)  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)  # doctest: +SKIP
>>> info["anomaly_label"], info["t_anomaly"]  # doctest: +SKIP
(0, -1)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from rcnf_gym.wrappers.anomalies import Anomaly, make_anomaly


class AnomalyInjectionWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Inject ``anomaly`` (a name or an :class:`Anomaly`) once per episode."""

    def __init__(self, env: gym.Env, anomaly: str | Anomaly, **anomaly_kwargs: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, anomaly=anomaly, **anomaly_kwargs)
        gym.Wrapper.__init__(self, env)
        self.anomaly = make_anomaly(anomaly, **anomaly_kwargs)
        self.t = 0
        self.t_trigger = -1
        self.t_anomaly = -1
        self._last_obs: dict | None = None
        self._last_info: dict | None = None

    @property
    def anomaly_active(self) -> bool:
        return self.t_anomaly >= 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self.anomaly.undo(self.env)
        obs, info = self.env.reset(seed=seed, options=options)
        self.anomaly.reset(self.env, self.np_random)
        self.t, self.t_trigger, self.t_anomaly = 0, -1, -1
        self._last_obs, self._last_info = obs, info
        return obs, self._label(info)

    def step(self, action):
        action = np.asarray(action, dtype=np.float32)
        if self.t_anomaly < 0:
            if self.t_trigger < 0 and self.anomaly.triggered(
                self.env, self._last_obs, self._last_info, action
            ):
                self.t_trigger = self.t
            if self.t_trigger >= 0 and self.t >= self.t_trigger + self.anomaly.delay:
                self.t_anomaly = self.t + 1  # the first frame this step's action affects
                self.anomaly.start(self.env, self._last_obs, self._last_info)
        if self.anomaly_active:
            action = self.anomaly.transform_action(action, self._last_obs, self._last_info)
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        self._last_obs, self._last_info = obs, info
        return obs, reward, terminated, truncated, self._label(info)

    def close(self) -> None:
        self.anomaly.undo(self.env)
        super().close()

    def _label(self, info: dict) -> dict:
        info = dict(info)
        info["anomaly_label"] = int(self.t_anomaly >= 0 and self.t >= self.t_anomaly)
        info["anomaly_type"] = self.anomaly.name
        info["t_anomaly"] = int(self.t_anomaly)
        info["anomaly_active"] = bool(self.anomaly_active)
        return info


def make_anomaly_env(
    anomaly: str | Anomaly = "slippage", anomaly_kwargs: dict | None = None, **env_kwargs: Any
) -> AnomalyInjectionWrapper:
    """Entry point of the ``LiberoAnomaly-*`` ids: a LiberoEnv (same kwargs as ``Libero10-v0``) with an anomaly."""
    from rcnf_gym.envs.libero_env import LiberoEnv

    return AnomalyInjectionWrapper(LiberoEnv(**env_kwargs), anomaly, **(anomaly_kwargs or {}))

"""stable-baselines3: the monitor as a ``VecEnvWrapper``, an anomaly reward term, SB3 models as policies.

- :class:`SB3RCNFMonitor` keeps one sliding window per sub-env and scores all of them with one
  ``detector.score`` call per step; every entry of SB3's list of infos gets ``anomaly_score``,
  ``anomaly_threshold`` and ``anomaly_detected``, with the same values and types as
  :class:`~rcnf_gym.wrappers.RCNFMonitorWrapper` gives on the same rollout.
- :class:`SB3AnomalyPenalty` subtracts ``coef * relu(score - threshold)`` from the rewards, so that
  an agent is trained to stay where the detector finds its behaviour normal.
- :class:`SB3Policy` turns any SB3 model (``model.predict``) into a policy ``(obs, info) -> action``
  for rcnf-gym's rollouts; :func:`sb3_policy_factory` plugs it into
  :func:`~rcnf_gym.eval.live.evaluate_live`'s ``policy_factory``.

SB3's auto-reset: when sub-env ``i`` ends, SB3 resets it inside ``step`` and returns the new
episode's first observation, the last one going to ``infos[i]["terminal_observation"]`` and the new
episode's reset info to ``venv.reset_infos[i]``. The monitor follows that split:

- ``infos[i]`` (the episode's last transition) holds the score of the window ending at the terminal
  observation, so a reward term or an alarm counts for the step that produced it;
- the window then restarts from the new observation (nothing of the old episode carries over) and
  ``monitor.reset_infos[i]`` holds the score of the new episode's frame 0, scored in the same
  batched call; the next step's info scores frame 1.

This is exactly what the per-env gymnasium monitor gives inside an SB3 VecEnv, with one batched
call instead of one call per sub-env. Put the monitor directly on the VecEnv whose observations hold
``points`` and ``robot_state`` (observation-changing wrappers such as ``VecNormalize`` go on top).

>>> from stable_baselines3.common.vec_env import DummyVecEnv  # doctest: +SKIP
>>> venv = SB3RCNFMonitor(DummyVecEnv([lambda: gym.make("rcnf_gym:Libero10-v0", task=5)] * 2), detector)  # doctest: +SKIP
>>> obs = venv.reset(); venv.reset_infos[0]["anomaly_score"]  # doctest: +SKIP
-412.7
>>> obs, rewards, dones, infos = venv.step(actions); infos[1]["anomaly_detected"]  # doctest: +SKIP
False
"""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike
from typing import Any

import gymnasium as gym
import numpy as np

from rcnf_gym._optional import require
from rcnf_gym.monitoring import (
    FRAME_KEYS,
    EpisodeMonitor,
    MonitorCore,
    check_monitored_space,
    env_name,
    info_task,
)

_vec_env = require(
    "stable_baselines3.common.vec_env", extra="sb3", what="rcnf_gym.wrappers.sb3 (SB3RCNFMonitor)"
)
VecEnv, VecEnvWrapper = _vec_env.VecEnv, _vec_env.VecEnvWrapper


def _frame(obs: Mapping[str, Any], i: int | None = None) -> dict[str, np.ndarray]:
    """The monitor's part of one sub-env's observation (a copy: SB3 may reuse its buffers)."""
    if i is None:
        return {key: np.array(obs[key]) for key in FRAME_KEYS}
    return {key: np.array(obs[key][i]) for key in FRAME_KEYS}


class SB3RCNFMonitor(VecEnvWrapper):
    """Scores every sub-env's sliding window in one batched call per step; see the module docstring.

    Args:
        venv: an SB3 VecEnv with Dict observations holding ``points`` and ``robot_state`` and infos
            (and reset infos) holding ``task_name``, e.g. ``DummyVecEnv`` of rcnf-gym envs.
        detector: any :class:`~rcnf_gym.detectors.Detector`.
        window: T (default: the detector's).
        threshold: a float for every task, a dict per task, or None for the calibrated ones (for
            FailDetect its band's level at each frame, exactly as the gymnasium monitors give it).
        score_every: score a sub-env at its frames 0, k, 2k, ... only (the sub-envs due in one
            call) and repeat its last score and verdict in between, as the gymnasium monitors do.

    Attributes: ``reset_infos`` (SB3's reset infos with the three monitor keys), ``tasks`` (each
    sub-env's current task), ``last_scores`` (the scores of the last step, one per sub-env).
    """

    def __init__(
        self,
        venv: VecEnv,
        detector: Any,
        window: int | None = None,
        threshold: float | dict | None = None,
        score_every: int = 1,
    ) -> None:
        self.core = MonitorCore(detector, window, threshold, score_every)
        self.who = f"SB3RCNFMonitor around {env_name(venv)}"
        check_monitored_space(
            venv.observation_space,
            f"{self.who} (put the monitor below wrappers that change the observations)",
        )
        super().__init__(venv)
        self.detector = detector
        self.score_every = self.core.score_every
        self.threshold_setting = threshold
        self.episodes: list[EpisodeMonitor | None] = [None] * self.num_envs
        self.reset_infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        self.last_scores = np.full(self.num_envs, np.nan)

    @property
    def tasks(self) -> list[str]:
        """Each sub-env's current task."""
        return ["" if e is None else e.task for e in self.episodes]

    @property
    def t(self) -> np.ndarray:
        """Each sub-env's frame index in its episode."""
        return np.array([0 if e is None else e.t for e in self.episodes], dtype=np.int64)

    def reset(self):
        obs = self.venv.reset()
        infos = [self._venv_reset_info(i) for i in range(self.num_envs)]
        self.episodes = [self._start(obs, i, info) for i, info in enumerate(infos)]
        self.core.update(self.episodes)
        self.reset_infos = [e.info(info) for e, info in zip(self.episodes, infos, strict=True)]
        self.last_scores = np.array([e.last[0] for e in self.episodes])
        return obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        ending = list(self.episodes)
        for i, episode in enumerate(ending):
            if dones[i]:
                if "terminal_observation" not in infos[i]:
                    raise ValueError(
                        f"sub-env {i} is done but its info has no 'terminal_observation'; expected "
                        "an SB3 VecEnv (which auto-resets and keeps the episode's last observation there)"
                    )
                episode.push(_frame(infos[i]["terminal_observation"]))
            else:
                episode.push(_frame(obs, i))
        new_infos = {}
        for i in np.flatnonzero(dones):  # the next episode's frame 0, scored in the same call
            new_infos[i] = self._venv_reset_info(i)
            self.episodes[i] = self._start(obs, i, new_infos[i])
        self.core.update(ending + [self.episodes[i] for i in new_infos])
        infos = [e.info(info) for e, info in zip(ending, infos, strict=True)]
        self.last_scores = np.array([info["anomaly_score"] for info in infos])
        for i, info in new_infos.items():
            self.reset_infos[i] = self.episodes[i].info(info)
        return obs, rewards, dones, infos

    # ------------------------------------------------------------------ helpers
    def _start(self, obs: Mapping[str, Any], i: int, info: Mapping[str, Any]) -> EpisodeMonitor:
        return self.core.start(_frame(obs, i), info_task(info, f"{self.who}, sub-env {i}"))

    def _venv_reset_info(self, i: int) -> dict[str, Any]:
        """Sub-env ``i``'s reset info: from the first VecEnv down the stack that has it (SB3's
        wrappers such as ``VecMonitor`` keep empty ``reset_infos`` of their own)."""
        venv: Any = self.venv
        while True:
            infos = getattr(venv, "reset_infos", None)
            if infos is not None and len(infos) > i and "task_name" in infos[i]:
                return dict(infos[i])
            if not isinstance(venv, VecEnvWrapper):
                info_task(
                    infos[i] if infos and len(infos) > i else {},
                    f"{self.who}, sub-env {i} (an SB3 VecEnv that keeps reset_infos: DummyVecEnv, SubprocVecEnv)",
                )
            venv = venv.venv


class SB3AnomalyPenalty(VecEnvWrapper):
    """Rewards minus ``coef * relu(anomaly_score - anomaly_threshold)`` (capped at ``max_penalty``).

    Reads the monitor's keys from the step infos, so it goes on top of :class:`SB3RCNFMonitor` (or
    a VecEnv of :class:`~rcnf_gym.wrappers.RCNFMonitorWrapper` envs); each info gets
    ``anomaly_penalty`` (float, what was subtracted). Scores are on the detector's own scale (an
    RC-NF NLL, a squared Mahalanobis distance), so pick ``coef`` per detector.

    >>> SB3AnomalyPenalty(SB3RCNFMonitor(venv, detector), coef=0.01, max_penalty=1.0)  # doctest: +SKIP
    """

    def __init__(self, venv: VecEnv, coef: float = 1.0, max_penalty: float | None = None) -> None:
        if not np.isfinite(coef) or coef < 0:
            raise ValueError(f"coef={coef!r}; expected a finite number >= 0")
        if max_penalty is not None and (not np.isfinite(max_penalty) or max_penalty < 0):
            raise ValueError(f"max_penalty={max_penalty!r}; expected a finite number >= 0 or None")
        super().__init__(venv)
        self.coef = float(coef)
        self.max_penalty = None if max_penalty is None else float(max_penalty)

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        rewards = np.array(rewards, dtype=np.float32)
        for i, info in enumerate(infos):
            if "anomaly_score" not in info or "anomaly_threshold" not in info:
                raise KeyError(
                    f"sub-env {i}'s info has no 'anomaly_score'/'anomaly_threshold' (keys {sorted(info)}); "
                    "wrap the VecEnv in SB3RCNFMonitor first"
                )
            excess = float(info["anomaly_score"]) - float(info["anomaly_threshold"])
            if not np.isfinite(excess):
                raise ValueError(
                    f"sub-env {i}: score {info['anomaly_score']!r} - threshold {info['anomaly_threshold']!r} "
                    "is not finite; expected a calibrated detector or a numeric threshold="
                )
            penalty = self.coef * max(excess, 0.0)
            if self.max_penalty is not None:
                penalty = min(penalty, self.max_penalty)
            rewards[i] -= penalty
            info["anomaly_penalty"] = penalty
        return obs, rewards, dones, infos


class SB3Policy:
    """An SB3 model as an rcnf-gym policy: ``policy(obs, info) -> action`` of one env.

    Calls ``model.predict(obs, deterministic=...)`` on one (unbatched) observation, passing the
    recurrent state along for recurrent models; ``reset()`` starts a new episode. A Dict
    observation is cut down to the model's keys, so an env may observe more than the model was
    trained on (``rgb``, say). No ``done`` attribute: an episode runs until the env ends it.

    >>> policy = SB3Policy(PPO.load("runs/sb3_ppo/model.zip"))  # doctest: +SKIP
    >>> class Still:  # anything with SB3's predict(obs, state, episode_start, deterministic)
    ...     def predict(self, obs, state=None, episode_start=None, deterministic=False):
    ...         return np.zeros(7), state
    >>> SB3Policy(Still())({"points": np.zeros((64, 2)), "robot_state": np.zeros(16)}, {})
    array([0., 0., 0., 0., 0., 0., 0.], dtype=float32)
    """

    def __init__(self, model: Any, deterministic: bool = True) -> None:
        if not callable(getattr(model, "predict", None)):
            raise TypeError(f"{type(model).__name__} has no predict(obs); expected a stable-baselines3 model")
        self.model = model
        self.deterministic = bool(deterministic)
        space = getattr(model, "observation_space", None)
        self.keys = list(space.spaces) if isinstance(space, gym.spaces.Dict) else None
        self.reset()

    def reset(self) -> None:
        """Forget the recurrent state: the next call starts an episode."""
        self.state: Any = None
        self.episode_start = True

    def __call__(self, obs: Any, info: Mapping[str, Any] | None = None) -> np.ndarray:
        if self.keys is not None:
            missing = [k for k in self.keys if k not in obs]
            if missing:
                raise KeyError(
                    f"observation lacks {missing} (has {sorted(obs)}); the model observes {self.keys}"
                )
            obs = {k: obs[k] for k in self.keys}
        action, self.state = self.model.predict(
            obs,
            state=self.state,
            episode_start=np.array([self.episode_start]),
            deterministic=self.deterministic,
        )
        self.episode_start = False
        return np.asarray(action, dtype=np.float32)


class SB3PolicyFactory:
    """``(task, seed) -> SB3Policy``: a fresh policy (fresh recurrent state) per episode, one model."""

    def __init__(self, model: Any, deterministic: bool = True) -> None:
        self.model = model
        self.deterministic = deterministic

    def __call__(self, task: int, seed: int) -> SB3Policy:
        return SB3Policy(self.model, deterministic=self.deterministic)


def sb3_policy_factory(
    model: Any | str | PathLike, algo: str = "PPO", deterministic: bool = True
) -> SB3PolicyFactory:
    """A ``policy_factory`` for :func:`~rcnf_gym.eval.live.evaluate_live` from an SB3 model or a saved one
    (``algo``: its class in ``stable_baselines3``, e.g. ``"PPO"``, ``"SAC"``).

    >>> evaluate_live(["runs/rcnf"], "runs/eval_ppo", policy_factory=sb3_policy_factory("runs/sb3_ppo/model.zip"))  # doctest: +SKIP
    """
    if isinstance(model, str | PathLike):
        import stable_baselines3

        cls = getattr(stable_baselines3, algo, None)
        if cls is None or not hasattr(cls, "load"):
            raise ValueError(
                f"algo={algo!r}; expected an algorithm of stable_baselines3 such as 'PPO' or 'SAC'"
            )
        model = cls.load(model, device="cpu")
    return SB3PolicyFactory(model, deterministic=deterministic)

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

from collections.abc import Mapping, Sequence
from os import PathLike
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from rcnf_gym.wrappers.monitor import (
    FrameWindow,
    checked_score_every,
    detector_window,
    resolve_threshold,
    verdict,
    window_batch,
)

FRAME_KEYS = ("points", "robot_state")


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
        threshold: a float for every task, a dict per task, or None for the calibrated ones.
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
        self.score_every = checked_score_every(score_every)
        space = venv.observation_space
        if not isinstance(space, gym.spaces.Dict) or not set(FRAME_KEYS) <= set(space.spaces):
            raise ValueError(
                f"observation space {space}; expected a Dict space with keys {list(FRAME_KEYS)} "
                "(put the monitor below wrappers that change the observations)"
            )
        if not callable(getattr(detector, "score", None)):
            raise TypeError(f"detector {type(detector).__name__} has no score(batch) method")
        super().__init__(venv)
        self.detector = detector
        length = window or detector_window(detector)
        self.windows = [FrameWindow(length) for _ in range(self.num_envs)]
        self.threshold_setting = threshold
        self.tasks: list[str] = [""] * self.num_envs
        self.reset_infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        self.last_scores = np.full(self.num_envs, np.nan)
        self._thresholds: dict[str, float] = {}
        self.t = np.zeros(self.num_envs, dtype=np.int64)  # each sub-env's frame index
        self._last: list[tuple[float, bool]] = [(float("nan"), False)] * self.num_envs  # score, full

    def reset(self):
        obs = self.venv.reset()
        infos = [self._venv_reset_info(i) for i in range(self.num_envs)]
        for i, window in enumerate(self.windows):
            self.tasks[i] = self._task(infos[i], i)
            window.restart(_frame(obs, i))
        scores = self._score_batch([w.arrays() for w in self.windows], self.tasks)
        self.t[:] = 0
        self._last = [(float(score), w.full) for score, w in zip(scores, self.windows, strict=True)]
        self.reset_infos = [
            self._annotate(info, *self._last[i], self.tasks[i]) for i, info in enumerate(infos)
        ]
        self.last_scores = scores
        return obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        infos = [dict(info) for info in infos]
        tasks = list(self.tasks)
        ended = [i for i in range(self.num_envs) if dones[i]]
        for i, window in enumerate(self.windows):
            if dones[i]:
                if "terminal_observation" not in infos[i]:
                    raise ValueError(
                        f"sub-env {i} is done but its info has no 'terminal_observation'; expected "
                        "an SB3 VecEnv (which auto-resets and keeps the episode's last observation there)"
                    )
                window.push(_frame(infos[i]["terminal_observation"]))
            else:
                window.push(_frame(obs, i))
            self.t[i] += 1
        due = [i for i in range(self.num_envs) if self.t[i] % self.score_every == 0]
        arrays = [self.windows[i].arrays() for i in due]
        full = [self.windows[i].full for i in due]
        new_infos = {}
        for i in ended:  # the next episode's frame 0, scored in the same call
            new_infos[i] = self._venv_reset_info(i)
            self.tasks[i] = self._task(new_infos[i], i)
            self.windows[i].restart(_frame(obs, i))
            self.t[i] = 0
            arrays.append(self.windows[i].arrays())
        scores = (
            self._score_batch(arrays, [tasks[i] for i in due] + [self.tasks[i] for i in ended])
            if arrays
            else []
        )
        for k, i in enumerate(due):
            self._last[i] = (float(scores[k]), full[k])
        for i in range(self.num_envs):
            infos[i] = self._annotate(infos[i], *self._last[i], tasks[i])
        self.last_scores = np.array([info["anomaly_score"] for info in infos])
        for k, i in enumerate(ended):
            self._last[i] = (float(scores[len(due) + k]), self.windows[i].full)
            self.reset_infos[i] = self._annotate(new_infos[i], *self._last[i], self.tasks[i])
        return obs, rewards, dones, infos

    # ------------------------------------------------------------------ helpers
    def _venv_reset_info(self, i: int) -> dict[str, Any]:
        """Sub-env ``i``'s reset info: from the first VecEnv down the stack that has it (SB3's
        wrappers such as ``VecMonitor`` keep empty ``reset_infos`` of their own)."""
        venv: Any = self.venv
        while True:
            infos = getattr(venv, "reset_infos", None)
            if infos is not None and len(infos) > i and "task_name" in infos[i]:
                return dict(infos[i])
            if not isinstance(venv, VecEnvWrapper):
                raise ValueError(
                    f"sub-env {i}'s reset info has no 'task_name' (got keys {sorted(infos[i]) if infos else []}); "
                    "expected rcnf-gym envs, whose reset info names the task, in an SB3 VecEnv that "
                    "keeps reset_infos (DummyVecEnv, SubprocVecEnv)"
                )
            venv = venv.venv

    def _task(self, info: Mapping[str, Any], i: int) -> str:
        task = str(info["task_name"])
        if task not in self._thresholds:
            self._thresholds[task] = resolve_threshold(self.detector, task, self.threshold_setting)
        return task

    def _score_batch(self, arrays: Sequence[tuple[np.ndarray, np.ndarray]], tasks: list[str]) -> np.ndarray:
        scores = np.asarray(self.detector.score(window_batch(arrays, tasks)), dtype=np.float64).reshape(-1)
        if scores.shape != (len(tasks),):
            raise ValueError(
                f"detector returned {scores.shape[0]} scores for a batch of {len(tasks)} windows"
            )
        return scores

    def _annotate(self, info: dict, score: float, full: bool, task: str) -> dict[str, Any]:
        score, threshold, detected = verdict(float(score), self._thresholds[task], full)
        info["anomaly_score"] = score
        info["anomaly_threshold"] = threshold
        info["anomaly_detected"] = detected
        return info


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

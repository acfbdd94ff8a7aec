"""``RCNFMonitorWrapper``: score a sliding window of the last T frames with any ``Detector``.

Every reset's and step's ``info`` gets

- ``anomaly_score`` (float): the detector's score of the window ending at this frame;
- ``anomaly_threshold`` (float): the calibrated threshold of the current task, or the user's value;
- ``anomaly_detected`` (bool): ``score > threshold`` once the window is full.

Before T frames exist, the window is padded by repeating the episode's first frame (the robot is
at rest after the settle steps, so the padded window looks like the start of a demonstration) and
scored all the same; ``anomaly_detected`` stays False during those first ``T - 1`` frames. The window
lives inside the wrapper, so each sub-env of a vector env keeps its own (gymnasium's next-step
autoreset then needs nothing special).

``score_every=k`` scores only every k-th step (and at reset); the steps in between repeat the last
score and verdict. Scoring is a large share of a monitored step on a CPU (an RC-NF window costs
a third to a half of a LIBERO step), so this trades detection delay (at most ``k - 1``
steps) for speed.

``asynchronous=True`` scores in a process of its own (:class:`~.scoring_process.ScoringProcess`)
while the env computes the next step, so a step costs little more than the env's own step when
a core is free. The price is one step of delay: a step's info holds the score and verdict of the
window that ended one frame earlier. Reset and the last step of an episode (terminated or
truncated) wait for their own window, so frame 0 and the final frame are scored as in the default
mode.

>>> import gymnasium as gym, rcnf_gym
>>> env = RCNFMonitorWrapper(gym.make("Libero10-v0", task=5), rcnf_gym.detectors.load("runs/rcnf/model.pt"))  # doctest: +SKIP
>>> obs, info = env.reset(seed=0)  # doctest: +SKIP
>>> info["anomaly_score"], info["anomaly_detected"]  # doctest: +SKIP
(-412.7, False)
"""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np


class FrameWindow:
    """The last ``length`` frames of one episode, padded with its first frame until full."""

    def __init__(self, length: int) -> None:
        if length < 1:
            raise ValueError(f"window length {length}; expected >= 1")
        self.length = length
        self.points: deque[np.ndarray] = deque(maxlen=length)
        self.robot_state: deque[np.ndarray] = deque(maxlen=length)
        self.count = 0

    def restart(self, obs: dict) -> None:
        self.points.clear()
        self.robot_state.clear()
        self.count = 0
        self.push(obs)

    def push(self, obs: dict) -> None:
        points = np.asarray(obs["points"], dtype=np.float32)
        state = np.asarray(obs["robot_state"], dtype=np.float32)
        if not (np.isfinite(points).all() and np.isfinite(state).all()):
            raise ValueError(
                "observation has NaN or inf in 'points' or 'robot_state'; the monitor needs finite frames"
            )
        if not self.points:  # pad with the first frame
            for _ in range(self.length - 1):
                self.points.append(points)
                self.robot_state.append(state)
        self.points.append(points)
        self.robot_state.append(state)
        self.count += 1

    @property
    def full(self) -> bool:
        return self.count >= self.length

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T, N, 2)`` points and ``(T, 16)`` robot state of the window."""
        return np.stack(self.points), np.stack(self.robot_state)


def detector_window(detector) -> int:
    """The window length T a detector was trained with."""
    for attr in ("window", "T"):
        value = getattr(detector, attr, None)
        if isinstance(value, int | np.integer):
            return int(value)
    config = getattr(detector, "config", None)
    for attr in ("window", "T", "time_steps"):
        value = getattr(config, attr, None)
        if isinstance(value, int | np.integer):
            return int(value)
    raise ValueError(f"cannot tell the window length of {type(detector).__name__}; pass window=")


def checked_score_every(score_every: Any) -> int:
    """``score_every`` as an int, or a ``ValueError`` naming the bad value."""
    if isinstance(score_every, bool) or not isinstance(score_every, int | np.integer) or score_every < 1:
        raise ValueError(f"score_every={score_every!r}; expected an int >= 1 (steps)")
    return int(score_every)


def resolve_threshold(detector, task: str, threshold: float | dict | None, t: Any = None) -> Any:
    """The user's threshold (a float, or a dict per task), else the detector's calibrated one.

    With ``t`` (a window's end frame, or an array of them) a detector with a time-varying threshold
    (``threshold_at(task, t)``: FailDetect's functional band) gives its level at ``t``; every other
    detector its one per-task threshold.
    """
    if isinstance(threshold, dict):
        if task not in threshold:
            raise ValueError(f"no threshold for task {task!r}; thresholds given for {sorted(threshold)}")
        return float(threshold[task])
    if threshold is not None:
        return float(threshold)
    if t is not None and hasattr(detector, "threshold_at"):
        return detector.threshold_at(task, t)
    return float(detector.threshold(task))


class RCNFMonitorWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Adds ``anomaly_score``, ``anomaly_threshold`` and ``anomaly_detected`` to every info.

    Args:
        env: an env whose observations hold ``points`` and ``robot_state`` and whose info holds
            ``task_name`` (any LiberoEnv stack does).
        detector: any :class:`~rcnf_gym.detectors.Detector`.
        window: T (default: the detector's).
        threshold: a float for every task, a dict per task, or None for the calibrated ones (for
            FailDetect its band's level at each frame, so ``anomaly_threshold`` varies over time).
        score_every: score every k-th step only (1: every step); in between the last score and
            verdict are repeated.
        asynchronous: score in a separate process while the env steps (one step of delay; see the
            module docs). Not inside daemonic workers (``AsyncVectorEnv``, ``SubprocVecEnv``).

    >>> RCNFMonitorWrapper(env, detector, score_every=4)  # doctest: +SKIP
    >>> RCNFMonitorWrapper(env, detector, asynchronous=True)  # doctest: +SKIP
    """

    def __init__(
        self,
        env: gym.Env,
        detector,
        window: int | None = None,
        threshold: float | dict | None = None,
        score_every: int = 1,
        asynchronous: bool = False,
    ) -> None:
        checked_score_every(score_every)
        gym.utils.RecordConstructorArgs.__init__(
            self, window=window, threshold=threshold, score_every=score_every, asynchronous=asynchronous
        )
        gym.Wrapper.__init__(self, env)
        self.detector = detector
        self.window = FrameWindow(window or detector_window(detector))
        self.threshold_setting = threshold
        self.score_every = int(score_every)
        self.task: str | None = None
        self.threshold = float("nan")
        self.scores: list[float] = []
        self.t = 0
        self.asynchronous = bool(asynchronous)
        self.scoring = None  # the ScoringProcess, started at the first reset
        self._pending: tuple[float, bool] = (float("nan"), False)  # threshold and fullness in flight
        self._last: tuple[float, float, bool] = (float("nan"), float("nan"), False)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.task = info["task_name"]  # its threshold is resolved with each scored window
        self.window.restart(obs)
        self.scores, self.t = [], 0
        if self.asynchronous and self.scoring is None:
            from rcnf_gym.wrappers.scoring_process import ScoringProcess

            self.scoring = ScoringProcess(self.detector)
        return obs, self._score(info, wait=True)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.window.push(obs)
        self.t += 1
        return obs, reward, terminated, truncated, self._score(info, wait=terminated or truncated)

    def close(self):
        if self.scoring is not None:
            self.scoring.close()
            self.scoring = None
        super().close()

    def _score(self, info: dict, wait: bool) -> dict[str, Any]:
        if self.scoring is not None and self.scoring.pending:  # scored while the env stepped
            self._last = verdict(float(self.scoring.result()[0]), *self._pending)
        if self.t % self.score_every == 0:
            batch = window_batch([self.window.arrays()], [self.task])
            threshold = float(resolve_threshold(self.detector, self.task, self.threshold_setting, self.t))
            if self.scoring is None:
                self._last = verdict(float(self.detector.score(batch)[0]), threshold, self.window.full)
            elif wait:
                self._last = verdict(float(self.scoring.score(batch)[0]), threshold, self.window.full)
            else:
                self.scoring.submit(batch)
                self._pending = (threshold, self.window.full)
        score, self.threshold, detected = self._last
        self.scores.append(score)
        info = dict(info)
        info["anomaly_score"] = score
        info["anomaly_threshold"] = self.threshold
        info["anomaly_detected"] = detected
        return info


def verdict(score: float, threshold: float, full: bool) -> tuple[float, float, bool]:
    """What a monitor reports for one scored window: score, threshold, alarm (only once full).

    >>> verdict(2.0, 1.0, full=True), verdict(2.0, 1.0, full=False)
    ((2.0, 1.0, True), (2.0, 1.0, False))
    """
    return score, threshold, bool(full and score > threshold)


def window_batch(arrays: list[tuple[np.ndarray, np.ndarray]], tasks: list[str]) -> dict[str, Any]:
    """The detector batch of some windows (:meth:`FrameWindow.arrays` each) and their tasks."""
    return {
        "points": np.stack([a[0] for a in arrays]),
        "robot_state": np.stack([a[1] for a in arrays]),
        "task": list(tasks),
    }


class VectorRCNFMonitor(gym.vector.VectorWrapper):
    """The monitor for a whole vector env: one window per sub-env, all scored in one batched call.

    Handles gymnasium 1.x next-step autoreset: the step after a sub-env ends returns its reset
    observation, which starts that sub-env's window afresh. ``infos`` get the same three keys as
    :class:`RCNFMonitorWrapper`, as arrays over the sub-envs (with gymnasium's ``_key`` masks), with
    the same values. ``score_every=k`` scores a sub-env at its frames 0, k, 2k, ... (the sub-envs due
    in one batched call, none when none is due) and repeats its last score and verdict in between.
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        detector,
        window: int | None = None,
        threshold: float | dict | None = None,
        score_every: int = 1,
    ) -> None:
        self.score_every = checked_score_every(score_every)
        super().__init__(env)
        self.detector = detector
        length = window or detector_window(detector)
        self.windows = [FrameWindow(length) for _ in range(self.num_envs)]
        self.threshold_setting = threshold
        self.restart_next = np.zeros(self.num_envs, dtype=bool)
        self.t = np.zeros(self.num_envs, dtype=np.int64)  # each sub-env's frame index
        self.last_score = np.full(self.num_envs, np.nan)
        self.last_threshold = np.full(self.num_envs, np.nan)
        self.last_detected = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        for i, window in enumerate(self.windows):
            window.restart(_sub_obs(obs, i))
        self.restart_next[:] = False
        self.t[:] = 0
        return obs, self._score(infos)

    def step(self, actions):
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        for i, window in enumerate(self.windows):
            if self.restart_next[i]:
                window.restart(_sub_obs(obs, i))
                self.t[i] = 0
            else:
                window.push(_sub_obs(obs, i))
                self.t[i] += 1
        self.restart_next = np.asarray(terminated) | np.asarray(truncated)
        return obs, rewards, terminated, truncated, self._score(infos)

    def _score(self, infos: dict) -> dict:
        tasks = [str(t) for t in infos["task_name"]]
        due = np.flatnonzero(self.t % self.score_every == 0)
        if due.size:
            batch = window_batch([self.windows[i].arrays() for i in due], [tasks[i] for i in due])
            scores = np.asarray(self.detector.score(batch), dtype=np.float64)
            for i, score in zip(due, scores, strict=True):
                threshold = float(
                    resolve_threshold(self.detector, tasks[i], self.threshold_setting, int(self.t[i]))
                )
                self.last_score[i], self.last_threshold[i], self.last_detected[i] = verdict(
                    float(score), threshold, self.windows[i].full
                )
        infos = dict(infos)
        mask = np.ones(self.num_envs, dtype=bool)
        infos["anomaly_score"], infos["_anomaly_score"] = self.last_score.copy(), mask
        infos["anomaly_threshold"], infos["_anomaly_threshold"] = self.last_threshold.copy(), mask.copy()
        infos["anomaly_detected"], infos["_anomaly_detected"] = self.last_detected.copy(), mask.copy()
        return infos


def _sub_obs(obs: dict, i: int) -> dict:
    return {"points": obs["points"][i], "robot_state": obs["robot_state"][i]}

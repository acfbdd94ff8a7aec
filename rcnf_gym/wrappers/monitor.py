"""``RCNFMonitorWrapper`` and ``VectorRCNFMonitor``: score a sliding window of the last T frames
with any ``Detector``; thin layers over the monitoring core (:mod:`rcnf_gym.monitoring`), which
the SB3 monitor and the live and offline evaluations share, so all of them give the same scores,
thresholds and verdicts on the same episode.

Every reset's and step's ``info`` gets

- ``anomaly_score`` (float): the detector's score of the window ending at this frame;
- ``anomaly_threshold`` (float): the threshold at this frame
  (:func:`~rcnf_gym.monitoring.threshold_at`): the calibrated one of the current task (FailDetect:
  its band's level at the frame), or the user's value;
- ``anomaly_detected`` (bool): ``score > threshold`` once the window is full.

The env must give what the monitor reads: Dict observations with ``points`` and ``robot_state``
(checked when the monitor is built) and ``task_name`` in the reset info (checked at reset); an env
that does not (CartPole, say) is refused with an :class:`~rcnf_gym.errors.IncompatibleEnvError`
naming what is missing.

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

from typing import Any

import gymnasium as gym
import numpy as np

from rcnf_gym.monitoring import (
    MONITOR_KEYS,
    EpisodeMonitor,
    MonitorCore,
    check_monitored_space,
    env_name,
    info_task,
    verdict,
)


class RCNFMonitorWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Adds ``anomaly_score``, ``anomaly_threshold`` and ``anomaly_detected`` to every info.

    A thin layer over :class:`~rcnf_gym.monitoring.MonitorCore` (windows, padding, thresholds and
    verdicts are the monitoring core's, shared with every other monitor and the evaluations).

    Args:
        env: an env whose observations are a Dict holding ``points`` and ``robot_state`` and whose
            reset info holds ``task_name`` (any rcnf-gym env stack does); anything else is refused
            with an :class:`~rcnf_gym.errors.IncompatibleEnvError` (the observation space here, the
            info at the first reset).
        detector: any :class:`~rcnf_gym.detectors.Detector`.
        window: T (default: the detector's ``window``).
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
        self.core = MonitorCore(detector, window, threshold, score_every)
        check_monitored_space(env.observation_space, f"RCNFMonitorWrapper around {env_name(env)}")
        gym.utils.RecordConstructorArgs.__init__(
            self, window=window, threshold=threshold, score_every=score_every, asynchronous=asynchronous
        )
        gym.Wrapper.__init__(self, env)
        self.detector = detector
        self.threshold_setting = threshold
        self.score_every = self.core.score_every
        self.episode: EpisodeMonitor | None = None
        self.threshold = float("nan")
        self.scores: list[float] = []
        self.asynchronous = bool(asynchronous)
        self.scoring = None  # the ScoringProcess, started at the first reset
        self._pending: tuple[float, bool] = (float("nan"), False)  # threshold and fullness in flight

    @property
    def task(self) -> str | None:
        """The current episode's task."""
        return None if self.episode is None else self.episode.task

    @property
    def t(self) -> int:
        """The current frame's index in its episode."""
        return 0 if self.episode is None else self.episode.t

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        task = info_task(info, f"RCNFMonitorWrapper around {env_name(self.env)}")
        self.episode = self.core.start(obs, task)
        self.scores = []
        if self.asynchronous and self.scoring is None:
            from rcnf_gym.wrappers.scoring_process import ScoringProcess

            self.scoring = ScoringProcess(self.detector)
        return obs, self._score(info, wait=True)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.episode is None:
            raise gym.error.ResetNeeded("RCNFMonitorWrapper: call reset() before step()")
        self.episode.push(obs)
        return obs, reward, terminated, truncated, self._score(info, wait=terminated or truncated)

    def close(self):
        if self.scoring is not None:
            self.scoring.close()
            self.scoring = None
        super().close()

    def _score(self, info: dict, wait: bool) -> dict[str, Any]:
        episode = self.episode
        if self.scoring is not None and self.scoring.pending:  # scored while the env stepped
            episode.last = verdict(float(self.scoring.result()[0]), *self._pending)
        if self.scoring is None:
            self.core.update([episode])
        elif self.core.due(episode):
            if wait:
                self.core.judge(episode, float(self.scoring.score(self.core.batch([episode]))[0]))
            else:
                self.scoring.submit(self.core.batch([episode]))
                self._pending = (
                    float(self.core.threshold_at(episode.task, episode.t)),
                    self.core.ready(episode),
                )
        self.threshold = episode.last[1]
        self.scores.append(episode.last[0])
        return episode.info(info)


class VectorRCNFMonitor(gym.vector.VectorWrapper):
    """The monitor for a whole vector env: one window per sub-env, all scored in one batched call.

    Handles gymnasium 1.x next-step autoreset: the step after a sub-env ends returns its reset
    observation, which starts that sub-env's episode afresh. ``infos`` get the same three keys as
    :class:`RCNFMonitorWrapper`, as arrays over the sub-envs (with gymnasium's ``_key`` masks), with
    the same values. ``score_every=k`` scores a sub-env at its frames 0, k, 2k, ... (the sub-envs due
    in one batched call, none when none is due) and repeats its last score and verdict in between.
    The env is checked as :class:`RCNFMonitorWrapper` checks it (``single_observation_space``).
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        detector,
        window: int | None = None,
        threshold: float | dict | None = None,
        score_every: int = 1,
    ) -> None:
        self.core = MonitorCore(detector, window, threshold, score_every)
        self.who = f"VectorRCNFMonitor around {env_name(env)}"
        check_monitored_space(env.single_observation_space, self.who)
        super().__init__(env)
        self.detector = detector
        self.score_every = self.core.score_every
        self.threshold_setting = threshold
        self.episodes: list[EpisodeMonitor | None] = [None] * self.num_envs
        self.restart_next = np.zeros(self.num_envs, dtype=bool)

    @property
    def t(self) -> np.ndarray:
        """Each sub-env's frame index in its episode."""
        return np.array([0 if e is None else e.t for e in self.episodes], dtype=np.int64)

    def reset(self, *, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        mask = (options or {}).get("reset_mask")
        for i in range(self.num_envs):
            if mask is None or mask[i] or self.episodes[i] is None:
                self._start(i, obs, infos)
        self.restart_next[:] = False
        return obs, self._score(infos)

    def step(self, actions):
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        for i, episode in enumerate(self.episodes):
            if self.restart_next[i] or episode is None:
                self._start(i, obs, infos)
            else:
                episode.push(_sub_obs(obs, i))
        self.restart_next = np.asarray(terminated) | np.asarray(truncated)
        return obs, rewards, terminated, truncated, self._score(infos)

    def _start(self, i: int, obs: dict, infos: dict) -> None:
        info_task(infos, self.who)  # (refuses an env whose infos do not name the task)
        self.episodes[i] = self.core.start(_sub_obs(obs, i), str(infos["task_name"][i]))

    def _score(self, infos: dict) -> dict:
        self.core.update(self.episodes)
        infos = dict(infos)
        mask = np.ones(self.num_envs, dtype=bool)
        for k, key in enumerate(MONITOR_KEYS):
            infos[key] = np.array([e.last[k] for e in self.episodes], dtype=bool if k == 2 else np.float64)
            infos[f"_{key}"] = mask.copy()
        return infos


def _sub_obs(obs: dict, i: int) -> dict:
    return {"points": obs["points"][i], "robot_state": obs["robot_state"][i]}

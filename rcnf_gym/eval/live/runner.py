"""The vectorised runner: one task's jobs rolled out in one vector env, every frame scored.

Within a task the episodes are split evenly across the sub-envs (round robin: sub-env ``i`` runs
jobs ``i, i + N, ...``). Every reset gets its job's seed, init state and anomaly (the
``AnomalyInjectionWrapper`` reset option), so an episode depends on its job alone, not on the
sub-env that ran it or on what ran there before.

The vector env runs with autoreset off: the runner ends an episode where the benchmark builder
ends it (the policy is ``done`` and has idled :data:`~rcnf_gym.data.collect.IDLE_STEPS` steps,
``max_steps`` actions, or the env ends it) and resets only that sub-env (``reset_mask``). A sub-env
whose jobs are all done idles (it is stepped with zero actions, unscored) until the task's last
episode ends. Each step, the frames of all running sub-envs are scored with one batched call per
detector through the monitoring core (:func:`~rcnf_gym.monitoring.score_windows`), from the
monitor's own padded window (:class:`~rcnf_gym.monitoring.FrameWindow`).

>>> scorer = LiveScorer({"a": type("Two", (), {"window": 2})(), "b": type("Four", (), {"window": 4})()})
>>> scorer.lengths, scorer.longest
({'a': 2, 'b': 4}, 4)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np

from rcnf_gym.data.collect import IDLE_STEPS, EpisodeJob
from rcnf_gym.data.wrong_task import WRONG_TASK
from rcnf_gym.eval.live.envs import (
    PolicyFactory,
    WrongTaskFactory,
    job_reset_options,
    split_evenly,
    sub_env,
    sub_info,
    sub_obs,
)
from rcnf_gym.eval.live.episodes import LiveEpisode, finish
from rcnf_gym.monitoring import FrameWindow, detector_window, score_windows


class LiveScorer:
    """Every detector's score of the running episodes' current windows, one batched call each.

    The windows hold the longest T of all detectors (:attr:`longest`); a detector with a shorter T
    gets the last T frames, which is its own padded window (the padding repeats frame 0 either way).
    """

    def __init__(self, detectors: Mapping[str, Any]) -> None:
        self.detectors = dict(detectors)
        self.lengths = {name: detector_window(d) for name, d in self.detectors.items()}
        self.longest = max(self.lengths.values())

    def window(self) -> FrameWindow:
        """A fresh window long enough for every detector."""
        return FrameWindow(self.longest)

    def score(self, windows: Sequence[FrameWindow], episodes: Sequence[LiveEpisode]) -> None:
        """Append each detector's score of each window to its episode's ``scores``."""
        arrays = [w.arrays() for w in windows]
        tasks = [e.task_name for e in episodes]
        for name, detector in self.detectors.items():
            scores = score_windows(detector, arrays, tasks, length=self.lengths[name])
            for e, s in zip(episodes, scores, strict=True):
                e.scores[name].append(float(s))


class NoBar:
    """A progress bar that shows nothing and prints what it is asked to write (in a worker)."""

    def update(self, n: int) -> None:
        pass

    def write(self, text: str) -> None:
        print(text)


def run_task(
    detectors: Mapping[str, Any],
    task: int,
    jobs: Sequence[EpisodeJob],
    num_envs: int,
    policy_factory: PolicyFactory,
    wrong_task_factory: WrongTaskFactory | None,
    max_steps: int,
    env_kwargs: dict,
    env_factory: Callable[..., gym.Env],
    vectorization: str,
    bar: Any,
    unverified: bool = False,
) -> list[LiveEpisode]:
    """Roll one task's jobs out in a vector env of ``min(num_envs, len(jobs))`` sub-envs and score
    every frame; returns the finished episodes in the order they ended (see the module docs; the
    arguments are :func:`~rcnf_gym.eval.live.run_live`'s)."""
    n = min(num_envs, len(jobs))
    fns = [partial(sub_env, env_factory, task, max_steps, env_kwargs)] * n
    mode = gym.vector.AutoresetMode.DISABLED
    if vectorization == "async":
        envs = gym.vector.AsyncVectorEnv(fns, context="spawn", autoreset_mode=mode)
    else:
        envs = gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)
    scorer = LiveScorer(detectors)
    windows = [scorer.window() for _ in range(n)]
    queues = split_evenly(jobs, n)
    running: list[LiveEpisode | None] = [None] * n
    obs_now: list[Any] = [None] * n
    info_now: list[dict] = [{} for _ in range(n)]
    finished: list[LiveEpisode] = []

    def start(ended: np.ndarray, env_ended: np.ndarray) -> None:
        """Reset the ended sub-envs into their next jobs; one with no job left idles from now on
        (reset all the same if the env itself ended the episode: it must not be stepped on)."""
        seeds: list[int | None] = [None] * n
        options: list[dict | None] = [None] * n
        mask = ended.copy()
        for i in np.nonzero(ended)[0]:
            if queues[i]:
                job = queues[i].pop(0)
                if job.anomaly == WRONG_TASK:
                    policy = wrong_task_factory(job)
                else:
                    policy = policy_factory(job.task_index, job.seed)
                running[i] = LiveEpisode(job, int(i), policy, scores={name: [] for name in detectors})
                seeds[i], options[i] = job.seed, job_reset_options(job)
            else:
                running[i], mask[i] = None, bool(env_ended[i])
        if not mask.any():
            return
        envs.set_attr("queued_reset_options", options)
        reset_options = None if mask.all() else {"reset_mask": mask}
        obs, infos = envs.reset(seed=seeds, options=reset_options)
        for i in np.nonzero(mask)[0]:
            obs_now[i], info_now[i] = sub_obs(obs, i), sub_info(infos, i)

    try:
        start(np.ones(n, dtype=bool), np.ones(n, dtype=bool))
        actions = np.zeros(envs.action_space.shape, dtype=envs.action_space.dtype)
        while any(e is not None for e in running):
            active = [i for i in range(n) if running[i] is not None]
            actions[:] = 0
            for i in active:
                episode = running[i]
                if episode.length == 0:
                    episode.task_name = str(info_now[i]["task_name"])
                    windows[i].restart(obs_now[i])
                else:
                    windows[i].push(obs_now[i])
                episode.labels.append(int(info_now[i].get("anomaly_label", 0)))
                actions[i] = episode.policy(obs_now[i], info_now[i])
            scorer.score([windows[i] for i in active], [running[i] for i in active])
            obs, _, terminated, truncated, infos = envs.step(actions)
            ended = np.zeros(n, dtype=bool)
            for i in active:
                episode = running[i]
                obs_now[i], info_now[i] = sub_obs(obs, i), sub_info(infos, i)
                episode.length += 1
                if getattr(episode.policy, "done", False):
                    episode.idle += 1
                ended[i] = (
                    episode.idle >= IDLE_STEPS or terminated[i] or truncated[i] or episode.length >= max_steps
                )
            env_ended = np.asarray(terminated) | np.asarray(truncated)
            # an idling sub-env the env itself ended (its TimeLimit) is reset too: it must not be stepped on
            idle_ended = np.array([running[i] is None and bool(env_ended[i]) for i in range(n)])
            if ended.any():
                params = envs.call("anomaly_params")  # before the next reset draws new ones
                outcomes = envs.call("anomaly_outcome")
                for i in np.nonzero(ended)[0]:
                    episode = running[i]
                    finish(episode, info_now[i], dict(params[i]), dict(outcomes[i]), unverified)
                    finished.append(episode)
                    bar.update(1)
                    if not episode.kept:
                        bar.write(f"left out: {episode.job.name}: {episode.reason}")
            if ended.any() or idle_ended.any():
                start(ended | idle_ended, env_ended)
    finally:
        envs.close()
    return finished

"""The live evaluation's sub-envs: how one is built, how a job's reset options reach it, and how
one sub-env's observation and info come out of a vector env's batched ones.

A vector env's ``reset(options=...)`` sends the same options to every sub-env, so each sub-env is
wrapped in :class:`QueuedResetOptions`, which takes its own next reset's options through
``VectorEnv.set_attr("queued_reset_options", [...])``.

>>> split_evenly(list(range(7)), 3)
[[0, 3, 6], [1, 4], [2, 5]]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from rcnf_gym.data.collect import MAX_STEPS, EpisodeJob
from rcnf_gym.data.wrong_task import WRONG_TASK

LIVE_ENV_ID = "rcnf_gym:LiberoAnomaly-v0"  # module-qualified: spawned sub-envs import rcnf_gym
FETCH_LIVE_ENV_ID = "rcnf_gym:FetchAnomaly-v0"

Policy = Callable[[dict, dict], np.ndarray]
PolicyFactory = Callable[[int, int], Policy]  # (task index, job seed) -> policy for one episode
WrongTaskFactory = Callable[[EpisodeJob], Policy]  # a wrong-task job -> policy with ``t_part``


class QueuedResetOptions(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Merges ``queued_reset_options`` into the next reset's options, then forgets them.

    A vector env's ``reset(options=...)`` sends the same options to every sub-env; per-sub-env
    options go through ``VectorEnv.set_attr("queued_reset_options", [...])`` instead.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self.queued_reset_options: dict | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = {**(options or {}), **(self.queued_reset_options or {})}
        self.queued_reset_options = None
        return self.env.reset(seed=seed, options=options or None)


def make_live_env(task: int, max_steps: int = MAX_STEPS, env_kwargs: dict | None = None) -> gym.Env:
    """The default sub-env: ``LiberoAnomaly-v0`` (``FetchAnomaly-v0`` for the Fetch task) as the
    benchmark builder runs it (no anomaly until a reset option picks one, no termination on success,
    a ``TimeLimit`` of ``max_steps``, at most the task's own ``max_steps``)."""
    from rcnf_gym.envs.tasks import task_by_index

    spec = task_by_index(task)
    env_id = FETCH_LIVE_ENV_ID if spec.family == "fetch" else LIVE_ENV_ID
    kwargs = {"terminate_on_success": False, **(env_kwargs or {})}
    steps = min(max_steps, spec.max_steps)
    by = spec.name if spec.family == "libero" else spec.index  # a LiberoEnv index means LIBERO-10's
    return gym.make(env_id, task=by, anomaly=None, max_episode_steps=steps, **kwargs)


def sub_env(env_factory: Callable[..., gym.Env], task: int, max_steps: int, env_kwargs: dict) -> gym.Env:
    """One sub-env of a task's vector env: ``env_factory``'s env, taking queued reset options."""
    return QueuedResetOptions(env_factory(task, max_steps, env_kwargs))


def split_evenly(jobs: Sequence, n: int) -> list[list]:
    """``jobs`` dealt round robin to ``n`` sub-envs (their counts differ by at most one)."""
    if n < 1:
        raise ValueError(f"num_envs={n}; expected at least 1")
    return [list(jobs[i::n]) for i in range(n)]


def job_reset_options(job: EpisodeJob) -> dict[str, Any]:
    """The reset options of one job: its init state and its anomaly (``None`` for a normal one, and
    for a wrong-task one: its anomaly is the policy, not the env).

    >>> job_reset_options(EpisodeJob(5, 44, 7, "spatial_misalignment", (("compartment", "left"),)))
    {'init_state_id': 44, 'anomaly': 'spatial_misalignment', 'anomaly_kwargs': {'compartment': 'left'}}
    """
    return {
        "init_state_id": job.init_state_id,
        "anomaly": None if job.anomaly in ("", WRONG_TASK) else job.anomaly,
        "anomaly_kwargs": {} if job.anomaly == WRONG_TASK else dict(job.anomaly_kwargs),
    }


def sub_info(infos: dict, i: int) -> dict:
    """Sub-env ``i``'s info out of a vector env's batched infos (keys it did not return left out).

    >>> sub_info({"a": np.array([1, 2]), "_a": np.array([True, True]), "d": {"x": np.array([3.0, 4.0]),
    ...     "_x": np.array([False, True])}, "_d": np.array([True, True])}, 0)
    {'a': np.int64(1), 'd': {}}
    """
    out = {}
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get(f"_{key}")
        if mask is not None and not mask[i]:
            continue
        out[key] = sub_info(value, i) if isinstance(value, dict) else value[i]
    return out


def sub_obs(obs: Any, i: int) -> Any:
    """Sub-env ``i``'s observation (a copy) out of a batched one (arrays, dicts, tuples).

    >>> sub_obs({"points": np.zeros((2, 3, 2)), "robot_state": np.arange(4).reshape(2, 2)}, 1)["robot_state"]
    array([2, 3])
    """
    if isinstance(obs, dict):
        return {k: sub_obs(v, i) for k, v in obs.items()}
    if isinstance(obs, tuple):
        return tuple(sub_obs(v, i) for v in obs)
    return np.array(obs[i])

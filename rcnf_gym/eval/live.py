"""``rcnf-gym evaluate --live``: the benchmark's episodes as real rollouts in a gymnasium vector env.

The jobs are :func:`~rcnf_gym.data.benchmark.benchmark_jobs`' (the tasks, init states, seeds and
anomalies ``build-benchmark`` rolls out). They are grouped by task and each task runs in its own
``AsyncVectorEnv`` of spawned sub-envs, one task after another: a LIBERO scene is built for one
task, so a sub-env keeps its task for its whole life. Within a task the episodes are split evenly
across the sub-envs (round robin: sub-env ``i`` runs jobs ``i, i + N, ...``). Every reset gets its
job's seed, init state and anomaly (the ``AnomalyInjectionWrapper`` reset option), so an episode
depends on its job alone, not on the sub-env that ran it or on what ran there before: live results
are reproducible per job seed, and a scripted expert's live episode is the offline benchmark's.

The vector env runs with autoreset off: the runner ends an episode where the benchmark builder
ends it (the policy is ``done`` and has idled :data:`~rcnf_gym.data.collect.IDLE_STEPS` steps,
``max_steps`` actions, or the env ends it) and resets only that sub-env (``reset_mask``). A sub-env
whose jobs are all done idles (it is stepped with zero actions, unscored) until the task's last
episode ends. Each step, the frames of all running sub-envs are scored with one batched call per
detector, from a sliding window padded exactly as the monitor and the offline scoring pad it.
Episodes are kept by the benchmark's rule (an anomalous one if its anomaly happened, a normal one if
the policy succeeded). Wrong-task jobs (:func:`~rcnf_gym.data.wrong_task.wrong_task_jobs`) run in
the book task's env with no env anomaly; their policy is another task's (``wrong_task_factory``,
default: the variant's expert shadowed by the book's), and their labels start at its ``t_part``.
The per-frame scores and labels go through the offline evaluation's
:func:`~rcnf_gym.eval.evaluate.write_evaluation`, so the output files have the same layout.

>>> split_evenly(list(range(7)), 3)
[[0, 3, 6], [1, 4], [2, 5]]
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from rcnf_gym.data.collect import IDLE_STEPS, MAX_STEPS, EpisodeJob
from rcnf_gym.data.episodes import json_default
from rcnf_gym.data.wrong_task import (
    WRONG_TASK,
    WRONG_TASK_BENCHMARK,
    parting_labels,
    wrong_task_expert,
    wrong_task_params,
)
from rcnf_gym.eval.metrics import EpisodeScores
from rcnf_gym.wrappers.monitor import FrameWindow, detector_window, resolve_threshold

if TYPE_CHECKING:
    from rcnf_gym.eval.backends import Backend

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


def _sub_env(env_factory: Callable[..., gym.Env], task: int, max_steps: int, env_kwargs: dict) -> gym.Env:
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
    """Sub-env ``i``'s observation (a copy) out of a batched one (arrays, dicts, tuples)."""
    if isinstance(obs, dict):
        return {k: sub_obs(v, i) for k, v in obs.items()}
    if isinstance(obs, tuple):
        return tuple(sub_obs(v, i) for v in obs)
    return np.array(obs[i])


@dataclass
class LiveEpisode:
    """One job's rollout in one sub-env: its per-frame labels and scores, and how it ended."""

    job: EpisodeJob
    sub_env: int
    policy: Any = None
    task_name: str = ""
    labels: list[int] = field(default_factory=list)
    scores: dict[str, list[float]] = field(default_factory=dict)
    length: int = 0
    idle: int = 0
    kept: bool = False
    reason: str = ""
    t_anomaly: int = -1
    params: dict = field(default_factory=dict)
    anomaly_type: str = ""
    outcome: dict = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """What ``live_episodes.json`` records of the episode."""
        return {
            **asdict(self.job),
            "name": self.job.name,
            "task_name": self.task_name,
            "sub_env": self.sub_env,
            "kept": self.kept,
            "reason": self.reason,
            "length": self.length,
            "t_anomaly": self.t_anomaly,
            "anomaly_params": self.params,
            "anomaly_outcome": self.outcome,
        }


def _finish(
    episode: LiveEpisode, info: dict, params: dict, outcome: dict | None = None, unverified: bool = False
) -> None:
    """The benchmark's rule: an anomalous episode counts if its anomaly happened and its outcome
    check did not fail (``unverified``: counted all the same), a normal one if the policy finished
    and LIBERO's success predicate holds. A wrong-task episode's anomaly is its policy's parting
    from the intended task (``t_part``), labelled from there on."""
    if episode.job.anomaly == WRONG_TASK:
        episode.t_anomaly = int(getattr(episode.policy, "t_part", -1))
        episode.labels = parting_labels(len(episode.labels), episode.t_anomaly).tolist()
        params = wrong_task_params(episode.job, episode.policy, info)
    else:
        episode.t_anomaly = int(info.get("t_anomaly", -1))
        episode.anomaly_type = str(info.get("anomaly_type", ""))
    episode.params = {k: v.item() if isinstance(v, np.generic) else v for k, v in params.items()}
    episode.outcome = dict(outcome or {})
    if episode.job.anomaly:
        verified = episode.outcome.get("verified")
        episode.kept = episode.t_anomaly >= 0 and (verified is not False or unverified)
        if episode.t_anomaly < 0:
            episode.reason = "the anomaly never triggered"
        elif not episode.kept:
            episode.reason = f"the anomaly's outcome was not verified ({episode.outcome})"
        return
    done = bool(getattr(episode.policy, "done", True))
    success = bool(info.get("is_success", False))
    episode.kept = done and success
    if not done:
        phase = getattr(episode.policy, "phase", None)
        episode.reason = f"policy not done after {episode.length} steps" + (
            f" (stuck in phase {phase!r})" if phase else ""
        )
    elif not success:
        episode.reason = "LIBERO's success predicate is false at the end"


def run_live(
    detectors: Mapping[str, Any],
    jobs: Sequence[EpisodeJob],
    num_envs: int = 2,
    policy_factory: PolicyFactory | None = None,
    max_steps: int = MAX_STEPS,
    env_kwargs: dict | None = None,
    env_factory: Callable[..., gym.Env] = make_live_env,
    threshold: float | dict | None = None,
    vectorization: str = "async",
    progress: bool = True,
    backend: Backend | None = None,
    wrong_task_factory: WrongTaskFactory | None = None,
    unverified: bool = False,
) -> tuple[dict[str, list[EpisodeScores]], list[LiveEpisode]]:
    """Roll the jobs out and score every frame; returns the kept episodes per detector (in job
    order) and every episode's record.

    Args:
        detectors: name -> :class:`~rcnf_gym.detectors.Detector` (scored in this process).
        jobs: what to roll out, e.g. :func:`~rcnf_gym.data.benchmark.benchmark_jobs`.
        num_envs: sub-envs per task (fewer if a task has fewer jobs).
        policy_factory: ``(task_index, seed) -> policy`` for each episode, a policy being a callable
            ``(obs, info) -> action`` of one sub-env, optionally with ``done`` (the episode ends
            ``IDLE_STEPS`` steps after it turns True) and ``phase``; default: the scripted experts.
        max_steps: actions per episode at most (the sub-env's ``TimeLimit`` too).
        env_kwargs: LiberoEnv keyword arguments (``point_source``, ``num_points``, ...).
        env_factory: ``(task, max_steps, env_kwargs) -> env``, picklable (it runs in spawned
            processes), with an ``AnomalyInjectionWrapper`` in the stack; default
            :func:`make_live_env`. Add wrappers (recovery, ...) here.
        threshold: the monitor's ``threshold`` (None: each detector's calibrated one).
        vectorization: ``"async"`` (``AsyncVectorEnv``, spawned) or ``"sync"`` (in this process).
        backend: where the tasks run (:func:`~rcnf_gym.eval.backends.make_backend`; default: one
            after another in this process). Each task is one unit of work, run on a worker exactly
            as here (its own vector env of ``num_envs`` sub-envs, the same round robin, the
            detectors shipped as their checkpoints), so the episodes and every record are the same;
            ``policy_factory`` and ``env_factory`` travel to the workers and must be picklable.
        wrong_task_factory: ``job -> policy`` for wrong-task jobs, a policy that drives the book
            task's env as another task would and says where it parted from the intended task
            (``t_part``, ``-1`` if never; optionally ``phase_at_parting``); default (with the
            default ``policy_factory`` only): :func:`~rcnf_gym.data.wrong_task.wrong_task_expert`.
        unverified: also keep anomalous episodes whose anomaly's outcome check failed (by
            default they are left out, as ``build-benchmark`` leaves them out of its file).
    """
    if num_envs < 1:
        raise ValueError(f"num_envs={num_envs}; expected at least 1")
    if vectorization not in ("async", "sync"):
        raise ValueError(f"vectorization={vectorization!r}; expected 'async' or 'sync'")
    if wrong_task_factory is None and any(j.anomaly == WRONG_TASK for j in jobs):
        if policy_factory is not None:
            raise ValueError(
                "wrong-task jobs are driven by a policy of another task, which says where it parted "
                "from the intended one (t_part); with your own policy_factory, pass a "
                "wrong_task_factory (job -> policy) too"
            )
        wrong_task_factory = wrong_task_expert
    if not detectors:
        raise ValueError("no detectors given; expected at least one")
    if max_steps < 1:
        raise ValueError(f"max_steps={max_steps}; expected at least 1")
    if policy_factory is None:
        from rcnf_gym.experts import make_expert

        policy_factory = make_expert
    from tqdm import tqdm

    by_task: dict[int, list[EpisodeJob]] = {}
    for job in jobs:
        by_task.setdefault(job.task_index, []).append(job)
    bar = tqdm(total=len(jobs), unit="ep", desc="live", disable=not progress)
    settings = {
        "num_envs": num_envs,
        "policy_factory": policy_factory,
        "wrong_task_factory": wrong_task_factory,
        "max_steps": max_steps,
        "env_kwargs": dict(env_kwargs or {}),
        "env_factory": env_factory,
        "vectorization": vectorization,
        "unverified": unverified,
    }
    episodes: list[LiveEpisode] = []
    if backend is None or backend.in_process:
        for task, task_jobs in by_task.items():
            episodes += _run_task(detectors, task, task_jobs, bar=bar, **settings)
    else:
        from rcnf_gym.eval.backends import ship_detectors

        shared = {**settings, "detectors": ship_detectors(detectors)}
        done = lambda i, result: bar.update(len(result))  # noqa: E731
        cpus = num_envs if vectorization == "async" else 1  # the sub-env processes
        for result in backend.map(live_task, list(by_task.items()), shared, num_cpus=cpus, on_result=done):
            episodes += result
    bar.close()
    order = {job.name: k for k, job in enumerate(jobs)}
    episodes.sort(key=lambda e: order[e.job.name])
    scored: dict[str, list[EpisodeScores]] = {name: [] for name in detectors}
    for e in episodes:
        if not e.kept:
            continue
        for name, detector in detectors.items():
            scored[name].append(
                EpisodeScores(
                    name=e.job.name,
                    task=e.task_name,
                    anomaly=e.anomaly_type or e.job.anomaly,
                    scores=np.asarray(e.scores[name], dtype=np.float64),
                    labels=np.asarray(e.labels, dtype=np.int64),
                    threshold=resolve_threshold(
                        detector, e.task_name, threshold, np.arange(len(e.scores[name]))
                    ),
                    t_anomaly=e.t_anomaly if e.job.anomaly else -1,
                    params=dict(e.params),
                    verified=e.outcome.get("verified"),
                )
            )
    return scored, episodes


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def write(self, text: str) -> None:
        print(text)


def live_task(shared: Mapping[str, Any], item: tuple[int, list[EpisodeJob]]) -> list[LiveEpisode]:
    """A backend's unit of live work: one task's jobs (``item``: the task and its jobs), rolled out
    and scored in a worker as :func:`run_live` does it in one process."""
    from rcnf_gym.eval.backends import worker_detectors

    detectors = worker_detectors(shared["detectors"])
    settings = {k: v for k, v in shared.items() if k != "detectors"}
    task, jobs = item
    finished = _run_task(detectors, task, jobs, bar=_NoBar(), **settings)
    for episode in finished:
        episode.policy = None  # stays in the worker (it may hold what does not pickle)
    return finished


def _run_task(
    detectors,
    task,
    jobs,
    num_envs,
    policy_factory,
    wrong_task_factory,
    max_steps,
    env_kwargs,
    env_factory,
    vectorization,
    bar,
    unverified=False,
) -> list[LiveEpisode]:
    n = min(num_envs, len(jobs))
    fns = [partial(_sub_env, env_factory, task, max_steps, env_kwargs)] * n
    mode = gym.vector.AutoresetMode.DISABLED
    if vectorization == "async":
        envs = gym.vector.AsyncVectorEnv(fns, context="spawn", autoreset_mode=mode)
    else:
        envs = gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)
    lengths = {name: detector_window(d) for name, d in detectors.items()}
    windows = [FrameWindow(max(lengths.values())) for _ in range(n)]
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
            _score(detectors, lengths, [windows[i] for i in active], [running[i] for i in active])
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
                    _finish(episode, info_now[i], dict(params[i]), dict(outcomes[i]), unverified)
                    finished.append(episode)
                    bar.update(1)
                    if not episode.kept:
                        bar.write(f"left out: {episode.job.name}: {episode.reason}")
            if ended.any() or idle_ended.any():
                start(ended | idle_ended, env_ended)
    finally:
        envs.close()
    return finished


def _score(detectors, lengths, windows, episodes) -> None:
    """One batched call per detector over the running sub-envs' current windows.

    The windows hold the longest T of all detectors; a detector with a shorter T gets the last T
    frames, which is its own padded window (the padding repeats frame 0 either way).
    """
    arrays = [w.arrays() for w in windows]
    points = np.stack([a[0] for a in arrays])
    states = np.stack([a[1] for a in arrays])
    tasks = [e.task_name for e in episodes]
    for name, detector in detectors.items():
        T = lengths[name]
        batch = {"points": points[:, -T:], "robot_state": states[:, -T:], "task": tasks}
        scores = np.asarray(detector.score(batch), dtype=np.float64)
        for e, s in zip(episodes, scores, strict=True):
            e.scores[name].append(float(s))


def evaluate_live(
    detectors: Sequence[str | Path] | Mapping[str, Any],
    out_dir: str | Path,
    tasks: Sequence[int] = (5,),
    episodes: int = 10,
    jobs: Sequence[EpisodeJob] | None = None,
    num_envs: int = 2,
    policy_factory: PolicyFactory | None = None,
    max_steps: int = MAX_STEPS,
    env_kwargs: dict | None = None,
    env_factory: Callable[..., gym.Env] = make_live_env,
    threshold: float | dict | None = None,
    vectorization: str = "async",
    progress: bool = True,
    backend: Backend | None = None,
    split: str | None = None,
    wrong_task_factory: WrongTaskFactory | None = None,
    unverified: bool = False,
) -> dict:
    """The offline evaluation's tables, JSON and plots, from live rollouts of the benchmark's jobs.

    ``detectors``: checkpoint paths / run directories (as ``evaluate``), or name -> detector.
    ``jobs`` (default: ``benchmark_jobs(tasks, episodes, split)``, the ``build-benchmark`` job list) and
    the rest as :func:`run_live`. ``split`` (default ``"test"``) names the results' split; given
    ``jobs``, it is read off their init states, and a ``split`` that disagrees is a ``ValueError``.
    Wrong-task jobs (``wrong_task_jobs``) give the wrong-task rollouts' tables; they cannot be
    mixed with the benchmark's env anomalies in one evaluation.
    Also writes ``live_episodes.json``: every episode's job, sub-env, length, ``t_anomaly``,
    parameters and whether it was kept (and why not). Returns the results.
    """
    from rcnf_gym.eval.evaluate import detector_name, is_rcnf, write_evaluation

    if not isinstance(detectors, Mapping):
        from rcnf_gym.detectors import load
        from rcnf_gym.eval.evaluate import checkpoint_path

        detectors = {detector_name(p): load(checkpoint_path(p)) for p in detectors}
    from rcnf_gym.data.benchmark import benchmark_jobs, jobs_split

    if jobs is None:
        split = split or "test"
        jobs = benchmark_jobs(tasks, episodes, split=split)
    else:
        split = jobs_split(jobs, split)
    benchmark = None
    if any(j.anomaly == WRONG_TASK for j in jobs):
        others = sorted({j.anomaly for j in jobs} - {"", WRONG_TASK})
        if others:
            raise ValueError(
                f"the jobs mix wrong-task rollouts with the anomalies {others}; evaluate the "
                "LIBERO-Anomaly-10 jobs and the wrong-task ones separately"
            )
        benchmark = WRONG_TASK_BENCHMARK
    scored, records = run_live(
        detectors,
        jobs,
        num_envs=num_envs,
        policy_factory=policy_factory,
        max_steps=max_steps,
        env_kwargs=env_kwargs,
        env_factory=env_factory,
        threshold=threshold,
        vectorization=vectorization,
        progress=progress,
        backend=backend,
        wrong_task_factory=wrong_task_factory,
        unverified=unverified,
    )
    warmups = {name: detector_window(d) - 1 for name, d in detectors.items()}
    ablations = [name for name, d in detectors.items() if is_rcnf(d)]
    results = write_evaluation(scored, warmups, out_dir, ablations, split=split, benchmark=benchmark)
    path = Path(out_dir) / "live_episodes.json"
    path.write_text(json.dumps([e.summary() for e in records], indent=1, default=json_default))
    return results

"""Collecting expert demonstrations: worker processes, one part file per episode, resume, merge.

Every episode is a job ``(task, init state, seed)``. Workers write each finished episode to its own
part file (atomically) in ``<out>.parts/``; a rerun skips the jobs that already have one, so an
interrupted collection continues where it stopped. When all jobs are done, the parts are merged
into ``<out>`` (temp file, then rename) and removed. Only successful episodes are kept; failures are
reported with their task, init state, seed and reason (and saved to ``<out>.failures.json``).

Splits are by LIBERO init-state id (:data:`SPLITS`): demonstrations use ids 0-39, the benchmark's
held-out test episodes ids 40-49, with seeds from disjoint ranges.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from rcnf_gym.data.episodes import episode_index, episode_name, write_episode_file
from rcnf_gym.envs.tasks import (
    ALL_TASKS,
    FETCH_TASKS,
    INDEXED_TASKS,
    LIBERO10_TASKS,
    resolve_task,
    task_by_index,
)

SPLITS: dict[str, list[int]] = {
    "train": list(range(0, 30)),
    "val": list(range(30, 34)),
    "calib1": list(range(34, 37)),
    "calib2": list(range(37, 40)),
    "test": list(range(40, 50)),
}
DEMO_SPLITS = ("train", "val", "calib1", "calib2")
SEED_BASE = {"demo": 0, "benchmark": 5_000_000, "benchmark_val": 6_000_000, "wrong_task": 7_000_000}
MAX_STEPS = 520
IDLE_STEPS = 10  # steps after the expert is done, before success is read


def split_of(init_state_id: int) -> str:
    """The split an init-state id belongs to.

    >>> split_of(3), split_of(35), split_of(45)
    ('train', 'calib1', 'test')
    """
    for name, ids in SPLITS.items():
        if init_state_id in ids:
            return name
    raise ValueError(f"init_state_id={init_state_id} is in no split; expected 0-49")


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to roll out; with ``anomaly`` (and its kwargs as sorted pairs) under that anomaly."""

    task_index: int
    init_state_id: int
    seed: int
    anomaly: str = ""
    anomaly_kwargs: tuple[tuple[str, Any], ...] = ()

    @property
    def name(self) -> str:
        tag = "".join(f"_{v}" for _, v in self.anomaly_kwargs)
        anomaly = self.anomaly.rpartition(":")[2]  # a "module:Class" path: its class name
        return episode_name(
            self.task_index, self.init_state_id, self.seed, f"_{anomaly}{tag}" if anomaly else ""
        )


def parse_tasks(spec: str | Sequence[str]) -> list[int]:
    """``"all"`` (the ten LIBERO-10 tasks), ``"all+variants"``, ``"fetch"`` (Fetch pick-and-place), or
    indices/names/prompts, comma-separated.

    Indices run over :data:`~rcnf_gym.envs.tasks.INDEXED_TASKS`: 0-9 for LIBERO-10, 10-12 for the
    book task's variants, 13 for Fetch.

    >>> parse_tasks("5,10"), parse_tasks("all")[-1], len(parse_tasks("all+variants")), parse_tasks("fetch")
    ([5, 10], 9, 13, [13])
    """
    items = [spec] if isinstance(spec, str) else list(spec)
    out: list[int] = []
    for item in items:
        for part in str(item).split(","):
            part = part.strip()
            if part == "all":
                out += [t.index for t in LIBERO10_TASKS]
            elif part == "all+variants":
                out += [t.index for t in ALL_TASKS]
            elif part == "fetch":
                out += [t.index for t in FETCH_TASKS]
            elif part.isdigit() and int(part) < len(INDEXED_TASKS):
                out.append(INDEXED_TASKS[int(part)].index)
            elif part:
                out.append(resolve_task(part).index)
    return list(dict.fromkeys(out))


def demo_jobs(tasks: Iterable[int], episodes: int, splits: Sequence[str] = tuple(SPLITS)) -> list[EpisodeJob]:
    """``episodes`` jobs per task, cycling through the init states of ``splits``, distinct seeds.

    By default all 50 init states in order, so ``episodes=50`` runs each once: the ``test`` ones
    (40-49) are the expert's reference rollouts on the benchmark's init states (with other seeds
    than the benchmark's); training and calibration read only :data:`DEMO_SPLITS`.

    The seed is ``task * 10_000 + 100 * round + init_state_id`` (``round``: how many times the
    cycle has passed that init state), so a job is the same job whatever ``splits`` it came from:
    collecting more calibration episodes into an existing file adds rounds, never repeats one.

    >>> [(j.init_state_id, j.seed) for j in demo_jobs([5], 3)]
    [(0, 50000), (1, 50001), (2, 50002)]
    >>> [(j.init_state_id, j.seed) for j in demo_jobs([5], 4, splits=["calib1"])]
    [(34, 50034), (35, 50035), (36, 50036), (34, 50134)]
    """
    unknown = [s for s in splits if s not in SPLITS]
    if unknown or not splits:
        raise ValueError(f"splits={list(splits)!r}; expected a non-empty subset of {list(SPLITS)}")
    pool = [i for s in splits for i in SPLITS[s]]
    if episodes < 1 or episodes > 100 * len(pool):
        raise ValueError(f"episodes={episodes}; expected 1 to {100 * len(pool)} per task for these splits")
    return [
        EpisodeJob(
            task,
            pool[k % len(pool)],
            SEED_BASE["demo"] + task * 10_000 + 100 * (k // len(pool)) + pool[k % len(pool)],
        )
        for task in tasks
        for k in range(episodes)
    ]


# ----------------------------------------------------------------------------- rollout
def run_expert_episode(env, expert, job: EpisodeJob) -> dict[str, Any]:
    """Roll the expert out for one job; returns the episode dict with ``attrs`` (success, reason).

    Under an :class:`~rcnf_gym.wrappers.AnomalyInjectionWrapper` the per-frame ``anomaly_label`` and
    the anomaly's ``t_anomaly`` and parameters are recorded too.
    """
    from rcnf_gym.envs.adapter import adapter_for

    obs, info = env.reset(seed=job.seed, options={"init_state_id": job.init_state_id})
    expert.reset(job.seed)
    max_steps = env.unwrapped.spec_task.max_steps
    names = list(env.unwrapped.spec_task.object_names)
    rec: dict[str, list] = {
        k: [] for k in ("actions", "robot_state", "points", "object_poses", "phase", "is_success")
    }
    labelled = "anomaly_label" in info  # under an AnomalyInjectionWrapper: record the labels too
    if labelled:
        rec["anomaly_label"], rec["anomaly_active"] = [], []
    rec["states"] = []
    scene = adapter_for(env)
    idle = 0
    for _ in range(max_steps):
        action = np.asarray(expert(obs, info), dtype=np.float32)
        rec["actions"].append(action)
        rec["robot_state"].append(obs["robot_state"])
        rec["points"].append(obs["points"])
        rec["object_poses"].append([info["object_poses"].get(n, np.full(7, np.nan)) for n in names])
        rec["phase"].append(expert.phase)
        rec["is_success"].append(bool(info["is_success"]))
        rec["states"].append(scene.get_sim_state())
        if labelled:
            rec["anomaly_label"].append(info["anomaly_label"])
            rec["anomaly_active"].append(info["anomaly_active"])
        obs, _, _, truncated, info = env.step(action)
        if truncated:  # the anomaly's own scenario is over (the env itself has no horizon here)
            break
        if expert.done:
            idle += 1
            if idle >= IDLE_STEPS:
                break
    success = bool(info["is_success"]) and expert.done
    if labelled and env.anomaly.finished:
        reason = "the anomaly's scenario ended the episode"
    elif not expert.done:
        reason = f"expert not done after {max_steps} steps (stuck in phase {expert.phase!r})"
    elif not info["is_success"]:
        reason = "the env's own success check is false after release and retreat"
    else:
        reason = ""
    episode = {k: np.asarray(v) for k, v in rec.items()}
    if labelled:
        episode["anomaly_label"] = episode["anomaly_label"].astype(np.int8)
        episode["anomaly_active"] = episode["anomaly_active"].astype(bool)
    episode["object_names"] = names
    episode["attrs"] = {
        "task_index": job.task_index,
        "task_name": env.unwrapped.spec_task.name,
        "prompt": env.unwrapped.spec_task.prompt,
        "init_state_id": job.init_state_id,
        "seed": job.seed,
        "split": split_of(job.init_state_id),
        "success": success,
        "reason": reason,
        "expert_params": expert.params,
    }
    if labelled:
        anomaly = env.anomaly
        episode["attrs"].update(
            anomaly_type=anomaly.name,
            t_anomaly=int(env.t_anomaly),
            anomaly_params=anomaly.params(),
            anomaly_outcome=env.anomaly_outcome(),
        )
    return episode


_WORKER_ENVS: dict[int, Any] = {}


def make_task_env(task_index: int, **env_kwargs: Any):
    """The unwrapped env of any task index (:func:`~rcnf_gym.envs.tasks.task_by_index`): a LiberoEnv,
    or a FetchPickPlaceEnv for the Fetch task."""
    spec = task_by_index(task_index)
    if spec.family == "fetch":
        from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv

        return FetchPickPlaceEnv(task=spec.index, **env_kwargs)
    from rcnf_gym.envs.libero_env import LiberoEnv

    return LiberoEnv(task=spec.name, **env_kwargs)  # by name: an index means a LIBERO-10 index (0-9)


def _worker_env(task_index: int, env_kwargs: dict):
    """One env per worker process, rebuilt only when the task changes (scenes cost ~2 GB)."""
    if task_index not in _WORKER_ENVS:
        for old in _WORKER_ENVS.values():
            old.close()
        _WORKER_ENVS.clear()
        _WORKER_ENVS[task_index] = make_task_env(
            task_index, terminate_on_success=False, horizon=None, **env_kwargs
        )
    return _WORKER_ENVS[task_index]


def collect_one(
    job: EpisodeJob, parts_dir: str, env_kwargs: dict, keep_unverified: bool = False
) -> dict[str, Any]:
    """Run one job and write its part file (episode) or failure record; returns a summary.

    An anomalous episode is kept when its anomaly triggered and its outcome check did not fail
    (``keep_unverified``: kept all the same, its ``anomaly_outcome`` saying ``verified: false``).
    """
    from rcnf_gym.data.wrong_task import WRONG_TASK, run_wrong_task_episode
    from rcnf_gym.experts import make_expert

    env = _worker_env(job.task_index, env_kwargs)
    if job.anomaly and job.anomaly != WRONG_TASK:
        from rcnf_gym.wrappers.anomaly_injection import AnomalyInjectionWrapper

        env = AnomalyInjectionWrapper(env, job.anomaly, **dict(job.anomaly_kwargs))
    try:
        if job.anomaly == WRONG_TASK:  # not an env anomaly: another task's expert drives
            episode = run_wrong_task_episode(env, job)
        else:
            episode = run_expert_episode(env, make_expert(job.task_index), job)
        length = len(episode["actions"])
        verified = None
        if job.anomaly:  # anomalous episodes are kept if the anomaly happened and did what it says
            outcome = episode["attrs"].get("anomaly_outcome") or {}
            verified = outcome.get("verified")
            if episode["attrs"]["t_anomaly"] < 0:
                success, reason = False, "the anomaly never triggered"
            elif verified is False and not keep_unverified:
                measured = {k: v for k, v in outcome.items() if k != "verified"}
                success, reason = False, f"the anomaly's outcome was not verified ({measured})"
            else:
                success, reason = True, ""
        else:
            success, reason = episode["attrs"]["success"], episode["attrs"]["reason"]
    except Exception as err:  # a broken episode is reported, never kept
        episode, success, reason, length, verified = None, False, f"{type(err).__name__}: {err}", 0, None
    parts = Path(parts_dir)
    summary = {**asdict(job), "name": job.name, "success": success, "reason": reason, "length": length}
    if job.anomaly:
        summary["verified"] = verified
        summary["anomaly_type"] = (
            episode["attrs"].get("anomaly_type", job.anomaly) if episode else job.anomaly
        )
    if success:
        write_episode_file(parts / f"{job.name}.h5", [(job.name, episode)], {"part": True})
    else:
        tmp = parts / f".{job.name}.failed.tmp"
        tmp.write_text(json.dumps(summary))
        os.replace(tmp, parts / f"{job.name}.failed.json")
    return summary


# ----------------------------------------------------------------------------- collection
def parts_dir_for(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def done_jobs(out: Path) -> tuple[set[str], list[dict]]:
    """Names of jobs already finished (in ``out`` or its parts) and the failure records found."""
    names: set[str] = set()
    if out.is_file():
        names |= set(episode_index(out))
    failures = []
    parts = parts_dir_for(out)
    if parts.is_dir():
        for p in parts.iterdir():
            if p.suffix == ".h5" and not p.name.startswith("."):
                names.add(p.stem)
            elif p.name.endswith(".failed.json"):
                record = json.loads(p.read_text())
                failures.append(record)
                names.add(record["name"])
    if out.is_file() and Path(str(out) + ".failures.json").is_file():
        for record in json.loads(Path(str(out) + ".failures.json").read_text()):
            if record["name"] not in names:
                failures.append(record)
                names.add(record["name"])
    return names, failures


def collect(
    jobs: Sequence[EpisodeJob],
    out: str | Path,
    workers: int = 2,
    env_kwargs: dict | None = None,
    progress: bool = True,
    file_attrs: dict | None = None,
    keep_unverified: bool = False,
) -> dict[str, Any]:
    """Run the jobs not yet done, then merge everything into ``out``; returns a report (with the
    anomalies' verified rates, :func:`~rcnf_gym.data.verification.verification_rates`, when the jobs
    have anomalies; ``keep_unverified``: see :func:`collect_one`)."""
    from tqdm import tqdm

    out = Path(out)
    env_kwargs = dict(env_kwargs or {})
    parts = parts_dir_for(out)
    parts.mkdir(parents=True, exist_ok=True)
    finished, failures = done_jobs(out)
    todo = [j for j in jobs if j.name not in finished]
    summaries: list[dict] = []
    bar = tqdm(
        total=len(jobs), initial=len(jobs) - len(todo), unit="ep", desc="collect", disable=not progress
    )
    failed_before = {f["name"] for f in failures}
    ok = sum(1 for j in jobs if j.name in finished and j.name not in failed_before)

    def _update(summary: dict) -> None:
        nonlocal ok
        summaries.append(summary)
        ok += bool(summary["success"])
        bar.update(1)
        bar.set_postfix(success=f"{ok}/{bar.n}")
        if not summary["success"]:
            bar.write(
                f"failed: task {summary['task_index']} init {summary['init_state_id']} seed {summary['seed']}: {summary['reason']}"
            )

    if workers <= 1:
        for job in todo:
            _update(collect_one(job, str(parts), env_kwargs, keep_unverified))
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(collect_one, job, str(parts), env_kwargs, keep_unverified) for job in todo]
            for fut in as_completed(futures):
                _update(fut.result())
    bar.close()
    failures += [s for s in summaries if not s["success"]]
    rates = merge(out, jobs, failures, env_kwargs, file_attrs or {})
    report = {"jobs": len(jobs), "ran": len(todo), "kept": len(episode_index(out)), "failures": failures}
    if any(j.anomaly for j in jobs):
        report["verification"] = rates
    return report


def merge(
    out: Path, jobs: Sequence[EpisodeJob], failures: list[dict], env_kwargs: dict, extra: dict
) -> dict[str, dict]:
    """Fold the part files (and an existing ``out``) into a new ``out``, atomically; drop the parts.

    Returns the anomalies' verified rates over what ``out`` now holds and the episodes left out for
    an unverified outcome, which the file also records (:data:`~rcnf_gym.data.verification.VERIFICATION_ATTR`).
    """
    from rcnf_gym.data.verification import VERIFICATION_ATTR, verification_rates

    parts = parts_dir_for(out)
    sources = sorted(p for p in parts.glob("*.h5") if not p.name.startswith("."))
    if out.is_file():
        sources = [out, *sources]
    kept = {name: attrs for source in sources for name, attrs in episode_index(source).items()}
    unique = {f["name"]: f for f in failures}
    rates = verification_rates(kept.values(), unique.values())
    attrs = {
        "splits": SPLITS,
        "num_points": int(env_kwargs.get("num_points", 64)),
        "point_source": str(env_kwargs.get("point_source", "geometry")),
        "created_with": "rcnf-gym",
        **extra,
    }
    if rates:
        attrs[VERIFICATION_ATTR] = json.dumps(rates)
    write_episode_file(out, [], attrs, copy_from=sources)  # reads the old ``out``, then replaces it
    failures_path = Path(str(out) + ".failures.json")
    tmp = failures_path.with_name(failures_path.name + ".tmp")
    tmp.write_text(json.dumps(sorted(unique.values(), key=lambda f: f["name"]), indent=1))
    os.replace(tmp, failures_path)
    shutil.rmtree(parts, ignore_errors=True)
    return rates

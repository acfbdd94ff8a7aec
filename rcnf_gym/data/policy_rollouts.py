"""A learned policy's own rollouts: the policy-failure benchmark (``build-benchmark --policy``).

No anomaly is injected: the trained policy (:mod:`rcnf_gym.policies`) runs on held-out init
states with seeds of their own, and each episode is labelled success or failure by LIBERO's own
predicate (the episode ends :data:`~rcnf_gym.data.rollout.IDLE_STEPS` steps after the predicate
first holds, or after the task's ``max_steps``; ``success`` is the predicate then). The file has the
benchmark layout, with ``benchmark = "policy-rollouts"`` and the policy's path; failed episodes carry
no per-frame label (the failure-prediction protocol defines it).

``split``: ``test`` (init states 40-49, what is reported), ``val`` (30-33, for choosing settings),
``calib`` (34-39: the successful rollouts a detector is calibrated on in the policy's own setting).

>>> jobs = policy_jobs([5], episodes=3)
>>> [(j.init_state_id, j.anomaly) for j in jobs]
[(40, ''), (41, ''), (42, '')]
>>> sorted({j.init_state_id for j in policy_jobs([5], 6, split="calib")})
[34, 35, 36, 37, 38, 39]
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rcnf_gym.data.jobs import SEED_BASE, SPLITS, EpisodeJob
from rcnf_gym.data.parts import parts_dir_for

POLICY_BENCHMARK = "policy-rollouts"
"""the ``benchmark`` attribute of a ``build-benchmark --policy`` file"""
POLICY_SPLITS: dict[str, list[int]] = {
    "test": SPLITS["test"],
    "val": SPLITS["val"],
    "calib": SPLITS["calib1"] + SPLITS["calib2"],
}


def policy_jobs(tasks: Iterable[int], episodes: int = 10, split: str = "test") -> list[EpisodeJob]:
    """``episodes`` normal rollouts per task, cycling through the split's init states, each with
    a seed of its own (disjoint from the demonstrations' and the anomaly benchmark's)."""
    if episodes < 1:
        raise ValueError(f"episodes={episodes}; expected at least 1 per task")
    if split not in POLICY_SPLITS:
        raise ValueError(f"split={split!r}; expected one of {list(POLICY_SPLITS)}")
    pool = POLICY_SPLITS[split]
    base = SEED_BASE["policy" if split == "test" else f"policy_{split}"]
    return [
        EpisodeJob(task, pool[k % len(pool)], base + task * 10_000 + k)
        for task in tasks
        for k in range(episodes)
    ]


def success_by_task(index: Mapping[str, Mapping[str, Any]]) -> dict[str, tuple[int, int]]:
    """``task_name -> (successes, episodes)`` over an episode index
    (:func:`~rcnf_gym.data.episodes.episode_index`).

    >>> success_by_task({"a": {"task_name": "t", "success": True}, "b": {"task_name": "t", "success": False}})
    {'t': (1, 2)}
    """
    out: dict[str, list[int]] = {}
    for attrs in index.values():
        row = out.setdefault(str(attrs["task_name"]), [0, 0])
        row[0] += bool(attrs.get("success"))
        row[1] += 1
    return {k: (v[0], v[1]) for k, v in sorted(out.items())}


def success_table(path: str | Path) -> str:
    """A markdown table of the policy's success rate per task in a policy-rollout file."""
    from rcnf_gym.data.episodes import episode_index
    from rcnf_gym.envs.tasks import find_task

    def order(name: str) -> tuple[int, str]:
        spec = find_task(name)
        return (spec.index if spec else 1_000, name)

    def label(name: str) -> str:
        spec = find_task(name)
        return f"{spec.index}: {spec.prompt}" if spec else name

    rows = success_by_task(episode_index(path))
    lines = ["| task | success | episodes | rate |", "|---|---|---|---|"]
    for name in sorted(rows, key=order):
        ok, n = rows[name]
        lines.append(f"| {label(name)} | {ok} | {n} | {ok / n:.2f} |")
    ok, n = sum(r[0] for r in rows.values()), sum(r[1] for r in rows.values())
    if n:
        lines.append(f"| all | {ok} | {n} | {ok / n:.2f} |")
    return "\n".join(lines)


def collect_policy_rollouts(
    policy: str | Path,
    out: str | Path,
    tasks: Iterable[int],
    episodes: int = 10,
    split: str = "test",
    workers: int = 2,
    env_kwargs: dict | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Roll the trained policy out (:func:`policy_jobs`) into ``out``, every episode kept with its
    success label; resumable as every collection (:func:`~rcnf_gym.data.collect.collect`);
    returns its report."""
    attrs = {"benchmark": POLICY_BENCHMARK, "benchmark_split": split}
    jobs = policy_jobs(list(tasks), episodes, split)
    return collect_with_policy(policy, out, jobs, attrs, workers, env_kwargs, progress, keep_failures=True)


def collect_policy_demos(
    policy: str | Path,
    out: str | Path,
    jobs: Sequence[EpisodeJob],
    workers: int = 2,
    env_kwargs: dict | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """``collect --policy``: the policy's successful episodes of ``jobs`` as demonstrations (its
    failures reported and left out), to train and calibrate detectors on the policy's own
    successes, as FailDetect does."""
    return collect_with_policy(policy, out, jobs, {}, workers, env_kwargs, progress, keep_failures=False)


def collect_with_policy(
    policy: str | Path,
    out: str | Path,
    jobs: Sequence[EpisodeJob],
    file_attrs: dict[str, Any],
    workers: int,
    env_kwargs: dict | None,
    progress: bool,
    keep_failures: bool,
) -> dict[str, Any]:
    """A collection driven by a trained policy. The policy is read and checked against the jobs'
    tasks and the env's ``num_points`` before any episode runs, and the file records which policy
    (path and SHA-256): adding another policy's episodes to it is refused."""
    from rcnf_gym.constants import NUM_POINTS
    from rcnf_gym.data.collect import collect
    from rcnf_gym.data.episodes import DEMONSTRATIONS, check_append_compatible
    from rcnf_gym.policies.runtime import load_policy, policy_file

    env_kwargs = dict(env_kwargs or {})
    num_points = int(env_kwargs.get("num_points", NUM_POINTS))
    load_policy(policy).check_fits((j.task_index for j in jobs), num_points)
    check_append_compatible(
        out,
        kind=str(file_attrs.get("benchmark", DEMONSTRATIONS)),
        split=file_attrs.get("benchmark_split"),
        num_points=num_points,
        point_source=env_kwargs.get("point_source", "geometry"),
    )
    path = str(policy_file(policy))
    digest = policy_digest(path)
    check_same_policy(out, digest)
    marker = parts_dir_for(Path(out)) / POLICY_MARKER
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(digest)
    return collect(
        jobs,
        out,
        workers=workers,
        env_kwargs=env_kwargs,
        progress=progress,
        file_attrs={**file_attrs, "policy": path, "policy_sha256": digest},
        policy=path,
        keep_failures=keep_failures,
    )


POLICY_MARKER = "POLICY_SHA256"
"""the file in a policy collection's part folder naming the policy its parts come from"""


def policy_digest(path: str | Path) -> str:
    """The SHA-256 of a policy checkpoint's bytes: which policy a rollout file holds."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_same_policy(out: str | Path, digest: str) -> None:
    """Refuse to add rollouts of one policy to a file (or an interrupted collection) of another,
    or to a file of the experts' episodes."""
    from rcnf_gym.data.episodes import file_attrs
    from rcnf_gym.errors import WrongFileKindError

    out = Path(out)
    found = file_attrs(out).get("policy_sha256") if out.is_file() else None
    if out.is_file() and found is None:
        raise WrongFileKindError(
            out, "the scripted experts' episodes", "a trained policy's; write to another --out"
        )
    marker = parts_dir_for(out) / POLICY_MARKER
    if found is None and marker.is_file():
        found = marker.read_text().strip()
    if found is not None and found != digest:
        raise WrongFileKindError(
            out,
            f"rollouts of another policy (sha256 {found[:12]}...)",
            f"rollouts of this one ({digest[:12]}...); write to another --out or remove it",
        )

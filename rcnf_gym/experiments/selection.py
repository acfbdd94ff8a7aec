"""One per-task detector from several candidate runs: each task's member taken from the first
candidate that has one, or (``select_on``) from the candidate that scores best on that task in a
validation evaluation. What ``rcnf-gym combine --select-on`` and an experiment's ``combine`` step do.

A task's figure is the mean of (AUC + AP) / 2 over the anomaly types scored on it:

>>> result = {"slippage": {"per_task": {"t0": {"auc": 0.9, "ap": 0.7}}},
...           "gripper_open": {"per_task": {"t0": {"auc": 0.5, "ap": 0.5}}},
...           "average": {"auc": 0.7, "ap": 0.6}}
>>> task_figures(result)
{'t0': 0.65}
>>> choose({"a": {"t0": 0.6, "t1": 0.9}, "b": {"t0": 0.7, "t1": 0.9}})
{'t0': 'b', 't1': 'a'}
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rcnf_gym.errors import BadValueError, MissingFileError, WrongFileKindError


def task_figures(result: Mapping[str, Any]) -> dict[str, float]:
    """Task name -> the mean of (AUC + AP) / 2 over the anomaly types of one detector's results."""
    sums: dict[str, list[float]] = {}
    for kind, entry in result.items():
        if kind == "average":
            continue
        for task, m in entry.get("per_task", {}).items():
            sums.setdefault(task, []).append((m["auc"] + m["ap"]) / 2)
    return {task: sum(v) / len(v) for task, v in sums.items()}


def choose(figures: Mapping[str, Mapping[str, float]]) -> dict[str, str]:
    """Task -> the candidate with the best figure on it (ties: the first candidate, so list the
    cheaper one first); the tasks are the first candidate's."""
    names = list(figures)
    first = figures[names[0]]
    return {task: max(names, key=lambda c: figures[c].get(task, float("-inf"))) for task in first}


def validation_results(path: str | Path) -> dict[str, Any]:
    """An evaluation's ``results.json``, refused unless its ``results.md`` says it is from a
    validation benchmark (``build-benchmark --split val``): choosing on the test episodes would tune
    on them."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "the results.json of an evaluation on a validation benchmark")
    table = path.with_name("results.md")
    if not table.is_file() or "val split" not in table.read_text():
        raise WrongFileKindError(
            path,
            "results of a test (or unknown) benchmark",
            "results on a validation benchmark (build-benchmark --split val)",
        )
    return json.loads(path.read_text())


def _members_by_task(detector: Any) -> dict[str, Any]:
    """Task -> the detector judging it (a per-task detector's members, or the detector itself)."""
    if getattr(detector, "kind", None) == "per_task":
        return {task: detector.member(task) for task in detector.tasks}
    return {task: detector for task in detector.tasks}


def combine_members(
    candidates: Sequence[str | Path],
    out: str | Path,
    select_on: str | Path | None = None,
    log: Callable[[str], None] = print,
) -> Any:
    """Join one member per task from ``candidates`` (run folders or checkpoints) into a
    :class:`~rcnf_gym.detectors.per_task.PerTaskDetector` saved to ``out`` (``OUT/model.pt``);
    returns it. A member that judges several tasks (a model shared by some tasks) is taken whole. Without ``select_on`` each task's member comes from the first candidate that knows
    the task; with it (a validation ``results.json`` that scored every candidate under its run
    folder's name) from the candidate with the best :func:`task_figures` on that task."""
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.per_task import PerTaskDetector
    from rcnf_gym.eval.evaluate import checkpoint_path, detector_names

    names = detector_names(candidates)
    by_task: dict[str, dict[str, Any]] = {}
    for path, name in zip(candidates, names, strict=True):
        ckpt = checkpoint_path(path)
        if not ckpt.is_file():
            raise MissingFileError(ckpt, "a trained detector: a run folder with model.pt, or a .pt file")
        by_task[name] = _members_by_task(load(ckpt))
    if select_on is None:
        picks: dict[str, str] = {}
        for name in names:
            for task in by_task[name]:
                picks.setdefault(task, name)
    else:
        results = validation_results(select_on)
        missing = [n for n in names if n not in results]
        if missing:
            raise BadValueError(
                f"{select_on}", sorted(results), f"results of every candidate; {missing} are not in it"
            )
        figures = {n: {t: f for t, f in task_figures(results[n]).items() if t in by_task[n]} for n in names}
        picks = choose(figures)
        for task, name in picks.items():
            said = "  ".join(f"{n} {figures[n].get(task, float('nan')):.3f}" for n in names)
            log(f"{task[:60]:60s} {said}  -> {name}")
    members: dict[str, Any] = {}  # one entry per member detector, keyed by its first task
    owner: dict[int, str] = {}
    for task, name in picks.items():
        member = by_task[name].get(task)
        if member is None:
            raise BadValueError(
                f"candidate {name}", task, "a candidate that has a member for each task it is chosen for"
            )
        others = [t for t in member.tasks if picks.get(t) != name]
        if others:  # a member of several tasks is taken whole, for all of them or none
            raise BadValueError(
                f"candidate {name}",
                sorted(member.tasks),
                f"a member whose tasks are all taken from it; its member of {task} also judges {others}, "
                "taken from other candidates",
            )
        if id(member) not in owner:
            owner[id(member)] = task
            members[task] = member
    det = PerTaskDetector(members)
    written = det.save(checkpoint_path(out))
    log(f"{len(det.tasks)} tasks from {len(names)} candidates -> {written}")
    return det

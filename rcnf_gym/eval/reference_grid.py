"""Choosing ``rcnf-gym reference``'s ``k`` and ``reach`` on a validation benchmark: ``reference --grid``.

For each ``(k, reach)`` the calibration windows become the reference and set the thresholds
(:func:`~rcnf_gym.detectors.state_reference.calibrated_settings`: the base detector scores them
once, not once a setting), and the validation episodes are scored from the base detector's
per-frame scores that ``rcnf-gym evaluate`` cached (only their robot states are read): the pooled
frame AUC / AP of :func:`~rcnf_gym.eval.metrics.summarize`, and the per-episode TPR / TNR at the
calibrated thresholds. The best setting is the one with the best (AUC + AP) / 2 averaged over the
anomaly types. A benchmark file of the test split is refused: the test episodes are for the chosen
setting, not for choosing it.

>>> row = GridRow(5, 0.9, {"average": {"auc": 0.9, "ap": 0.7, "tpr": 1.0, "tnr": 0.5}})
>>> row.figure, row.label
(0.8, 'k=5 reach=0.9')
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

GRID_MD, GRID_JSON = "grid.md", "grid.json"
"""The files ``reference --grid`` writes into its output folder (beside ``model.pt``)."""


@dataclass
class GridRow:
    """One setting's results on the validation benchmark (``k=None``: the base detector alone)."""

    k: int | None
    reach: float | None
    results: dict

    @property
    def label(self) -> str:
        return "base" if self.k is None else f"k={self.k} reach={self.reach}"

    @property
    def average(self) -> dict:
        return self.results.get("average", {})

    @property
    def figure(self) -> float:
        """(AUC + AP) / 2, pooled over the frames and averaged over the anomaly types."""
        return (self.average.get("auc", float("nan")) + self.average.get("ap", float("nan"))) / 2


@dataclass
class ReferenceGrid:
    """Every row of a grid, the base detector's first, and the best setting's calibrated detector."""

    rows: list[GridRow]
    best: Any
    benchmark: str
    tasks: list[str] | None = None
    """The tasks scored, where they are only some of the benchmark's (the base knows only those)."""

    @property
    def best_row(self) -> GridRow:
        return next(r for r in self.rows if r.k == self.best.k and r.reach == self.best.reach)


def check_validation_benchmark(path: str | Path) -> None:
    """Refuse a benchmark file of the test split (its ``benchmark_split`` attribute; files that
    record none are test benchmarks) and a file with no anomalous episode."""
    from rcnf_gym.data.benchmark import benchmark_split
    from rcnf_gym.errors import WrongFileKindError
    from rcnf_gym.eval.evaluate import check_benchmark

    check_benchmark(path)
    split = benchmark_split(path)
    if split == "test":
        raise WrongFileKindError(
            path,
            "a benchmark of the test split (choosing a setting on it would tune on the test episodes)",
            "a validation benchmark (`rcnf-gym build-benchmark --split val`) for --val-benchmark",
        )


def reference_grid(
    detector: str | Path,
    data: str | Path,
    benchmark: str | Path,
    eval_dir: str | Path,
    ks: Sequence[int] = (5,),
    reaches: Sequence[float | None] = (0.9,),
    calibration: Any = None,
    stride: int = 1,
    log: Callable[[str], None] | None = None,
) -> ReferenceGrid:
    """Every ``(k, reach)`` of ``ks`` x ``reaches`` of ``detector`` (the base: a run folder or a
    checkpoint), its reference and thresholds from ``data``'s calib1/calib2 windows
    (``calibration``: :class:`~rcnf_gym.detectors.training.CalibrationOptions`), scored on the
    validation ``benchmark`` from the base's scores that ``evaluate(benchmark, [detector], eval_dir)``
    cached (the episodes of the tasks the base knows, as its reference is: ``evaluate(...,
    tasks=...)`` of those tasks is enough); ``log``: each row's line as it is done."""
    from rcnf_gym.data.episodes import iter_episodes
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.state_reference import calibrated_settings, check_neighbours
    from rcnf_gym.detectors.training import CalibrationOptions, calibration_splits_or_error, open_splits
    from rcnf_gym.eval.evaluate import cached_scores, checkpoint_path
    from rcnf_gym.eval.metrics import summarize
    from rcnf_gym.eval.offline import referenced_episode, score_benchmark
    from rcnf_gym.monitoring import detector_window, threshold_at

    calibration = calibration or CalibrationOptions()
    check_validation_benchmark(benchmark)
    base = load(checkpoint_path(detector))
    window = detector_window(base)
    cached = cached_scores(detector, benchmark, eval_dir)  # before the calibration windows are scored
    splits = open_splits(data, window, stride, getattr(base, "tasks", None), pad_start=True)
    calibration_splits_or_error(splits, data, "reference")
    check_neighbours(ks, splits, calibration.split_calibration, data)
    names, tasks = _episodes_of(base, benchmark)
    episodes = list(score_benchmark(base, benchmark, cached=cached, names=names))
    robot_states = {
        name: ep["robot_state"] for name, ep in iter_episodes(benchmark, ("robot_state",)) if name in names
    }
    rows = [GridRow(None, None, summarize(episodes, window - 1))]
    if log:
        log(row_line(rows[0]))
    best = None
    settings = [(k, reach) for k in ks for reach in reaches]
    for det in calibrated_settings(
        base,
        splits["calib1"],
        splits["calib2"],
        settings,
        alpha=calibration.alpha,
        level=calibration.level,
        pooled=False if calibration.split_calibration else None,
    ):
        referenced = []
        for e in episodes:
            episode = {"robot_state": robot_states[e.name], "attrs": {"task_name": e.task}}
            scores = referenced_episode(det, episode, e.scores)
            threshold = threshold_at(det, e.task, np.arange(len(scores)))
            referenced.append(replace(e, scores=scores, threshold=threshold))
        rows.append(GridRow(det.k, det.reach, summarize(referenced, window - 1)))
        if log:
            log(row_line(rows[-1]))
        if best is None or rows[-1].figure > best[0]:  # ties: the first (list cheaper settings first)
            best = (rows[-1].figure, det)
    if best is None:
        from rcnf_gym.errors import BadValueError

        raise BadValueError("--k/--reach", settings, "at least one setting")
    chosen = best[1]
    chosen.calibration["selected_on"] = {
        "benchmark": str(benchmark),
        "figure": "(auc + ap) / 2, average",
        "value": float(best[0]),
        "settings": [[k, reach] for k, reach in settings],
    }
    return ReferenceGrid(rows, chosen, str(benchmark), tasks)


def _episodes_of(base: Any, benchmark: str | Path) -> tuple[list[str], list[str] | None]:
    """The benchmark's episodes of the tasks the base detector knows (as the reference's
    calibration windows are), and those tasks where they are only some of the file's (else ``None``)."""
    from rcnf_gym.data.episodes import episode_index
    from rcnf_gym.errors import WrongFileKindError

    index = episode_index(benchmark)
    has = list(dict.fromkeys(str(a.get("task_name", "")) for a in index.values()))
    known = getattr(base, "tasks", None)
    if not known:
        return list(index), None
    tasks = [t for t in has if t in set(known)]
    if not tasks:
        raise WrongFileKindError(
            benchmark,
            f"no episode of the detector's tasks {list(known)} (it has {has})",
            "a validation benchmark of the tasks the detector knows",
        )
    names = [n for n, a in index.items() if a.get("task_name") in tasks]
    return names, (tasks if len(tasks) < len(has) else None)


def row_line(row: GridRow) -> str:
    """One row as a line of text: the setting, AUC/AP per anomaly type, TPR/TNR."""
    kinds = "  ".join(f"{kind} {m['auc']:.3f}/{m['ap']:.3f}" for kind, m in row.results.items())
    avg = row.average
    return (
        f"{row.label}: {kinds}  tpr {avg.get('tpr', float('nan')):.3f} tnr {avg.get('tnr', float('nan')):.3f}"
    )


def grid_table(grid: ReferenceGrid) -> str:
    """Markdown: one row per setting, pooled AUC / AP per anomaly type and averaged, TPR / TNR."""
    from rcnf_gym.eval.report import ANOMALY_TITLES

    kinds = sorted({k for r in grid.rows for k in r.results if k != "average"}) + ["average"]
    head = (
        "| setting | k | reach | "
        + " | ".join(f"{ANOMALY_TITLES.get(k, k)} AUC | AP" for k in kinds)
        + " | TPR | TNR | (AUC+AP)/2 |"
    )
    rule = "|---|---|---|" + "---|---|" * len(kinds) + "---|---|---|"
    lines = [head, rule]
    chosen = grid.best_row
    for row in grid.rows:
        cells = [
            f"{row.results[k]['auc']:.4f} | {row.results[k]['ap']:.4f}" if k in row.results else "- | -"
            for k in kinds
        ]
        name = f"**{row.label}** (chosen)" if row is chosen else row.label
        k = "-" if row.k is None else str(row.k)
        reach = "-" if row.k is None else str(row.reach)
        lines.append(
            f"| {name} | {k} | {reach} | "
            + " | ".join(cells)
            + f" | {row.average.get('tpr', float('nan')):.3f} | {row.average.get('tnr', float('nan')):.3f}"
            f" | {row.figure:.4f} |"
        )
    where = grid.benchmark if grid.tasks is None else f"{grid.benchmark}, tasks {', '.join(grid.tasks)} only"
    title = (
        f"**State reference settings on {where}** (pooled frame AUC / AP; per episode TPR / TNR "
        "at the calibrated thresholds; base: the detector alone)"
    )
    return f"{title}\n\n" + "\n".join(lines) + "\n"


def write_grid(grid: ReferenceGrid, out_dir: str | Path) -> tuple[Path, Path]:
    """``grid.md`` (:func:`grid_table`) and ``grid.json`` (every row's results, and the chosen
    setting) in ``out_dir``."""
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / GRID_MD, out / GRID_JSON
    md.write_text(grid_table(grid))
    chosen = grid.best_row
    record = {
        "benchmark": grid.benchmark,
        "tasks": grid.tasks,
        "chosen": {"k": chosen.k, "reach": chosen.reach, "figure": chosen.figure},
        "rows": [{"k": r.k, "reach": r.reach, "figure": r.figure, "results": r.results} for r in grid.rows],
    }
    js.write_text(json.dumps(record, indent=2))
    return md, js

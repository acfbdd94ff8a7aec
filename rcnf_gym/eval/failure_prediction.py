"""Failure prediction on a learned policy's own rollouts, as FailDetect evaluates it.

A policy-rollout file (``build-benchmark --policy``) holds episodes that succeeded or failed on
their own, no anomaly injected. A detector predicts a failure when its score crosses its threshold
(after the window's warm-up) anywhere in the episode. Per episode, then:

- ``tpr``: the share of failed episodes with an alarm; ``tnr``: the share of successful ones
  without; ``balanced_accuracy``: their mean;
- ``detection_fraction``: the first alarm's step as a fraction of its (failed) episode's length,
  and ``steps_before_end``: how many steps before the episode's end it came (means over the
  detected failures);
- ``episode_auc``: ROC-AUC of each episode's largest margin ``max_t (score_t - threshold_t)``,
  failures against successes (threshold-free in effect: how well the detector ranks episodes).

Successful episodes end :data:`~rcnf_gym.data.rollout.IDLE_STEPS` steps after LIBERO's predicate
first holds, failed ones run the task's full horizon, so a failed episode gives a detector more
frames to alarm in; that is the protocol's, and FailDetect's, own asymmetry.
:func:`length_matched` removes it: each failed episode is cut to its task's longest successful
episode in the same file (``evaluate --length-matched`` adds such a row for every detector).

The thresholds are the detector's own (calibrated on the expert demonstrations: the paper's
setting) or, with :func:`calibrate_on_rollouts`, recalibrated on the policy's own successful
rollouts of the calibration init states (34-39) at the same ``alpha``.

>>> import numpy as np
>>> first_alarm(np.array([0.0, 2.0, 3.0, 0.0]), 1.0, warmup=2)
2
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class RolloutScores:
    """One policy rollout's per-frame scores and thresholds, and whether it succeeded."""

    name: str
    task: str
    success: bool
    scores: np.ndarray
    threshold: float | np.ndarray

    @property
    def length(self) -> int:
        return len(self.scores)

    def margin(self) -> np.ndarray:
        return np.asarray(self.scores, np.float64) - np.asarray(self.threshold, np.float64)


def length_matched(episodes: Iterable[RolloutScores]) -> list[RolloutScores]:
    """``episodes`` with each failed one cut to its task's longest successful episode among them
    (a task without a success is left whole), so a failure gets no more frames to alarm in than a
    success does.

    >>> ok = RolloutScores("s", "A", True, np.zeros(3), 1.0)
    >>> failed = RolloutScores("f", "A", False, np.array([0.0, 0.0, 0.0, 5.0]), 1.0)
    >>> [e.length for e in length_matched([ok, failed])]
    [3, 3]
    """
    episodes = list(episodes)
    longest: dict[str, int] = {}
    for e in episodes:
        if e.success:
            longest[e.task] = max(longest.get(e.task, 0), e.length)
    out = []
    for e in episodes:
        cut = longest.get(e.task)
        if e.success or cut is None or e.length <= cut:
            out.append(e)
            continue
        threshold = e.threshold if np.ndim(e.threshold) == 0 else np.asarray(e.threshold)[:cut]
        out.append(RolloutScores(e.name, e.task, e.success, e.scores[:cut], threshold))
    return out


def first_alarm(scores: np.ndarray, threshold: float | np.ndarray, warmup: int) -> int:
    """The first frame at or after ``warmup`` whose score is above its threshold; -1 if none."""
    from rcnf_gym.monitoring import frame_verdicts

    alarms = frame_verdicts(scores, threshold, window=1, warmup=warmup)
    hits = np.flatnonzero(alarms)
    return int(hits[0]) if len(hits) else -1


def failure_summary(episodes: Iterable[RolloutScores], warmup: int) -> dict[str, Any]:
    """The module's metrics over ``episodes``, and per task (``per_task``)."""
    episodes = list(episodes)
    out = _summary(episodes, warmup)
    out["per_task"] = {
        task: _summary([e for e in episodes if e.task == task], warmup)
        for task in sorted({e.task for e in episodes})
    }
    return out


def _summary(episodes: Sequence[RolloutScores], warmup: int) -> dict[str, Any]:
    failed = [e for e in episodes if not e.success]
    succeeded = [e for e in episodes if e.success]
    alarms_failed = [first_alarm(e.scores, e.threshold, warmup) for e in failed]
    alarms_ok = [first_alarm(e.scores, e.threshold, warmup) for e in succeeded]
    detected = [(t, e) for t, e in zip(alarms_failed, failed, strict=True) if t >= 0]
    nan = float("nan")
    tpr = float(np.mean([t >= 0 for t in alarms_failed])) if failed else nan
    tnr = float(np.mean([t < 0 for t in alarms_ok])) if succeeded else nan
    row = {
        "episodes": len(episodes),
        "failures": len(failed),
        "successes": len(succeeded),
        "tpr": tpr,
        "tnr": tnr,
        "balanced_accuracy": float(np.mean([tpr, tnr])) if failed and succeeded else nan,
        "detection_fraction": float(np.mean([t / e.length for t, e in detected])) if detected else nan,
        "steps_before_end": float(np.mean([e.length - t for t, e in detected])) if detected else nan,
        "episode_auc": nan,
    }
    if failed and succeeded:
        from sklearn.metrics import roc_auc_score

        peaks = [
            float(e.margin()[warmup:].max()) if e.length > warmup else -np.inf for e in failed + succeeded
        ]
        row["episode_auc"] = float(roc_auc_score([1] * len(failed) + [0] * len(succeeded), peaks))
    return row


def score_rollouts(
    detector: Any,
    path: str | Path,
    threshold: float | Mapping | None = None,
    cached: Mapping[str, np.ndarray] | None = None,
) -> list[RolloutScores]:
    """Every episode of a policy-rollout file, scored frame by frame with its threshold (the
    detector's calibrated one unless ``threshold`` is given)."""
    from rcnf_gym.data.episodes import episode_index
    from rcnf_gym.eval.offline import score_benchmark

    index = episode_index(path)
    return [
        RolloutScores(e.name, e.task, bool(index[e.name].get("success")), e.scores, e.threshold)
        for e in score_benchmark(detector, path, threshold, cached)
    ]


def calibrate_on_rollouts(
    detector: Any, path: str | Path, alpha: float = 0.05, level: str = "episode"
) -> dict[str, float]:
    """Recalibrate ``detector`` (in place) on the successful rollouts of a policy-rollout file's
    calibration init states: calib1 (34-36) and calib2 (37-39); returns the thresholds.

    A task needs a successful rollout in either split, or in each where the detector keeps the
    splits apart (``calibration_splits_apart``: FailDetect's band); a policy that rarely succeeds
    on a task may have its successes in one split only."""
    from rcnf_gym.data.demos import HDF5WindowDataset
    from rcnf_gym.data.episodes import episode_index
    from rcnf_gym.errors import WrongFileKindError
    from rcnf_gym.monitoring import detector_window

    index = episode_index(path)
    ok = [n for n, a in index.items() if a.get("success")]
    window = detector_window(detector)
    pad = getattr(detector, "pad_start", False)
    splits = {
        s: HDF5WindowDataset(path, window, splits=[s], episodes=ok, pad_start=pad)
        for s in ("calib1", "calib2")
    }
    have = {name: {ds.episode_attrs[n]["task_name"] for n in ds.episode_names} for name, ds in splits.items()}
    apart = getattr(detector, "calibration_splits_apart", False)
    needed = set(getattr(detector, "tasks", None) or [])
    groups = list(have.items()) if apart else [("calib1 or calib2", set().union(*have.values()))]
    for name, tasks in groups:
        missing = sorted(needed - tasks) if needed else ([] if tasks else ["any"])
        if missing:
            raise WrongFileKindError(
                path,
                f"no successful {name} rollouts of tasks {missing}"
                + (f" ({type(detector).__name__} calibrates on each split apart)" if apart else ""),
                "a policy-rollout file of the calibration init states (`build-benchmark --policy RUN --split calib`)",
            )
    return detector.calibrate(splits["calib1"], splits["calib2"], alpha=alpha, level=level)


POLICY_CALIBRATED = "{} (policy-calibrated)"
"""The row name of a detector recalibrated on a policy's calibration rollouts."""


def policy_calibrated(
    detectors: Mapping[str, Any], calibration: str | Path, alpha: float = 0.05
) -> tuple[dict[str, Any], dict[str, str]]:
    """Copies of ``detectors`` recalibrated (:func:`calibrate_on_rollouts`) on the successful
    rollouts of a policy's calibration file, under their row names (``"NAME (policy-calibrated)"``),
    and, for a detector that cannot be recalibrated there, why: it keeps only its own row.

    The originals keep their thresholds; a :class:`~rcnf_gym.detectors.Detector` is copied through
    its checkpoint bytes, anything else with :func:`copy.deepcopy`."""
    import copy

    from rcnf_gym.detectors.base import Detector, from_bytes
    from rcnf_gym.errors import WrongFileKindError

    copies: dict[str, Any] = {}
    refused: dict[str, str] = {}
    for name, detector in detectors.items():
        twin = from_bytes(detector.to_bytes()) if isinstance(detector, Detector) else copy.deepcopy(detector)
        try:
            calibrate_on_rollouts(twin, calibration, alpha)
        except WrongFileKindError as exc:  # this detector only: the others' rows still come
            warnings.warn(f"{name}: no policy-calibrated row: {exc}", stacklevel=2)
            refused[name] = str(exc)
        else:
            copies[POLICY_CALIBRATED.format(name)] = twin
    return copies, refused


def not_recalibrated_notes(refused: Mapping[str, str]) -> str:
    """The lines ``results.md`` ends with, one per detector :func:`policy_calibrated` could not
    recalibrate."""
    return "".join(f"\n{name}: no policy-calibrated row ({why})\n" for name, why in refused.items())


def failure_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """One markdown row per detector (and calibration)."""
    lines = [
        "| detector | failures | successes | TPR | TNR | balanced acc. | episode AUC | first alarm (fraction of episode) | steps before end |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, row in results.items():
        lines.append(
            f"| {name} | {row['failures']} | {row['successes']} | {row['tpr']:.2f} | {row['tnr']:.2f} | "
            f"{row['balanced_accuracy']:.2f} | {row['episode_auc']:.3f} | {row['detection_fraction']:.2f} | "
            f"{row['steps_before_end']:.0f} |"
        )
    return "\n".join(lines)


def plot_rollout_scores(
    episodes: Sequence[RolloutScores], out: str | Path, title: str, warmup: int, per_group: int = 8
) -> Path:
    """Score minus threshold over time (a symmetric log axis) for up to ``per_group`` successes
    (top) and failures (bottom); the threshold is the line at 0 and each episode's first alarm is
    marked."""
    from rcnf_gym.plotting import pyplot, save_figure

    plt = pyplot()

    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for ax, success in zip(axes, (True, False), strict=True):
        group = [e for e in episodes if e.success == success][:per_group]
        for e in group:
            (line,) = ax.plot(e.margin(), linewidth=1)
            t = first_alarm(e.scores, e.threshold, warmup)
            if t >= 0:
                ax.plot([t], [e.margin()[t]], marker="o", color=line.get_color(), markersize=4)
        margins = np.concatenate([np.abs(e.margin()) for e in group]) if group else np.ones(1)
        # symmetric log: scores of one detector range over orders of magnitude between episodes
        ax.set_yscale("symlog", linthresh=max(1e-3, 0.1 * float(np.median(margins))))
        ax.axhline(0.0, color="k", linestyle=":", linewidth=1)
        ax.axvspan(0, warmup, color="0.9")
        ax.set_ylabel(
            f"{'successes' if success else 'failures'} ({len(group)})\nscore - threshold", fontsize=8
        )
    axes[-1].set_xlabel("step (dotted: threshold, dot: first alarm, grey: window warm-up)")
    fig.suptitle(title, fontsize=9)
    return save_figure(fig, out)


def evaluate_failure_prediction(
    detectors: Sequence[str | Path],
    rollouts: str | Path,
    out: str | Path,
    calibration: str | Path | None = None,
    alpha: float = 0.05,
    progress: bool = True,
    matched: bool = False,
) -> dict[str, dict[str, Any]]:
    """Every detector on the same policy rollouts: a row with its own thresholds and, with
    ``calibration`` (a policy-rollout file of the calibration init states), a row recalibrated on
    the policy's successful rollouts there; with ``matched``, each row again on the
    :func:`length_matched` episodes ("..., length-matched"). Writes ``OUT/results.md``, ``OUT/results.json`` and a
    score-curve plot per row; returns the rows by name."""
    import json

    from tqdm import tqdm

    from rcnf_gym.data.episodes import json_default
    from rcnf_gym.detectors import load
    from rcnf_gym.errors import check_fraction
    from rcnf_gym.eval.evaluate import checkpoint_path, detector_names
    from rcnf_gym.monitoring import detector_warmup, threshold_at

    check_fraction("--alpha", alpha)
    check_policy_rollouts(rollouts, "--benchmark")
    if calibration is not None:
        check_policy_rollouts(calibration, "--calibration", split="calib")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, Any]] = {}
    not_recalibrated: dict[str, str] = {}
    names = detector_names(detectors)
    for name, path in tqdm(
        list(zip(names, detectors, strict=True)), desc="failure prediction", disable=not progress
    ):
        detector = load(checkpoint_path(path))
        warmup = detector_warmup(detector)
        scored = score_rollouts(detector, rollouts)
        rows = {name: scored}
        if calibration is not None:
            copies, refused = policy_calibrated({name: detector}, calibration, alpha)
            not_recalibrated |= refused
            for row_name, twin in copies.items():
                rows[row_name] = [
                    RolloutScores(
                        e.name, e.task, e.success, e.scores, threshold_at(twin, e.task, np.arange(e.length))
                    )
                    for e in scored
                ]
        if matched:
            rows |= {f"{row_name}, length-matched": length_matched(eps) for row_name, eps in rows.items()}
        for row_name, episodes in rows.items():
            results[row_name] = failure_summary(episodes, warmup)
            slug = row_name.replace(", ", "_").replace(" ", "_").replace("(", "").replace(")", "")
            plot_rollout_scores(
                episodes, out / f"scores_{slug}.png", f"{row_name} on {Path(rollouts).name}", warmup
            )
    header = (
        f"Failure prediction on {Path(rollouts).name} (a learned policy's own rollouts): an alarm "
        f"anywhere in an episode predicts its failure"
        + (
            f"; policy-calibrated rows: thresholds from {Path(calibration).name} at alpha = {alpha}"
            if calibration
            else ""
        )
        + (
            "; length-matched rows: each failed episode cut to its task's longest successful one"
            if matched
            else ""
        )
        + ".\n\n"
    )
    (out / "results.md").write_text(
        header + failure_table(results) + "\n" + not_recalibrated_notes(not_recalibrated)
    )
    (out / "results.json").write_text(json.dumps(results, indent=1, default=json_default) + "\n")
    return results


def check_policy_rollouts(path: str | Path, flag: str, split: str | None = None) -> None:
    """Refuse a file that is not a policy-rollout file (of ``split``, if given)."""
    from rcnf_gym.data.episodes import file_attrs
    from rcnf_gym.data.policy_rollouts import POLICY_BENCHMARK
    from rcnf_gym.errors import MissingFileError, WrongFileKindError

    if not Path(path).is_file():
        raise MissingFileError(
            path, f"a policy-rollout file for {flag} (`rcnf-gym build-benchmark --policy RUN`)"
        )
    attrs = file_attrs(path)
    if attrs.get("benchmark") != POLICY_BENCHMARK:
        raise WrongFileKindError(
            path, f"a {attrs.get('benchmark', 'demonstrations')} file", f"a policy-rollout file for {flag}"
        )
    if split is not None and attrs.get("benchmark_split") != split:
        raise WrongFileKindError(
            path,
            f"policy rollouts of the {attrs.get('benchmark_split')!r} init states",
            f"rollouts of the {split!r} ones for {flag} (`build-benchmark --policy RUN --split {split}`)",
        )

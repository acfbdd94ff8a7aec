"""Tables (markdown + JSON) and plots of a benchmark evaluation.

Table 1 layout: one row per detector, AUC / AP per anomaly type and averaged. Table 2 (ablations)
is the same layout over the RC-NF variants. Per-episode statistics at the calibrated threshold go
in a second table. Plots: score curves with ``t_anomaly`` and the threshold marked, ROC and PR curves.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from rcnf_gym.eval.metrics import EpisodeScores

ANOMALY_TITLES = {
    "gripper_open": "Gripper Open",
    "slippage": "Gripper Slippage",
    "misplace": "Misplace",
    "spatial_misalignment": "Spatial Misalignment",
    "wrong_task": "Wrong-task rollout",
    "freeze": "Freeze",
    "push": "Push",
    "relocate": "Relocate",
    "fixture_change": "Fixture Change",
    "average": "Average",
}


def _kinds(results: Mapping[str, Mapping[str, dict]]) -> list[str]:
    kinds = sorted({k for summary in results.values() for k in summary if k != "average"})
    return kinds + ["average"]


def auc_ap_table(results: Mapping[str, Mapping[str, dict]], title: str, keys=("auc", "ap")) -> str:
    """Markdown: detectors x (AUC, AP) per anomaly type and the average (``keys``: which two figures,
    e.g. ``("task_auc", "task_ap")`` for the mean over tasks)."""
    kinds = _kinds(results)
    auc, ap = keys
    head = "| detector | " + " | ".join(f"{ANOMALY_TITLES.get(k, k)} AUC | AP" for k in kinds) + " |"
    rule = "|---|" + "---|---|" * len(kinds)
    rows = [
        f"| {name} | "
        + " | ".join(
            f"{summary[k][auc]:.4f} | {summary[k][ap]:.4f}" if k in summary else "- | -" for k in kinds
        )
        + " |"
        for name, summary in results.items()
    ]
    return f"**{title}**\n\n" + "\n".join([head, rule, *rows]) + "\n"


def per_task_table(results: Mapping[str, Mapping[str, dict]]) -> str:
    """Markdown: one row per detector and task, AUC / AP of each anomaly type on that task alone."""
    kinds = [k for k in _kinds(results) if k != "average"]
    head = "| detector | task | " + " | ".join(f"{ANOMALY_TITLES.get(k, k)} AUC | AP" for k in kinds) + " |"
    rows = [head, "|---|---|" + "---|---|" * len(kinds)]
    for name, summary in results.items():
        tasks = sorted({t for k in kinds for t in summary.get(k, {}).get("per_task", {})}, key=_task_order)
        for task in tasks:
            cells = []
            for k in kinds:
                m = summary.get(k, {}).get("per_task", {}).get(task)
                cells.append(f"{m['auc']:.3f} | {m['ap']:.3f}" if m else "- | -")
            rows.append(f"| {name} | {_task_label(task)} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def _task_order(task: str) -> tuple:
    from rcnf_gym.envs.tasks import find_task

    spec = find_task(task)
    return (0, spec.index, task) if spec is not None else (1, 0, task)


def _task_label(task: str) -> str:
    """``5 (STUDY_SCENE1_pick_up_the_book...)``: the task's index and the start of its name."""
    from rcnf_gym.envs.tasks import find_task

    spec = find_task(task)
    short = task if len(task) <= 40 else task[:37] + "..."
    return f"{spec.index} ({short})" if spec is not None else short


def episode_table(results: Mapping[str, Mapping[str, dict]]) -> str:
    """Markdown: onset AUC / AP, and per episode at the threshold: TPR, the share detected within
    20 steps of ``t_anomaly``, TNR, detection delay, false alarms."""
    head = (
        "| detector | anomaly | episodes | onset AUC | onset AP | TPR | detected within 20 steps | TNR "
        "| delay (steps) | delay (ms) | false alarms / normal episode |"
    )
    rows = [head, "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, summary in results.items():
        for kind, row in summary.items():
            if kind == "average":
                continue
            rows.append(
                f"| {name} | {ANOMALY_TITLES.get(kind, kind)} | {row['episodes']} (+{row['normal_episodes']} normal) | "
                f"{row.get('onset_auc', float('nan')):.3f} | {row.get('onset_ap', float('nan')):.3f} | "
                f"{row['tpr']:.3f} | {row.get('detected_within_20', float('nan')):.3f} | {row['tnr']:.3f} | {row['delay_steps']:.1f} | {row['delay_ms']:.0f} | "
                f"{row['false_alarms_per_normal_episode']:.2f} |"
            )
    return "\n".join(rows) + "\n"


def write_report(
    results: Mapping[str, Mapping[str, dict]],
    out_dir: str | Path,
    ablations: Sequence[str] = (),
    benchmark: str = "LIBERO-Anomaly-10",
) -> Path:
    """Write ``results.md`` and ``results.json``; returns the markdown path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    parts = [auc_ap_table(results, f"Table 1: frame-level ROC-AUC / AP on {benchmark}")]
    if ablations:
        parts.append(
            auc_ap_table({k: results[k] for k in ablations if k in results}, "Table 2: RC-NF ablations")
        )
    parts.append(
        auc_ap_table(
            results,
            "Table 1, per task: each task's AUC / AP on its own episodes, averaged over the tasks",
            keys=("task_auc", "task_ap"),
        )
    )
    parts.append("**Per episode, at the calibrated threshold**\n\n" + episode_table(results))
    parts.append(
        "**Per task: frame-level ROC-AUC / AP of each task's episodes**\n\n" + per_task_table(results)
    )
    md = out / "results.md"
    md.write_text("\n".join(parts))
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return md


def plot_score_curves(episodes: Sequence[EpisodeScores], out: str | Path, title: str, warmup: int) -> Path:
    """Score over time for a few episodes, ``t_anomaly`` (dashed) and the threshold (dotted) marked."""
    from rcnf_gym.plotting import pyplot, save_figure

    plt = pyplot()

    kinds = list(dict.fromkeys(e.anomaly or "normal" for e in episodes))
    fig, axes = plt.subplots(len(kinds), 1, figsize=(9, 2.4 * len(kinds)), sharex=True, squeeze=False)
    for ax, kind in zip(axes[:, 0], kinds, strict=True):
        for e in [e for e in episodes if (e.anomaly or "normal") == kind]:
            (line,) = ax.plot(e.scores, linewidth=1)
            if e.t_anomaly >= 0:
                ax.axvline(e.t_anomaly, color=line.get_color(), linestyle="--", linewidth=1)
            if np.ndim(e.threshold):
                ax.plot(e.threshold, color="k", linestyle=":", linewidth=1)
            else:
                ax.axhline(e.threshold, color="k", linestyle=":", linewidth=1)
        ax.axvspan(0, warmup, color="0.9")
        ax.set_ylabel(ANOMALY_TITLES.get(kind, kind), fontsize=8)
    axes[-1, 0].set_xlabel("frame (dashed: t_anomaly, dotted: threshold, grey: window warm-up)")
    fig.suptitle(title, fontsize=9)
    return save_figure(fig, out)


def plot_roc_pr(scored: Mapping[str, Sequence[EpisodeScores]], out: str | Path) -> Path:
    """ROC and PR curves per anomaly type, one line per detector (scikit-learn's curves)."""
    from rcnf_gym.plotting import pyplot, save_figure

    plt = pyplot()
    from sklearn.metrics import precision_recall_curve, roc_curve

    kinds = sorted({e.anomaly for eps in scored.values() for e in eps if e.anomaly})
    fig, axes = plt.subplots(2, len(kinds), figsize=(4 * len(kinds), 7), squeeze=False)
    for j, kind in enumerate(kinds):
        for name, eps in scored.items():
            abnormal = [e for e in eps if e.anomaly == kind]
            tasks = {e.task for e in abnormal}
            group = abnormal + [e for e in eps if not e.anomaly and e.task in tasks]
            s = np.concatenate([e.scores for e in group])
            y = np.concatenate([e.labels for e in group])
            fpr, tpr, _ = roc_curve(y, s)
            prec, rec, _ = precision_recall_curve(y, s)
            axes[0, j].plot(fpr, tpr, label=name)
            axes[1, j].plot(rec, prec, label=name)
        axes[0, j].set_title(ANOMALY_TITLES.get(kind, kind), fontsize=9)
        axes[0, j].set_xlabel("false positive rate")
        axes[0, j].set_ylabel("true positive rate")
        axes[1, j].set_xlabel("recall")
        axes[1, j].set_ylabel("precision")
        axes[0, j].legend(fontsize=7)
    return save_figure(fig, out)


def plot_per_task_auc(
    results: Mapping[str, Mapping[str, dict]],
    detectors: Sequence[str],
    out: str | Path,
    anomalies: Sequence[str] = ("gripper_open", "slippage"),
) -> Path:
    """Per-task frame ROC-AUC of ``detectors`` side by side, from an evaluation's ``results.json``:
    one panel per anomaly type, one group of bars per task (its index), one bar per detector."""
    from rcnf_gym.plotting import pyplot, save_figure

    plt = pyplot()

    from rcnf_gym.envs.tasks import find_task
    from rcnf_gym.errors import BadValueError

    missing = [d for d in detectors if d not in results]
    if missing:
        raise BadValueError("detectors", missing, f"names in the results: {', '.join(sorted(results))}")
    kinds = [k for k in anomalies if k in results[detectors[0]]]
    if not kinds:
        raise BadValueError("anomalies", list(anomalies), f"types in the results: {_kinds(results)}")
    fig, axes = plt.subplots(len(kinds), 1, figsize=(10, 3.2 * len(kinds)), sharex=True, squeeze=False)

    def index(task: str) -> int | str:
        spec = find_task(task)
        return task if spec is None else spec.index

    for ax, kind in zip(axes[:, 0], kinds, strict=True):
        tasks = sorted(results[detectors[0]][kind]["per_task"], key=lambda t: str(index(t)).zfill(3))
        x = np.arange(len(tasks))
        width = 0.8 / len(detectors)
        for i, name in enumerate(detectors):
            per_task = results[name].get(kind, {}).get("per_task", {})
            heights = [per_task.get(t, {}).get("auc", np.nan) for t in tasks]
            ax.bar(x + (i - (len(detectors) - 1) / 2) * width, heights, width, label=name)
        ax.axhline(0.5, color="grey", lw=0.8, ls=":")
        ax.set_ylim(0, 1.2)
        ax.set_yticks(np.linspace(0, 1, 6))
        ax.set_ylabel("frame ROC-AUC")
        ax.set_title(ANOMALY_TITLES.get(kind, kind))
        ax.set_xticks(x, [str(index(t)) for t in tasks])
    axes[-1, 0].set_xlabel("task")
    axes[0, 0].legend(ncol=len(detectors), fontsize=8, loc="upper center")
    return save_figure(fig, out)

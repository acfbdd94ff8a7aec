"""The page ``rcnf-gym diagnose`` prints and writes (``diagnosis.md``): the result of
:func:`rcnf_gym.eval.diagnose.diagnose` as markdown tables and lists.

>>> fmt(0.12345), fmt(float("nan")), fmt(None)
('0.123', '-', '-')
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


def fmt(x: float | None, digits: int = 3) -> str:
    """``x`` to ``digits`` decimals; ``-`` for none or a NaN (no such frames)."""
    return "-" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def diagnosis_markdown(d: Mapping, title: str = "Diagnosis") -> str:
    """The result of :func:`~rcnf_gym.eval.diagnose.diagnose` as a markdown page (what ``rcnf-gym diagnose`` prints)."""
    lines = [f"# {title}", ""]
    if d.get("splits") is not None:
        lines += [
            "## Demonstration splits",
            "",
            "| split | windows | mean | median | p95 |",
            "|---|---|---|---|---|",
        ]
        for name, s in d["splits"].items():
            lines.append(
                f"| {name} | {s['windows']} | {fmt(s['mean'])} | {fmt(s['median'])} | {fmt(s['p95'])} |"
            )
        lines.append("")
    kinds = list(dict.fromkeys(k for row in d["tasks"] for k in row["anomalies"]))
    lines += [
        "## Per task (frame AUC / AP against the task's normal episodes)",
        "",
        "| task | " + " | ".join(kinds) + " | normal mean | normal p95 | threshold |",
        "|---" * (len(kinds) + 4) + "|",
    ]
    for row in d["tasks"]:
        cells = [
            f"{fmt(row['anomalies'][k]['auc'])} / {fmt(row['anomalies'][k]['ap'])}"
            if k in row["anomalies"]
            else "-"
            for k in kinds
        ]
        threshold = "band" if row["threshold"] is None else fmt(row["threshold"], 2)
        lines.append(
            f"| {row['label']} | "
            + " | ".join(cells)
            + f" | {fmt(row['normal_mean'], 2)} | {fmt(row['normal_p95'], 2)} | {threshold} |"
        )
    lines += ["", f"## Normal episodes with a score above {d['spike_level']:g} ({len(d['spikes'])})", ""]
    for s in d["spikes"]:
        lines.append(
            f"- {s['episode']}: max {s['max']:.1f} at frame {s['frame']} ({s['phase'] or 'no phase'}), "
            f"clipped points {s['clipped']}"
        )
    lines += [
        "",
        "## By expert phase",
        "",
        "AUC of each phase's frames against the task's normal frames (from frame "
        f"{d['warmup']} on; anomalies: from t_anomaly on), with the phase's frames, share and median score:",
        "",
    ]
    for row in d["phases"]["rows"]:
        cells = [
            f"{p or '?'} {fmt(c['auc'], 2)} ({c['frames']}, {c['share']:.0%}, median {fmt(c['median'], 2)})"
            for p, c in row["phases"].items()
        ]
        lines.append(f"- {row['label']} {row['kind']}: " + ", ".join(cells))
    for kind, phases in d["phases"]["mean"].items():
        lines.append(
            f"- mean over tasks, {kind}: " + ", ".join(f"{p or '?'} {fmt(a, 2)}" for p, a in phases.items())
        )
    hidden = "+".join(d["hidden"])
    lines += [
        "",
        f"## Without {hidden}",
        "",
        "Each anomaly's frames from t_anomaly on, pooled over its tasks, against those tasks' normal "
        f"frames from {d['warmup']} on (AUC / AP):",
        "",
        f"| anomaly | frames in {hidden} | all frames | without {hidden} |",
        "|---|---|---|---|",
    ]
    for kind, row in d["without_hidden"].items():
        lines.append(
            f"| {kind} | {row['hidden_share']:.0%} | {fmt(row['all']['auc'])} / {fmt(row['all']['ap'])} "
            f"| {fmt(row['without']['auc'])} / {fmt(row['without']['ap'])} |"
        )
    return "\n".join(lines) + "\n"

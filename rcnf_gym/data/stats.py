"""What an episode file holds: expert success per task, and the benchmark's anomaly statistics.

``rcnf-gym stats FILE`` prints both as markdown (the README's tables come from it):

- per task: episodes kept, failed (from ``<file>.failures.json``), success rate, episode length;
- for benchmark files, per anomaly (and compartment) and task: episodes, the share of abnormal
  frames, and the distribution of ``t_anomaly``; and how often each anomaly's outcome check held
  (:mod:`rcnf_gym.data.verification`).

>>> rows = [{"task": 5, "kept": 49, "failed": 1, "lengths": [300, 320]}]
>>> print(success_table(rows).splitlines()[-1])
| 5 | 49 / 50 | 98.0% | 310 | 300-320 |
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rcnf_gym.data.episodes import episode_index, file_attrs, open_episode_file
from rcnf_gym.data.verification import VERIFICATION_ATTR, episode_verified, rates_table, verification_rates


def failure_records(path: str | Path) -> list[dict[str, Any]]:
    """The failed jobs recorded beside an episode file (empty when there is no record)."""
    record = Path(str(path) + ".failures.json")
    if not record.is_file():
        return []
    try:
        return list(json.loads(record.read_text()))
    except json.JSONDecodeError as err:
        raise ValueError(
            f"{str(record)!r} is not valid JSON ({err}); expected a list of failure records"
        ) from err


def success_rows(path: str | Path) -> list[dict[str, Any]]:
    """Per task (normal episodes only): kept, failed and the kept episodes' lengths."""
    rows: dict[int, dict[str, Any]] = defaultdict(lambda: {"kept": 0, "failed": 0, "lengths": []})
    for attrs in episode_index(path).values():
        if attrs.get("anomaly_type"):
            continue
        row = rows[int(attrs["task_index"])]
        row["kept"] += 1
        row["lengths"].append(int(attrs["length"]))
    for failure in failure_records(path):
        if not failure.get("anomaly"):
            rows[int(failure["task_index"])]["failed"] += 1
    return [{"task": task, **rows[task]} for task in sorted(rows)]


def success_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: success rate and episode length (frames) per task."""
    lines = ["| task | successful / run | success | mean length | length range |", "|---|---|---|---|---|"]
    for r in rows:
        n = r["kept"] + r["failed"]
        lengths = np.asarray(r["lengths"])
        mean = f"{lengths.mean():.0f}" if len(lengths) else "-"
        span = f"{lengths.min()}-{lengths.max()}" if len(lengths) else "-"
        lines.append(
            f"| {r['task']} | {r['kept']} / {n} | {100 * r['kept'] / max(n, 1):.1f}% | {mean} | {span} |"
        )
    return "\n".join(lines) + "\n"


def anomaly_key(attrs: dict[str, Any]) -> str:
    """``"normal"``, the anomaly's name, or ``"spatial_misalignment/left"`` with its compartment."""
    kind = attrs.get("anomaly_type") or "normal"
    compartment = (attrs.get("anomaly_params") or {}).get("compartment")
    return f"{kind}/{compartment}" if compartment else kind


def benchmark_rows(path: str | Path) -> list[dict[str, Any]]:
    """Per (anomaly, task): episodes, frames, abnormal frames and the t_anomaly values."""
    index = episode_index(path)
    groups: dict[tuple[str, int], dict[str, Any]] = defaultdict(
        lambda: {"episodes": 0, "frames": 0, "abnormal": 0, "t_anomaly": []}
    )
    with open_episode_file(path) as f:
        for name, attrs in index.items():
            group = groups[(anomaly_key(attrs), int(attrs["task_index"]))]
            group["episodes"] += 1
            group["frames"] += int(attrs["length"])
            if "anomaly_label" in f["episodes"][name]:
                group["abnormal"] += int(np.asarray(f["episodes"][name]["anomaly_label"]).sum())
            if attrs.get("anomaly_type"):
                group["t_anomaly"].append(int(attrs["t_anomaly"]))
    return [{"anomaly": a, "task": t, **groups[(a, t)]} for a, t in sorted(groups)]


def benchmark_table(rows: Sequence[dict[str, Any]], by_task: bool = False) -> str:
    """Markdown: episodes, abnormal-frame share and t_anomaly quartiles per anomaly (and task)."""
    merged: dict[tuple, dict[str, Any]] = {}
    for r in rows:
        key = (r["anomaly"], r["task"]) if by_task else (r["anomaly"],)
        m = merged.setdefault(
            key, {"episodes": 0, "frames": 0, "abnormal": 0, "t_anomaly": [], "tasks": set()}
        )
        for k in ("episodes", "frames", "abnormal"):
            m[k] += r[k]
        m["t_anomaly"] += r["t_anomaly"]
        m["tasks"].add(r["task"])
    head = "| anomaly | task |" if by_task else "| anomaly | tasks |"
    lines = [
        f"{head} episodes | frames | abnormal frames | t_anomaly median [min, q1, q3, max] |",
        "|---|---|---|---|---|---|",
    ]
    for key, m in merged.items():
        t = np.asarray(m["t_anomaly"])
        dist = (
            f"{np.median(t):.0f} [{t.min()}, {np.percentile(t, 25):.0f}, {np.percentile(t, 75):.0f}, {t.max()}]"
            if len(t)
            else "-"
        )
        where = str(key[1]) if by_task else str(len(m["tasks"]))
        share = 100 * m["abnormal"] / max(m["frames"], 1)
        lines.append(f"| {key[0]} | {where} | {m['episodes']} | {m['frames']} | {share:.1f}% | {dist} |")
    return "\n".join(lines) + "\n"


def file_report(path: str | Path, by_task: bool = False) -> str:
    """The markdown report ``rcnf-gym stats`` prints for one file."""
    attrs = file_attrs(path)
    successes = success_rows(path)
    out = [
        f"# {Path(path).name}\n",
        "## Expert success (normal episodes)\n",
        success_table(successes) if successes else "No normal episodes in this file.\n",
    ]
    rows = benchmark_rows(path)
    anomalous = any(r["anomaly"] != "normal" for r in rows) or VERIFICATION_ATTR in attrs
    if attrs.get("benchmark") or anomalous:
        out += ["\n## Anomalies\n", benchmark_table(rows)]
        if by_task:
            out += ["\n", benchmark_table(rows, by_task=True)]
        failures = failure_records(path)
        rates = attrs.get(VERIFICATION_ATTR) or verification_rates(episode_index(path).values(), failures)
        if rates:
            out += ["\n## Verified injections (the anomaly did what it says)\n", rates_table(rates)]
        failed = [f for f in failures if f.get("anomaly")]
        if failed:
            unverified = sum(f.get("verified") is False for f in failed)
            out.append(
                f"\n{len(failed)} anomalous jobs left out ({unverified} with an unverified outcome; the others: "
                "the anomaly never triggered or the run broke).\n"
            )
        flagged = sum(episode_verified(a) is False for a in episode_index(path).values())
        if flagged:
            out.append(f"\n{flagged} kept episodes are flagged unverified (`--keep-unverified`).\n")
    return "".join(out)


def plot_t_anomaly(path: str | Path, out: str | Path) -> Path:
    """Histogram of t_anomaly per anomaly type (compartments pooled), one panel each."""
    from rcnf_gym.plotting import pyplot, save_figure

    plt = pyplot()

    values: dict[str, list[int]] = defaultdict(list)
    for r in benchmark_rows(path):
        if r["t_anomaly"]:
            values[r["anomaly"].split("/")[0]] += r["t_anomaly"]
    if not values:
        raise ValueError(f"{str(path)!r} has no anomalous episodes")
    fig, axes = plt.subplots(1, len(values), figsize=(4 * len(values), 3), squeeze=False)
    for ax, (kind, ts) in zip(axes[0], sorted(values.items()), strict=True):
        ax.hist(ts, bins=20, color="tab:red", alpha=0.8)
        ax.set(title=f"{kind} ({len(ts)} episodes)", xlabel="t_anomaly (frame)", ylabel="episodes")
    return save_figure(fig, out)

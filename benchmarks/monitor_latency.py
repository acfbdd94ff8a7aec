"""Batch-1 scoring latency of trained detectors side by side: what a monitor pays each step.

Each detector scores one window at a time (its own window length ``T``, the last frames of a
recorded demonstration of its tasks, so a k-NN searches its real reference) through
:func:`rcnf_gym.monitoring.score_batch`, the call every monitor makes. The detectors take turns in
alternating blocks of calls in one process, so load from other processes hits them alike: read the
ratios to the first detector. A monitor at 20 Hz has 50 ms a step.

    python benchmarks/monitor_latency.py --detectors runs/rcnf runs/faildetect runs/context \
        --data data/libero10_demos.h5 [--calls 400] [--threads 1]

Writes benchmarks/results/monitor_latency.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
from timing import markdown_table  # benchmarks/timing.py, beside this script

OUT = Path(__file__).parent / "results"


def _windows(det: Any, data: Path, count: int, seed: int = 0) -> list[dict[str, Any]]:
    """``count`` batch-1 windows of the detector's length, cut from demonstrations of its tasks."""
    from rcnf_gym.data.episodes import iter_episodes
    from rcnf_gym.monitoring import detector_window, padded_windows

    window = detector_window(det)
    known = set(getattr(det, "tasks", []) or [])
    rng = np.random.default_rng(seed)
    out: list[dict[str, Any]] = []
    for _, episode in iter_episodes(data, keys=["points", "robot_state"]):
        task = str(episode["attrs"]["task_name"])
        if known and task not in known:
            continue
        ends = rng.integers(0, len(episode["points"]), size=4)
        for p, s in zip(padded_windows(episode["points"], window, ends),
                        padded_windows(episode["robot_state"], window, ends), strict=True):  # fmt: skip
            out.append({"points": p[None], "robot_state": s[None], "task": [task]})
        if len(out) >= count:
            break
    if not out:
        raise SystemExit(f"{data}: no demonstration of the tasks of {type(det).__name__}")
    return [out[i % len(out)] for i in range(count)]


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--detectors", nargs="+", required=True, help="run folders or .pt files; the first is the reference"
    )
    parser.add_argument("--data", type=Path, required=True, help="demonstrations the windows are cut from")
    parser.add_argument("--calls", type=int, default=400, help="timed calls per detector")
    parser.add_argument("--block", type=int, default=20, help="calls per alternating block")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (a monitor's process)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()

    import torch

    from rcnf_gym.detectors import load
    from rcnf_gym.eval.evaluate import checkpoint_path, detector_names
    from rcnf_gym.monitoring import score_batch

    torch.set_num_threads(args.threads)
    names = detector_names(args.detectors)
    detectors = {name: load(checkpoint_path(run)) for name, run in zip(names, args.detectors, strict=True)}
    windows = {name: _windows(det, args.data, args.calls) for name, det in detectors.items()}
    for name, det in detectors.items():  # warm up: traced flows, k-NN indexes
        for w in windows[name][:10]:
            score_batch(det, w)
    times: dict[str, list[float]] = {name: [] for name in detectors}
    for start in range(0, args.calls, args.block):
        for name, det in detectors.items():
            for w in windows[name][start : start + args.block]:
                t0 = time.perf_counter()
                score_batch(det, w)
                times[name].append(time.perf_counter() - t0)
    first = names[0]
    ref = float(np.median(times[first]))
    rows = []
    for name, det in detectors.items():
        t = np.asarray(times[name]) * 1e3
        rows.append({
            "detector": name,
            "kind": det.kind,
            "window": int(det.window),
            "median_ms": float(np.median(t)),
            "p90_ms": float(np.percentile(t, 90)),
            "ratio_to_first": float(np.median(t)) / (ref * 1e3),
        })  # fmt: skip
    meta = {
        "command": "python benchmarks/monitor_latency.py "
        + " ".join(
            [
                "--detectors",
                *map(str, args.detectors),
                "--data",
                str(args.data),
                "--calls",
                str(args.calls),
                "--threads",
                str(args.threads),
            ]
        ),  # fmt: skip
        "commit": _commit(),
        "machine": f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} torch thread(s)",
        "calls": args.calls,
    }
    lines = [
        f"Batch-1 scoring latency (`{meta['command']}`, commit {meta['commit']}, {meta['machine']}); "
        f"ratio: median to {first}'s.",
        "",
        *markdown_table(
            {
                "detector": lambda r: r["detector"],
                "kind": lambda r: r["kind"],
                "T": lambda r: str(r["window"]),
                "median ms": lambda r: f"{r['median_ms']:.2f}",
                "p90 ms": lambda r: f"{r['p90_ms']:.2f}",
                f"x {first}": lambda r: f"{r['ratio_to_first']:.2f}",
            },
            rows,
        ),
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "monitor_latency.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    (args.out / "monitor_latency.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

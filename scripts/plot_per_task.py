"""Per-task AUC of several detectors side by side, from an ``rcnf-gym evaluate`` results.json.

    python scripts/plot_per_task.py [--results runs/tasks_demo/eval/results.json]
        [--detectors rcnf_shared rcnf_per_task rcnf_per_task_long mahalanobis] [--out FILE.png]

One panel per anomaly type, one group of bars per task (its index), one bar per detector: the
README's "One shared RC-NF or one per task?" figure.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rcnf_gym.envs.tasks import find_task  # noqa: E402
from rcnf_gym.eval.report import ANOMALY_TITLES  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--results", type=Path, default=Path("runs/tasks_demo/eval/results.json"))
    parser.add_argument(
        "--detectors",
        nargs="+",
        default=["rcnf_shared", "rcnf_per_task", "rcnf_per_task_long", "mahalanobis"],
    )
    parser.add_argument("--out", type=Path, default=Path("runs/tasks_demo/eval/per_task_auc.png"))
    args = parser.parse_args()
    results = json.loads(args.results.read_text())
    missing = [d for d in args.detectors if d not in results]
    if missing:
        raise SystemExit(f"error: {missing} not in {args.results}; it has {sorted(results)}")
    kinds = [k for k in ("gripper_open", "slippage") if k in results[args.detectors[0]]]
    fig, axes = plt.subplots(len(kinds), 1, figsize=(10, 3.2 * len(kinds)), sharex=True, squeeze=False)
    for ax, kind in zip(axes[:, 0], kinds, strict=True):
        tasks = sorted(results[args.detectors[0]][kind]["per_task"], key=lambda t: find_task(t).index)
        x = np.arange(len(tasks))
        width = 0.8 / len(args.detectors)
        for i, name in enumerate(args.detectors):
            per_task = results[name][kind]["per_task"]
            ax.bar(
                x + (i - (len(args.detectors) - 1) / 2) * width,
                [per_task[t]["auc"] for t in tasks],
                width,
                label=name,
            )
        ax.axhline(0.5, color="grey", lw=0.8, ls=":")
        ax.set_ylim(0, 1.2)
        ax.set_yticks(np.linspace(0, 1, 6))
        ax.set_ylabel("frame ROC-AUC")
        ax.set_title(ANOMALY_TITLES.get(kind, kind))
        ax.set_xticks(x, [str(find_task(t).index) for t in tasks])
    axes[-1, 0].set_xlabel("LIBERO-10 task")
    axes[0, 0].legend(ncol=len(args.detectors), fontsize=8, loc="upper center")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

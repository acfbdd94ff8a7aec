"""Pick, for each task, the per-task RC-NF that scores best on the validation benchmark; join them.

    python scripts/choose_per_task.py --results runs/val_eval/results.json \
        --candidates runs/rcnf_per_task runs/rcnf_per_task_h64 --out runs/rcnf_per_task_val

Each candidate is a ``train --per-task`` run directory (its members in ``RUN/tasks/TASK``) that the
results file (``rcnf-gym evaluate`` on ``data/libero_anomaly10_val.h5``) scored under the run
directory's name. A task's figure is the mean of (AUC + AP) / 2 over the anomaly types it has; the
best candidate's member is taken (ties: the first candidate, so list the cheaper one first). Prints
the choice and writes OUT/model.pt (what ``rcnf-gym combine`` writes). Never point it at the test benchmark's
results: that would tune on the test episodes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rcnf_gym.detectors import load
from rcnf_gym.detectors.per_task import PerTaskDetector
from rcnf_gym.eval.evaluate import checkpoint_path


def task_figures(result: dict) -> dict[str, float]:
    """Task name -> the mean of (AUC + AP) / 2 over the anomaly types scored on it."""
    sums: dict[str, list[float]] = {}
    for kind, entry in result.items():
        if kind == "average":
            continue
        for task, m in entry.get("per_task", {}).items():
            sums.setdefault(task, []).append((m["auc"] + m["ap"]) / 2)
    return {task: sum(v) / len(v) for task, v in sums.items()}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--results", type=Path, required=True, help="results.json of the validation run")
    parser.add_argument("--candidates", type=Path, nargs="+", required=True, help="per-task run directories")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    results = json.loads(args.results.read_text())
    if "val split" not in (args.results.parent / "results.md").read_text():
        raise SystemExit(f"{args.results} is not from a validation benchmark (build-benchmark --split val)")
    missing = [c.name for c in args.candidates if c.name not in results]
    if missing:
        raise SystemExit(f"{args.results} has no results for {missing}; it has {sorted(results)}")
    figures = {c: task_figures(results[c.name]) for c in args.candidates}
    chosen = []
    for task in sorted(figures[args.candidates[0]]):
        best = max(args.candidates, key=lambda c: figures[c].get(task, float("-inf")))  # first on ties
        member = best / "tasks" / task
        if not (member / "model.pt").is_file():
            raise SystemExit(f"{member / 'model.pt'} is missing")
        said = "  ".join(f"{c.name} {figures[c].get(task, float('nan')):.3f}" for c in args.candidates)
        print(f"{task[:60]:60s} {said}  -> {best.name}")
        chosen.append(str(member))
    det = PerTaskDetector({Path(m).name: load(Path(m) / "model.pt") for m in chosen})  # `rcnf-gym combine`
    print(f"{len(det.tasks)} tasks from {len(chosen)} detectors -> {det.save(checkpoint_path(args.out))}")


if __name__ == "__main__":
    main()

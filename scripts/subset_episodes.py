"""Copy some tasks' episodes of an episode file (demonstrations or benchmark) into a new file.

    python scripts/subset_episodes.py data/libero_anomaly10_val.h5 data/val_tasks012.h5 --tasks 0,1,2

For evaluating detectors that know only some tasks (a per-task run still training): ``rcnf-gym
evaluate`` scores every episode of its ``--benchmark``. The file attributes are kept; the new file is
written to a temporary name and renamed, so an interrupted copy leaves nothing half-written.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import h5py

from rcnf_gym.cli.train import task_names


def subset(source: Path, out: Path, tasks: list[str]) -> int:
    """Copy the episodes of ``tasks`` (task names) from ``source`` to ``out``; the number copied."""
    tmp = out.with_name(f".{out.name}.tmp")
    copied = 0
    with h5py.File(source, "r") as src, h5py.File(tmp, "w") as dst:
        dst.attrs.update(dict(src.attrs))
        episodes = dst.create_group("episodes")
        for name, group in src["episodes"].items():
            if group.attrs.get("task_name") in tasks:
                src.copy(group, episodes, name=name)
                copied += 1
    if not copied:
        tmp.unlink()
        raise SystemExit(f"error: {str(source)!r} has no episodes of the tasks {tasks}")
    os.replace(tmp, out)
    return copied


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("source", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument(
        "--tasks", required=True, help="indices or names, comma-separated (as `train --tasks`)"
    )
    args = parser.parse_args()
    n = subset(args.source, args.out, task_names(args.tasks))
    print(f"{n} episodes of {args.tasks} -> {args.out}")


if __name__ == "__main__":
    main()

"""Score a benchmark's episodes with per-task members before their combination exists, into the
evaluation's score cache (``member-FINGERPRINT.npz``, as ``rcnf-gym evaluate`` writes them for a
per-task combination): a later ``evaluate`` of the combination scores only the other members'
episodes. For a core left free while the last members train.

    python scripts/cache_member_scores.py --members runs/rcnf_per_task_e96/tasks/*/ \
        --benchmark data/libero_anomaly10_val.h5 --out runs/val_eval12

A member without ``model.pt`` (still training) is skipped; one already cached is not scored again.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tqdm import tqdm

from rcnf_gym.data.episodes import episode_index, open_episode_file, read_episode
from rcnf_gym.detectors import load
from rcnf_gym.eval.evaluate import checkpoint_path
from rcnf_gym.eval.offline import score_episode
from rcnf_gym.eval.score_cache import load_entry, save_entry, scoring_fingerprint
from rcnf_gym.monitoring import detector_window


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", nargs="+", required=True, help="per-task run directories")
    parser.add_argument("--benchmark", required=True)
    parser.add_argument("--out", required=True, help="the evaluation directory (its scores/ cache)")
    args = parser.parse_args()
    cache = Path(args.out) / "scores"
    index = episode_index(args.benchmark)
    for run in args.members:
        if not checkpoint_path(run).is_file():
            print(f"skip {run}: no model.pt yet")
            continue
        member = load(checkpoint_path(run))
        fingerprint = scoring_fingerprint(member, args.benchmark)
        if load_entry(cache, "member", fingerprint) is not None:
            print(f"cached already: {run}")
            continue
        tasks = set(member.tasks)
        names = [n for n, attrs in index.items() if attrs["task_name"] in tasks]
        window = detector_window(member)
        with open_episode_file(args.benchmark) as f:
            scores = {
                n: score_episode(member, read_episode(f["episodes"][n], ("points", "robot_state")), window)
                for n in tqdm(names, desc=Path(run).name[:40], unit="ep")
            }
        save_entry(cache, "member", fingerprint, scores)


if __name__ == "__main__":
    main()

"""Small episode files in the real HDF5 layout (random content) and a detector fitted on them in a
second: what the CLI tests feed the commands instead of LIBERO rollouts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from fake_episodes import fake_episode

DEMO_SPLITS = {"train": 4, "val": 1, "calib1": 3, "calib2": 3}


def write_demos(path, num_points=64, length=30, tasks=("TASK_A",), splits=DEMO_SPLITS, attrs=None):
    """A demonstrations file of ``fake_episode`` s (the real layout, random content)."""
    from rcnf_gym.data.episodes import write_episode_file

    episodes, k = [], 0
    for task in tasks:
        for split, n in splits.items():
            for _ in range(n):
                ep = fake_episode(length, task=task, seed=k, split=split, init_state_id=k)
                ep["points"] = ep["points"][:, :num_points]
                episodes.append((f"{task}_{k:03d}", ep))
                k += 1
    file_attrs = {"num_points": num_points, "point_source": "geometry"} | dict(attrs or {})
    write_episode_file(path, episodes, file_attrs)
    return Path(path)


def write_benchmark(path, anomalous=True, n=4, attrs=None, tasks=("TASK_A",), jump=0.8):
    """A benchmark file of ``n`` episodes of each of ``tasks``, every other one anomalous from frame
    15 on (none with ``anomalous=False``): its points move by ``jump``."""
    from rcnf_gym.data.episodes import write_episode_file

    episodes = []
    for i, task in enumerate(tasks):
        for k in range(n):
            ep = fake_episode(30, task=task, seed=100 + 10 * i + k, split="test", init_state_id=40 + k)
            if anomalous and k % 2:
                ep["points"][15:] += jump
                ep["anomaly_label"] = (np.arange(30) >= 15).astype(np.int8)
                ep["attrs"].update(anomaly_type="slippage", t_anomaly=15, anomaly_params={})
            episodes.append((f"ep{k}" if i == 0 else f"t{i}_ep{k}", ep))
    file_attrs = {"benchmark": "LIBERO-Anomaly-10", "num_points": 64, "point_source": "geometry"}
    write_episode_file(path, episodes, file_attrs | dict(attrs or {}))
    return Path(path)


def fit_mahalanobis(out, calibrated=True, seed=10, tasks=("TASK_A",)):
    """A Mahalanobis detector of ``tasks`` saved to ``out`` (a run folder or a .pt file)."""
    from rcnf_gym.data.windows import ArrayWindowDataset
    from rcnf_gym.detectors.baselines import MahalanobisDetector

    train = [fake_episode(30, seed=seed + k) for k in range(4)]
    windows = ArrayWindowDataset.from_episodes(
        [
            {"points": e["points"], "robot_state": e["robot_state"], "task": task}
            for task in tasks
            for e in train
        ],
        window=12,
    )
    det = MahalanobisDetector().fit(windows)
    if calibrated:
        det.thresholds = dict.fromkeys(tasks, 1e9)
    out = Path(out)
    return det.save(out if out.suffix == ".pt" else out / "model.pt")


def write_policy_rollouts(
    path, split="test", n=6, tasks=("TASK_A",), jump=0.8, failures=True, failed_split=None
):
    """A policy-rollout file (``build-benchmark --policy``'s layout) of ``n`` episodes per task on
    ``split``'s init states; with ``failures``, every other one failed, its points moving by
    ``jump`` from frame 15 on; every episode of the init-state split ``failed_split`` fails too."""
    from rcnf_gym.data.episodes import write_episode_file
    from rcnf_gym.data.jobs import split_of
    from rcnf_gym.data.policy_rollouts import POLICY_BENCHMARK, POLICY_SPLITS

    pool = POLICY_SPLITS[split]
    episodes = []
    for i, task in enumerate(tasks):
        for k in range(n):
            init = pool[k % len(pool)]
            ep = fake_episode(30, task=task, seed=500 + 10 * i + k, split=split_of(init), init_state_id=init)
            failed = (failures and k % 2 == 1) or split_of(init) == failed_split
            if failed:
                ep["points"][15:] += jump
            ep["attrs"]["success"] = not failed
            episodes.append((f"t{i}_ep{k}", ep))
    attrs = {
        "benchmark": POLICY_BENCHMARK,
        "benchmark_split": split,
        "num_points": 64,
        "point_source": "geometry",
    }
    write_episode_file(path, episodes, attrs)
    return Path(path)

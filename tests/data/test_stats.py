"""Dataset statistics: success per task from kept episodes and failure records, anomaly shares."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fake_episodes import fake_episode

from rcnf_gym.cli import main
from rcnf_gym.data.episodes import write_episode_file
from rcnf_gym.data.stats import benchmark_rows, benchmark_table, plot_t_anomaly, success_rows, success_table


def _labelled(length, t_anomaly, kind, seed, **params):
    ep = fake_episode(length, seed=seed, split="test", init_state_id=40)
    if kind:
        ep["anomaly_label"] = (np.arange(length) >= t_anomaly).astype(np.int8)
        ep["attrs"].update(anomaly_type=kind, t_anomaly=t_anomaly, anomaly_params=params)
    else:
        ep["anomaly_label"] = np.zeros(length, np.int8)
    return ep


def test_success_counts_kept_and_failed_normal_episodes(tmp_path):
    path = tmp_path / "demos.h5"
    write_episode_file(path, [(f"ep{k}", fake_episode(20 + k, seed=k)) for k in range(3)], {})
    failures = [
        {"name": "f1", "task_index": 5, "anomaly": "", "reason": "stuck"},
        {"name": "f2", "task_index": 5, "anomaly": "slippage", "reason": "never triggered"},
    ]
    (tmp_path / "demos.h5.failures.json").write_text(json.dumps(failures))
    rows = success_rows(path)
    assert rows == [{"task": 5, "kept": 3, "failed": 1, "lengths": [20, 21, 22]}]
    assert "| 5 | 3 / 4 | 75.0% | 21 | 20-22 |" in success_table(rows)


def test_benchmark_shares_and_t_anomaly(tmp_path):
    path = tmp_path / "bench.h5"
    episodes = [
        ("a", _labelled(100, 60, "slippage", 1)),  # 40 abnormal frames
        ("b", _labelled(100, 80, "slippage", 2)),  # 20
        ("c", _labelled(50, 10, "spatial_misalignment", 3, compartment="left")),  # 40
        ("d", _labelled(150, -1, "", 4)),
    ]
    write_episode_file(path, episodes, {"benchmark": "LIBERO-Anomaly-10"})
    rows = {r["anomaly"]: r for r in benchmark_rows(path)}
    assert rows["slippage"]["abnormal"] == 60 and rows["slippage"]["t_anomaly"] == [60, 80]
    assert rows["spatial_misalignment/left"]["abnormal"] == 40 and rows["normal"]["abnormal"] == 0
    table = benchmark_table(list(rows.values()))
    assert "| slippage | 1 | 2 | 200 | 30.0% | 70 [60, 65, 75, 80] |" in table
    assert "| normal | 1 | 1 | 150 | 0.0% | - |" in table
    png = plot_t_anomaly(path, tmp_path / "t.png")
    assert png.stat().st_size > 1000


def test_stats_command_prints_and_writes(tmp_path, capsys):
    path = tmp_path / "bench.h5"
    write_episode_file(
        path, [("a", _labelled(30, 12, "gripper_open", 1)), ("b", _labelled(30, -1, "", 2))], {}
    )
    assert main(["stats", str(path), "--by-task", "--md", str(tmp_path / "s.md")]) == 0
    printed = capsys.readouterr().out
    assert "## Anomalies" in printed and "| gripper_open | 5 | 1 | 30 | 60.0% |" in printed
    assert (tmp_path / "s.md").read_text().startswith("# bench.h5")
    with pytest.raises(Exception, match="no-such"):
        main(["stats", str(tmp_path / "no-such.h5")])

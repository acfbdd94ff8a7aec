"""Fetch through the same data pipeline: demonstrations, the benchmark, replayed frames."""

import numpy as np

from rcnf_gym.data.benchmark import benchmark_jobs
from rcnf_gym.data.collect import collect, demo_jobs, parse_tasks
from rcnf_gym.data.episodes import iter_episodes
from rcnf_gym.data.worker import close_worker_envs
from rcnf_gym.eval.episode_plot import plot_episode, render_frames


def test_fetch_demos_and_benchmark_collect_with_labels_and_replay(tmp_path):
    try:
        demos = tmp_path / "fetch_demos.h5"
        report = collect(demo_jobs(parse_tasks("fetch"), 3), demos, workers=1, progress=False)
        assert report["kept"] == 3 and not report["failures"]
        for _, episode in iter_episodes(demos):
            assert episode["attrs"]["success"] and episode["attrs"]["task_name"] == "FetchPickAndPlace"
            assert episode["actions"].shape[1] == 4 and episode["points"].shape[1:] == (64, 2)
            assert len(episode["actions"]) <= 100

        bench = tmp_path / "fetch_bench.h5"
        jobs = benchmark_jobs([13], episodes=1)
        assert sorted(j.anomaly for j in jobs) == ["", "", "", "gripper_open", "misplace", "slippage"]
        collect(jobs, bench, workers=1, progress=False)
        episodes = dict(iter_episodes(bench))
        assert len(episodes) == 6
        for name, episode in episodes.items():
            kind = episode["attrs"].get("anomaly_type", "")
            if kind:
                t = episode["attrs"]["t_anomaly"]
                assert t > 0 and episode["anomaly_label"].tolist() == [
                    int(k >= t) for k in range(len(episode["anomaly_label"]))
                ], name
            else:
                assert episode["attrs"]["success"], name
        misplaced = next(e for n, e in episodes.items() if n.endswith("_misplace"))
        assert not misplaced["is_success"][-1]

        frames = render_frames(misplaced, every=20, size=64)
        assert len(frames) >= 2 and frames[0].shape == (64, 64, 3)
        assert not np.array_equal(frames[0], frames[-1])  # the replay moves
        assert plot_episode("misplace", misplaced, tmp_path / "misplace.png").is_file()
    finally:
        close_worker_envs()

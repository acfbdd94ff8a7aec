"""Collection with the real book-task expert on the real scene: resume, atomic merge, splits."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from rcnf_gym.data.collect import SPLITS, collect, demo_jobs, parts_dir_for, split_of
from rcnf_gym.data.episodes import episode_index, file_attrs, iter_episodes


def test_splits_partition_the_fifty_init_states():
    ids = sorted(i for ids in SPLITS.values() for i in ids)
    assert ids == list(range(50))
    assert [j.init_state_id for j in demo_jobs([5], 50)] == list(range(50))
    demo_only = demo_jobs([5], 60, splits=["train", "val", "calib1", "calib2"])
    assert {split_of(j.init_state_id) for j in demo_only} == {"train", "val", "calib1", "calib2"}


def test_demo_jobs_reject_an_unknown_split():
    with pytest.raises(ValueError, match="'holdout'"):
        demo_jobs([5], 3, splits=["train", "holdout"])


def test_demo_jobs_have_distinct_seeds_and_names():
    jobs = demo_jobs([0, 5], 50)
    assert len({j.seed for j in jobs}) == 100 and len({j.name for j in jobs}) == 100


def _collect_in_subprocess(out, n, kill_after_parts=None):
    code = (
        "from rcnf_gym.data.collect import collect, demo_jobs\n"
        f"collect(demo_jobs([5], {n}), {str(out)!r}, workers=1, progress=False)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL, start_new_session=True)
    if kill_after_parts is None:
        assert proc.wait(timeout=600) == 0
        return
    parts = parts_dir_for(out)
    deadline = time.time() + 600
    while time.time() < deadline:
        done = [p for p in parts.glob("*")] if parts.is_dir() else []
        if (
            len([p for p in done if p.suffix in (".h5", ".json") and not p.name.startswith(".")])
            >= kill_after_parts
        ):
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def test_killed_collection_resumes_to_the_same_episodes(tmp_path):
    whole, resumed = tmp_path / "whole.h5", tmp_path / "resumed.h5"
    report = collect(demo_jobs([5], 3), whole, workers=1, progress=False)
    assert report["kept"] + len(report["failures"]) == 3
    _collect_in_subprocess(resumed, 3, kill_after_parts=1)
    assert not resumed.exists()  # killed before the merge: no half file
    assert any(parts_dir_for(resumed).iterdir())
    _collect_in_subprocess(resumed, 3)
    assert not parts_dir_for(resumed).exists()
    a, b = dict(iter_episodes(whole)), dict(iter_episodes(resumed))
    assert sorted(a) == sorted(b)
    for name in a:
        for key in ("actions", "robot_state", "points"):
            np.testing.assert_array_equal(a[name][key], b[name][key])
    failures = json.loads((tmp_path / "resumed.h5.failures.json").read_text())
    assert len(failures) + len(b) == 3


@pytest.mark.slow
def test_collection_keeps_only_successes_that_hold_at_the_end(tmp_path):
    out = tmp_path / "demos.h5"
    collect(demo_jobs([5], 4), out, workers=2, progress=False)
    index = episode_index(out)
    assert index and all(attrs["success"] for attrs in index.values())
    for _, ep in iter_episodes(out):
        assert ep["is_success"][-1]


def test_benchmark_jobs_run_under_their_anomaly_and_record_labels(tmp_path):
    from rcnf_gym.data.benchmark import benchmark_jobs

    jobs = [j for j in benchmark_jobs([5], 1) if j.anomaly in ("slippage", "")][:2]
    out = tmp_path / "bench.h5"
    collect(jobs, out, workers=1, progress=False)
    episodes = dict(iter_episodes(out))
    slip = next(e for n, e in episodes.items() if n.endswith("_slippage"))
    t = slip["attrs"]["t_anomaly"]
    assert slip["attrs"]["anomaly_type"] == "slippage" and t > 0
    assert slip["anomaly_label"].tolist() == [int(k >= t) for k in range(len(slip["anomaly_label"]))]
    assert slip["anomaly_active"][t:].all() and not slip["anomaly_active"][:t].any()
    outcome = slip["attrs"]["anomaly_outcome"]
    assert outcome["verified"] is True and outcome["drop_m"] >= 0.05  # the book really fell
    normal = next(e for n, e in episodes.items() if not n.endswith("_slippage"))
    assert "anomaly_label" not in normal and normal["attrs"]["success"]
    rates = file_attrs(out)["anomaly_verification"]["slippage"]
    assert rates["all"] == rates["5"] == {"triggered": 1, "verified": 1, "unchecked": 0, "rate": 1.0}


def test_an_unverified_injection_is_left_out_and_kept_only_when_asked(tmp_path):
    from rcnf_gym.data.collect import EpisodeJob
    from rcnf_gym.data.stats import file_report

    job = EpisodeJob(5, 41, 5_123_456, "user_anomalies:ImpossibleGripperOpen")
    report = collect([job], tmp_path / "strict.h5", workers=1, progress=False)
    assert report["kept"] == 0 and len(report["failures"]) == 1
    assert "outcome was not verified" in report["failures"][0]["reason"]
    assert report["verification"]["impossible_gripper_open"]["all"]["rate"] == 0.0
    assert "0/1 (0.0%)" in file_report(tmp_path / "strict.h5")

    kept = collect([job], tmp_path / "kept.h5", workers=1, progress=False, keep_unverified=True)
    assert kept["kept"] == 1 and not kept["failures"]
    (attrs,) = episode_index(tmp_path / "kept.h5").values()
    assert (
        attrs["anomaly_outcome"]["verified"] is False and attrs["anomaly_type"] == "impossible_gripper_open"
    )
    assert "1 kept episodes are flagged unverified" in file_report(tmp_path / "kept.h5")


def test_validation_benchmark_jobs_share_no_init_state_or_seed_with_test_or_demos():
    from rcnf_gym.data.benchmark import benchmark_jobs

    val, test = benchmark_jobs(range(10), 6, split="val"), benchmark_jobs(range(10), 10)
    assert {j.init_state_id for j in val} == set(SPLITS["val"])
    assert {j.init_state_id for j in test} == set(SPLITS["test"])
    demo_seeds = {j.seed for j in demo_jobs(range(10), 100)}
    assert not {j.seed for j in val} & ({j.seed for j in test} | demo_seeds)
    assert len({j.name for j in val}) == len(val)
    assert [j.anomaly for j in val] == [j.anomaly for j in benchmark_jobs(range(10), 6)]


def test_benchmark_jobs_refuse_a_training_split():
    from rcnf_gym.data.benchmark import benchmark_jobs

    with pytest.raises(ValueError, match="split='train'.*'test', 'val'"):
        benchmark_jobs([5], 1, split="train")


def test_a_job_list_names_its_split_and_refuses_a_wrong_claim():
    from rcnf_gym.data.benchmark import benchmark_jobs, jobs_split

    val, test = benchmark_jobs([5], 1, split="val"), benchmark_jobs([5], 1)
    assert (jobs_split(val), jobs_split(test, "test")) == ("val", "test")
    assert jobs_split(demo_jobs([5], 2, ["train"])) == "train"
    assert jobs_split(val + test) == "mixed (test, val)"
    with pytest.raises(ValueError, match="split='test'.*'val' split"):
        jobs_split(val, "test")
    with pytest.raises(ValueError, match="no jobs"):
        jobs_split([])


def test_live_evaluation_refuses_a_split_its_jobs_are_not_from(tmp_path):
    from rcnf_gym.data.benchmark import benchmark_jobs
    from rcnf_gym.eval.live import evaluate_live

    with pytest.raises(ValueError, match="split='test'.*'val' split"):
        evaluate_live({}, tmp_path, jobs=benchmark_jobs([5], 1, split="val"), split="test")
    assert not list(tmp_path.iterdir())


def test_a_validation_benchmark_episode_records_its_split(tmp_path):
    from rcnf_gym.data.benchmark import benchmark_jobs

    job = next(j for j in benchmark_jobs([5], 1, split="val") if not j.anomaly)
    out = tmp_path / "val.h5"
    collect([job], out, workers=1, progress=False)
    (_, episode), *_ = iter_episodes(out)
    assert episode["attrs"]["split"] == "val" and episode["attrs"]["init_state_id"] in SPLITS["val"]


def test_build_benchmark_will_not_mix_splits_in_one_file(tmp_path):
    import h5py

    from rcnf_gym.cli import main
    from rcnf_gym.errors import WrongFileKindError

    out = tmp_path / "bench.h5"
    with h5py.File(out, "w") as f:
        f.attrs["benchmark"] = "LIBERO-Anomaly-10"  # no benchmark_split: a file from before the option
    with pytest.raises(
        WrongFileKindError, match="holds the 'test' split's episodes, expected the 'val' split's"
    ):
        main(["build-benchmark", "--split", "val", "--tasks", "5", "--episodes", "1", "--out", str(out)])


def test_a_book_variant_job_collects(tmp_path):
    from rcnf_gym.data.collect import EpisodeJob, collect_one
    from rcnf_gym.data.worker import close_worker_envs

    try:
        summary = collect_one(EpisodeJob(10, 0, 100_000), str(tmp_path), {})
        assert summary["success"], summary["reason"]
        (name, episode), *_ = iter_episodes(tmp_path / f"{summary['name']}.h5")
        assert episode["attrs"]["task_index"] == 10 and "left_compartment" in episode["attrs"]["task_name"]
    finally:
        close_worker_envs()


@pytest.mark.parametrize(
    "attrs, env_kwargs, file_attrs, match",
    [
        (
            {"num_points": 64, "point_source": "geometry"},
            {"num_points": 32},
            None,
            "64 points a frame, expected 32",
        ),
        (
            {"num_points": 64, "point_source": "geometry"},
            {"point_source": "segmentation"},
            None,
            "points from 'geometry', expected points from 'segmentation'",
        ),
        (
            {"num_points": 64, "point_source": "geometry", "benchmark": "LIBERO-Anomaly-10"},
            {},
            None,
            "holds 'LIBERO-Anomaly-10' episodes, expected demonstrations",
        ),
        (
            {"num_points": 64, "point_source": "geometry", "benchmark": "LIBERO-Anomaly-10"},
            {},
            {"benchmark": "LIBERO-Anomaly-10", "benchmark_split": "val"},
            "'test' split's episodes, expected the 'val' split's",
        ),
    ],
)
def test_collect_refuses_to_append_to_another_kind_of_file_before_any_work(
    tmp_path, attrs, env_kwargs, file_attrs, match
):
    from rcnf_gym.data.episodes import write_episode_file
    from rcnf_gym.errors import WrongFileKindError

    out = tmp_path / "episodes.h5"
    write_episode_file(out, [], attrs)
    before = out.read_bytes()
    with pytest.raises(WrongFileKindError, match=match):
        collect(
            demo_jobs([5], 1), out, workers=1, progress=False, env_kwargs=env_kwargs, file_attrs=file_attrs
        )
    assert out.read_bytes() == before and not parts_dir_for(out).exists()  # nothing ran, nothing written

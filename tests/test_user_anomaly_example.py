"""The worked user anomaly (examples/sag_anomaly.py) by its module path: gym.make, build-benchmark's
spawned workers, and evaluate --live's spawned sub-envs all find it and run it on the real book task."""

import json
from pathlib import Path

import gymnasium as gym
import pytest
from monitor_standins import StepDetector

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SAG = "sag_anomaly:Sag"


@pytest.fixture
def on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.setenv("PYTHONPATH", str(EXAMPLES))  # for spawned processes that start afresh


def test_gym_make_takes_the_module_path_and_the_registered_name(on_path):
    import rcnf_gym  # noqa: F401

    env = gym.make("LiberoAnomaly-v0", task=5, anomaly=SAG)
    try:
        _, info = env.reset(seed=0)
        assert info["anomaly_type"] == "sag" and info["t_anomaly"] == -1
        _, info = env.reset(seed=1, options={"anomaly": "sag"})  # registered by the import above
        assert info["anomaly_type"] == "sag"
    finally:
        env.close()


def test_build_benchmark_and_live_evaluation_run_the_user_anomaly(on_path, tmp_path):
    from rcnf_gym.cli import main
    from rcnf_gym.data.benchmark import benchmark_jobs
    from rcnf_gym.data.episodes import episode_index, file_attrs
    from rcnf_gym.eval.live import evaluate_live

    out = tmp_path / "sag.h5"
    argv = ["build-benchmark", "--tasks", "5", "--anomalies", SAG, "--episodes", "1", "--workers", "2"]
    assert main([*argv, "--out", str(out)]) == 0
    index = episode_index(out)
    sag = [a for a in index.values() if a.get("anomaly_type") == "sag"]
    assert len(sag) == 1 and len(index) == 2
    assert sag[0]["anomaly_outcome"]["verified"] is True and sag[0]["anomaly_outcome"]["sink_m"] >= 0.03
    rates = file_attrs(out)["anomaly_verification"]
    assert rates["sag"]["all"] == {"triggered": 1, "verified": 1, "unchecked": 0, "rate": 1.0}
    assert file_attrs(out)["benchmark_suite"] == SAG

    jobs = benchmark_jobs([5], 1, anomalies=[SAG])
    assert {j.name for j in jobs} == set(index)
    results = evaluate_live(
        {"step": StepDetector(key="robot_state")},
        tmp_path / "live",
        jobs=jobs,
        num_envs=1,
        threshold=1.0,
        progress=False,
    )
    assert results["step"]["sag"]["episodes"] == 1
    records = json.loads((tmp_path / "live" / "live_episodes.json").read_text())
    sag_record = next(r for r in records if r["anomaly"] == SAG)
    assert sag_record["kept"] and sag_record["anomaly_outcome"]["verified"] is True
    assert sag_record["t_anomaly"] == sag[0]["t_anomaly"]  # the same episode as build-benchmark's


def test_bad_anomaly_names_are_clear_errors(on_path):
    from rcnf_gym.anomalies import anomaly_class, make_anomaly
    from rcnf_gym.data.benchmark import benchmark_jobs

    with pytest.raises(
        ValueError, match=r"unknown anomaly 'earthquake'; expected a registered name \(one of"
    ):
        make_anomaly("earthquake")
    with pytest.raises(ValueError, match="cannot import module 'no_such_module'"):
        anomaly_class("no_such_module:Thing")
    with pytest.raises(ValueError, match="module 'sag_anomaly' has no attribute 'Nope'"):
        anomaly_class("sag_anomaly:Nope")
    with pytest.raises(ValueError, match="'sag_anomaly:main' is .* not a subclass"):
        anomaly_class("sag_anomaly:main")
    with pytest.raises(TypeError, match="is not a subclass of rcnf_gym.anomalies.Anomaly"):
        anomaly_class(dict)
    with pytest.raises(
        ValueError, match=r"'spatial_misalignment' applies to none of the tasks \[0\]; .*\[5, 10, 11, 12\]"
    ):
        benchmark_jobs([0], 1, anomalies=["spatial_misalignment"])

"""``evaluate --live``: episode bookkeeping on a stand-in env, then the real book task in spawned
sub-envs against the offline benchmark path on the same jobs (the wrong-task rollouts too)."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from monitor_standins import Jump, StepDetector

from rcnf_gym.data.benchmark import benchmark_jobs
from rcnf_gym.data.collect import IDLE_STEPS, EpisodeJob
from rcnf_gym.eval.evaluate import write_evaluation
from rcnf_gym.eval.live import evaluate_live, run_live
from rcnf_gym.eval.offline import score_benchmark
from rcnf_gym.wrappers import AnomalyInjectionWrapper


class CountingPolicy:
    """Zero actions; ``done`` after ``done_after`` calls (never if None), like an expert's."""

    phase = "counting"

    def __init__(self, done_after):
        self.done_after, self.calls = done_after, 0

    def __call__(self, obs, info):
        self.calls += 1
        return np.zeros(7, np.float32)

    @property
    def done(self):
        return self.done_after is not None and self.calls >= self.done_after


def jump_env(task, max_steps, env_kwargs):
    env = gym.wrappers.TimeLimit(Jump(jump_at=3, length=10**6, success_at=5), max_episode_steps=max_steps)
    return AnomalyInjectionWrapper(env, None)


def test_run_live_ends_and_keeps_episodes_like_the_benchmark_builder():
    jobs = [EpisodeJob(0, 0, seed) for seed in (1, 2, 3)]  # three normal episodes on two sub-envs
    detector = StepDetector()
    scored, records = run_live(
        {"step": detector},
        jobs,
        num_envs=2,
        policy_factory=lambda task, seed: CountingPolicy(3 if seed != 2 else None),
        max_steps=20,
        env_factory=jump_env,
        vectorization="sync",
        progress=False,
    )
    # done after 3 actions, then IDLE_STEPS idle steps (the policy's done counts from its 3rd step)
    assert [r.length for r in records] == [2 + IDLE_STEPS, 20, 2 + IDLE_STEPS]
    assert [r.sub_env for r in records] == [0, 1, 0]
    assert [r.kept for r in records] == [True, False, True]
    assert records[1].reason == "policy not done after 20 steps (stuck in phase 'counting')"
    assert [e.name for e in scored["step"]] == [jobs[0].name, jobs[2].name]
    for e in scored["step"]:
        assert len(e.scores) == len(e.labels) == 2 + IDLE_STEPS and e.threshold == 1.0
        # the windows restart per episode: the jump between frames 2 and 3 shows at frames 3-5 only
        assert (e.scores > e.threshold).tolist() == [False] * 3 + [True] * 3 + [False] * (IDLE_STEPS - 4)
    # one batched call per step over the running sub-envs: 12 steps of two (jobs 1 and 2 in
    # parallel), 8 more of job 2 alone once job 1 ended, overlapping job 3's 12 from step 13 on
    sizes = [len(c["task"]) for c in detector.calls]
    assert sizes == [2] * 20 + [1] * 4


def test_live_and_offline_evaluation_agree_on_the_book_task(tmp_path, monkeypatch):
    """The same jobs, offline (build-benchmark's in-process path, then scored) and live (2 spawned
    sub-envs, another episode order and history): identical frames, labels, t_anomaly and results."""
    import json

    import rcnf_gym.eval.live as live
    from rcnf_gym.data.collect import collect

    jobs = benchmark_jobs([5], episodes=1)
    picked = [jobs[0], jobs[1], jobs[5], jobs[6]]  # gripper open, slippage, two normal episodes
    bench = tmp_path / "bench.h5"
    collect(picked, bench, workers=1, progress=False, file_attrs={"benchmark": "LIBERO-Anomaly-10"})
    detectors = {"points": StepDetector(), "state": StepDetector(window=6, key="robot_state")}
    offline = {name: list(score_benchmark(d, bench, threshold=1.0)) for name, d in detectors.items()}
    offline_results = write_evaluation(offline, {"points": 3, "state": 5}, tmp_path / "offline")

    returned = {}

    def spy(*args, **kwargs):  # keep the per-episode scores evaluate_live summarizes
        returned["scored"], returned["records"] = out = run_live(*args, **kwargs)
        return out

    monkeypatch.setattr(live, "run_live", spy)
    live_order = [picked[2], picked[3], picked[0], picked[1]]  # each sub-env: a normal episode first
    live_results = evaluate_live(
        detectors, tmp_path / "live", jobs=live_order, num_envs=2, threshold=1.0, progress=False
    )

    for name in detectors:
        got = {e.name: e for e in returned["scored"][name]}
        assert sorted(got) == sorted(e.name for e in offline[name])
        for e in offline[name]:
            g = got[e.name]
            assert (g.task, g.anomaly, g.t_anomaly, g.params, g.threshold) == (
                e.task,
                e.anomaly,
                e.t_anomaly,
                e.params,
                e.threshold,
            )
            np.testing.assert_array_equal(g.labels, e.labels)
            np.testing.assert_array_equal(g.scores, e.scores)  # the same frames and windows
    assert [e.t_anomaly for e in offline["points"] if e.anomaly] != [-1, -1]

    np.testing.assert_equal(live_results, offline_results)
    assert sorted(offline_results["points"]) == ["average", "gripper_open", "slippage"]
    files = {p.name for p in (tmp_path / "offline").iterdir()}
    assert files == {
        "results.md",
        "results.json",
        "roc_pr.png",
        "score_curves_points.png",
        "score_curves_state.png",
    }
    assert {p.name for p in (tmp_path / "live").iterdir()} == files | {"live_episodes.json"}
    assert (tmp_path / "live" / "results.md").read_text() == (tmp_path / "offline" / "results.md").read_text()
    records = json.loads((tmp_path / "live" / "live_episodes.json").read_text())
    assert [r["name"] for r in records] == [j.name for j in live_order]
    assert [r["sub_env"] for r in records] == [0, 1, 0, 1] and all(r["kept"] for r in records)


@pytest.fixture
def live_calls(monkeypatch):
    """``evaluate_live`` replaced by a recorder of what the CLI passes it."""
    import rcnf_gym.eval.live as live

    seen = {}

    def fake(detectors, out_dir, **kwargs):
        seen.update(detectors=detectors, out_dir=out_dir, **kwargs)
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "results.md").write_text("table\n")
        return {}

    monkeypatch.setattr(live, "evaluate_live", fake)
    return seen


def test_cli_evaluate_live_passes_its_arguments(live_calls, tmp_path):
    from rcnf_gym.cli import main

    argv = [
        "evaluate",
        "--live",
        "--num-envs",
        "3",
        "--tasks",
        "5,2",
        "--episodes",
        "2",
        "--max-steps",
        "100",
    ]
    assert main([*argv, "--detectors", "runs/a", "runs/b", "--out", str(tmp_path)]) == 0
    assert live_calls["detectors"] == ["runs/a", "runs/b"] and live_calls["out_dir"] == str(tmp_path)
    assert live_calls["tasks"] == [5, 2] and live_calls["episodes"] == 2 and live_calls["num_envs"] == 3
    assert live_calls["max_steps"] == 100 and live_calls["env_kwargs"] == {
        "point_source": "geometry",
        "num_points": 64,
    }


@pytest.mark.parametrize("bad", [{"num_envs": 0}, {"vectorization": "threads"}, {"max_steps": 0}])
def test_run_live_rejects_bad_arguments(bad):
    kwargs = {"num_envs": 1, "env_factory": jump_env, "vectorization": "sync", "progress": False, **bad}
    with pytest.raises(ValueError, match=next(iter(bad))):
        run_live({"step": StepDetector()}, [EpisodeJob(0, 0, 1)], **kwargs)


def test_live_and_offline_agree_on_fetch(tmp_path):
    """The second robot family through the same live path: FetchAnomaly-v0 sub-envs, the Fetch
    expert, every anomaly; identical to the offline benchmark on the same jobs."""
    from rcnf_gym.data.collect import collect
    from rcnf_gym.data.worker import close_worker_envs
    from rcnf_gym.eval.live import make_live_env

    jobs = benchmark_jobs([13], episodes=1)  # gripper open, slippage, misplace, three normal
    bench = tmp_path / "fetch.h5"
    try:
        collect(jobs, bench, workers=1, progress=False)
    finally:
        close_worker_envs()
    detector = StepDetector(window=4, key="robot_state")
    offline = list(score_benchmark(detector, bench, threshold=1.0))
    scored, records = run_live(
        {"state": detector}, jobs, num_envs=2, threshold=1.0, vectorization="sync", progress=False
    )
    assert all(r.kept for r in records) and len(offline) == len(jobs)
    live = {e.name: e for e in scored["state"]}
    for e in offline:
        assert (live[e.name].anomaly, live[e.name].t_anomaly) == (e.anomaly, e.t_anomaly)
        np.testing.assert_array_equal(live[e.name].scores, e.scores)
    env = make_live_env(13)
    try:
        assert env.spec.max_episode_steps == 100 and env.unwrapped.spec_task.family == "fetch"
    finally:
        env.close()


def test_a_live_wrong_task_episode_is_the_offline_one(tmp_path):
    """A wrong-task job (another task's expert drives the book task) live, in a vector env, against
    ``build-benchmark --wrong-task``'s episode of the same job: the same frames, parting and labels."""
    from rcnf_gym.data.collect import collect
    from rcnf_gym.data.worker import close_worker_envs
    from rcnf_gym.data.wrong_task import WRONG_TASK, WRONG_TASK_BENCHMARK, wrong_task_jobs

    jobs = wrong_task_jobs(1)
    front = next(j for j in jobs if dict(j.anomaly_kwargs).get("compartment") == "front")
    normal = next(j for j in jobs if not j.anomaly)
    bench = tmp_path / "wrong.h5"
    try:
        collect([front], bench, workers=1, progress=False)
    finally:
        close_worker_envs()
    detector = StepDetector()
    (offline,) = score_benchmark(detector, bench, threshold=1.0)
    returned = {}

    def spy(*args, **kwargs):
        returned["scored"], returned["records"] = out = run_live(*args, **kwargs)
        return out

    import rcnf_gym.eval.live as live

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(live, "run_live", spy)
        results = evaluate_live(
            {"points": detector},
            tmp_path / "live",
            jobs=[front, normal],
            num_envs=1,
            threshold=1.0,
            vectorization="sync",
            progress=False,
        )
    assert all(r.kept for r in returned["records"])
    got = {e.name: e for e in returned["scored"]["points"]}[front.name]
    assert got.anomaly == WRONG_TASK and 0 < got.t_anomaly == offline.t_anomaly
    assert got.params == offline.params and got.params["book_in_wrong_compartment"] is True
    np.testing.assert_array_equal(got.labels, offline.labels)
    np.testing.assert_array_equal(got.scores, offline.scores)
    assert set(results["points"]) == {WRONG_TASK, "average"}
    assert WRONG_TASK_BENCHMARK in (tmp_path / "live" / "results.md").read_text()


def test_live_wrong_task_jobs_need_a_policy_that_says_where_it_parted(tmp_path):
    from rcnf_gym.data.wrong_task import wrong_task_jobs

    jobs = wrong_task_jobs(1)
    with pytest.raises(ValueError, match="own policy_factory, pass a wrong_task_factory"):
        run_live({"d": StepDetector()}, jobs, policy_factory=lambda task, seed: None, progress=False)
    mixed = [*jobs, *benchmark_jobs([5], episodes=1, split="test")[:1]]
    with pytest.raises(ValueError, match="mix wrong-task rollouts with the anomalies \\['gripper_open'\\]"):
        evaluate_live({"d": StepDetector()}, tmp_path, jobs=mixed, progress=False)


def test_cli_evaluate_live_wrong_task_runs_the_wrong_task_jobs(live_calls, tmp_path):
    from rcnf_gym.cli import main
    from rcnf_gym.data.wrong_task import wrong_task_jobs
    from rcnf_gym.errors import ConflictingOptionsError

    argv = ["evaluate", "--live", "--wrong-task", "--episodes", "2", "--split", "val"]
    assert main([*argv, "--detectors", "runs/a", "--out", str(tmp_path)]) == 0
    assert live_calls["jobs"] == wrong_task_jobs(2, split="val") and live_calls["split"] == "val"
    with pytest.raises(ConflictingOptionsError, match="book task .5. only.*'3'"):
        main([*argv, "--tasks", "3", "--detectors", "runs/a", "--out", str(tmp_path)])


def test_the_eval_package_exports_both_evaluations_and_live_is_split_along_its_jobs():
    import importlib
    import inspect

    import rcnf_gym.eval.live as live
    from rcnf_gym.eval import evaluate, evaluate_live

    assert evaluate is importlib.import_module("rcnf_gym.eval.evaluate").evaluate
    assert evaluate_live is live.evaluate_live and callable(evaluate)
    for name in ("envs", "episodes", "runner", "parallel"):
        module = importlib.import_module(f"rcnf_gym.eval.live.{name}")
        assert len(inspect.getsource(module).splitlines()) < 250, name  # one job, one screenful or so
    assert {"make_live_env", "run_live", "live_task", "LiveEpisode", "split_evenly"} <= set(live.__all__)


def test_live_policy_calibration_adds_a_row_of_the_same_scores_at_the_policy_s_thresholds(
    tmp_path, monkeypatch
):
    """``evaluate_live(calibration=...)``: each detector's scores again against thresholds
    recalibrated on the policy's successful calibration rollouts; the detector keeps its own."""
    from episode_files import fit_mahalanobis, write_policy_rollouts

    import rcnf_gym.eval.live as live
    from rcnf_gym.detectors import load
    from rcnf_gym.errors import WrongFileKindError
    from rcnf_gym.eval.failure_prediction import calibrate_on_rollouts
    from rcnf_gym.eval.metrics import EpisodeScores

    path = fit_mahalanobis(tmp_path / "maha")  # its own thresholds: 1e9
    calib = write_policy_rollouts(tmp_path / "calib.h5", split="calib", n=12, failures=False)
    policy_threshold = calibrate_on_rollouts(load(path), calib)["TASK_A"]
    labels = np.r_[np.zeros(20), np.ones(20)].astype(np.int64)
    base = np.full(40, 0.5 * policy_threshold)

    def episode(name, anomaly, scores):
        return EpisodeScores(
            name, "TASK_A", anomaly, scores, labels if anomaly else 0 * labels, 1e9, 20 if anomaly else -1
        )

    calls = []

    def fake_run_live(detectors, jobs, threshold=None, **kwargs):
        calls.append(sorted(detectors))
        scored = [
            episode("n", "", base),
            episode("a", "push", np.r_[base[:20], np.full(20, 3 * policy_threshold)]),
        ]
        return {name: scored for name in detectors}, []

    monkeypatch.setattr(live, "run_live", fake_run_live)
    detector = load(path)
    jobs = [EpisodeJob(5, 40, 1)]
    results = evaluate_live({"maha": detector}, tmp_path / "e", jobs=jobs, calibration=calib, progress=False)
    assert calls == [["maha"]]  # rolled out and scored once
    assert detector.thresholds["TASK_A"] == 1e9  # the detector passed in keeps its own
    own, recal = results["maha"]["push"], results["maha (policy-calibrated)"]["push"]
    assert own["auc"] == recal["auc"] == 1.0  # the same scores
    assert own["tpr"] == 0.0 and recal["tpr"] == 1.0 and recal["tnr"] == 1.0
    md = (tmp_path / "e" / "results.md").read_text()
    assert "maha (policy-calibrated)" in md and "thresholds from calib.h5 at alpha = 0.05" in md

    with pytest.raises(WrongFileKindError, match="rollouts of the 'calib' ones"):  # before any rollout
        evaluate_live(
            {"maha": detector},
            tmp_path / "e2",
            jobs=jobs,
            calibration=write_policy_rollouts(tmp_path / "t.h5"),
            progress=False,
        )
    with pytest.raises(ValueError, match="give one of them"):
        evaluate_live({"maha": detector}, tmp_path / "e4", jobs=jobs, threshold=1.0, calibration=calib)
    assert len(calls) == 1
    only_calib2 = write_policy_rollouts(tmp_path / "c2.h5", split="calib", n=12, failed_split="calib1")
    # as FailDetect's band (a class setting: the copies have it too): not recalibrated there
    monkeypatch.setattr(type(detector), "calibration_splits_apart", True)
    with pytest.warns(UserWarning, match="maha: no policy-calibrated row"):
        results = evaluate_live(
            {"maha": detector},
            tmp_path / "e3",
            jobs=jobs,
            calibration=only_calib2,
            progress=False,
        )
    assert set(results) == {"maha"}
    assert "maha: no policy-calibrated row" in (tmp_path / "e3" / "results.md").read_text()


def test_cli_live_calibration_needs_a_policy(live_calls, monkeypatch, tmp_path):
    import rcnf_gym.cli.evaluate as cli_evaluate
    from rcnf_gym.cli import main

    argv = ["evaluate", "--live", "--detectors", "runs/a", "--out", str(tmp_path), "--calibration", "c.h5"]
    with pytest.raises(ValueError, match="--calibration applies with --live --policy RUN only"):
        main(argv)
    with pytest.raises(ValueError, match="--length-matched applies with a policy-rollout --benchmark only"):
        main([*argv[:-2], "--policy", "runs/p", "--length-matched"])
    monkeypatch.setattr(cli_evaluate, "_policy_factory", lambda args: "policy")
    assert main([*argv, "--policy", "runs/p", "--alpha", "0.1"]) == 0
    assert (live_calls["calibration"], live_calls["alpha"], live_calls["policy_factory"]) == (
        "c.h5",
        0.1,
        "policy",
    )

"""Offline evaluation: per-frame scores cached by the detector's weights, thresholds always fresh."""

from __future__ import annotations

import numpy as np
import pytest
from fake_episodes import fake_episode

import rcnf_gym.eval.offline as offline
from rcnf_gym.data.episodes import write_episode_file
from rcnf_gym.data.windows import ArrayWindowDataset
from rcnf_gym.detectors import load
from rcnf_gym.detectors.baselines import MahalanobisDetector
from rcnf_gym.eval.evaluate import cached_scores, evaluate, scoring_fingerprint
from rcnf_gym.eval.offline import score_benchmark


def _benchmark(path, split="test", kind="LIBERO-Anomaly-10"):
    episodes = []
    first = 40 if split == "test" else 30
    for k in range(4):
        ep = fake_episode(30, seed=k, split=split, init_state_id=first + k)
        if k % 2:
            ep["points"][15:] += 0.8  # the objects jump away from frame 15 on
            ep["anomaly_label"] = (np.arange(30) >= 15).astype(np.int8)
            ep["attrs"].update(anomaly_type="slippage", t_anomaly=15, anomaly_params={})
        episodes.append((f"ep{k}", ep))
    attrs = {"benchmark": kind} | ({} if split == "test" else {"benchmark_split": split})
    write_episode_file(path, episodes, attrs)


def _detector(tmp_path):
    train = [fake_episode(30, seed=10 + k) for k in range(4)]
    windows = ArrayWindowDataset.from_episodes(
        [{"points": e["points"], "robot_state": e["robot_state"], "task": "TASK_A"} for e in train], window=12
    )
    det = MahalanobisDetector().fit(windows)
    det.thresholds = {"TASK_A": 1e9}  # no alarm at all
    return det, det.save(tmp_path / "maha" / "model.pt")


def test_scores_are_cached_and_a_new_threshold_needs_no_rescoring(tmp_path, monkeypatch):
    bench = tmp_path / "bench.h5"
    _benchmark(bench)
    det, ckpt = _detector(tmp_path)
    first = evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False)
    assert first["maha"]["slippage"]["tpr"] == 0.0
    assert len(list((tmp_path / "eval" / "scores").glob("maha-*.npz"))) == 1

    det.thresholds = {"TASK_A": -1e9}  # re-calibrated: alarms everywhere, the same weights
    det.save(ckpt)
    assert scoring_fingerprint(load(ckpt), bench) == scoring_fingerprint(det, bench)

    def no_scoring(*args, **kwargs):
        raise AssertionError("scored again although the weights did not change")

    monkeypatch.setattr(offline, "score_episode", no_scoring)
    second = evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False)
    assert second["maha"]["slippage"]["tpr"] == 1.0
    assert second["maha"]["slippage"]["auc"] == first["maha"]["slippage"]["auc"]


def test_cached_scores_are_the_scores_evaluate_computed(tmp_path):
    bench = tmp_path / "bench.h5"
    _benchmark(bench)
    det, ckpt = _detector(tmp_path)
    with pytest.raises(FileNotFoundError, match="run `rcnf-gym evaluate"):
        cached_scores(ckpt.parent, bench, tmp_path / "eval")
    evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False)
    cached = cached_scores(ckpt.parent, bench, tmp_path / "eval")
    fresh = {e.name: e.scores for e in score_benchmark(det, bench)}
    assert sorted(cached) == sorted(fresh)
    assert all(np.allclose(cached[n], fresh[n]) for n in fresh)


def test_a_referenced_detector_reuses_its_base_detectors_cached_scores(tmp_path, monkeypatch):
    from rcnf_gym.detectors.state_reference import StateReferencedDetector

    bench = tmp_path / "bench.h5"
    _benchmark(bench)
    base, ckpt = _detector(tmp_path)
    calib = [
        ArrayWindowDataset.from_episodes(
            [
                {"points": e["points"], "robot_state": e["robot_state"], "task": "TASK_A"}
                for e in (fake_episode(30, seed=seed + k) for k in range(3))
            ],
            window=12,
        )
        for seed in (20, 30)
    ]
    referenced = StateReferencedDetector(base, k=3)
    referenced.calibrate(*calib, alpha=0.2)
    referenced.save(tmp_path / "maha_ref" / "model.pt")
    direct = {e.name: e.scores for e in score_benchmark(referenced, bench)}

    evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False)  # the base's scores, cached

    def no_scoring(*args, **kwargs):
        raise AssertionError("the base detector scored the benchmark again")

    monkeypatch.setattr(offline, "score_episode", no_scoring)
    evaluate(bench, [tmp_path / "maha_ref"], tmp_path / "eval", progress=False)
    reused = cached_scores(tmp_path / "maha_ref", bench, tmp_path / "eval")
    assert sorted(reused) == sorted(direct)
    for name in direct:
        np.testing.assert_allclose(reused[name], direct[name], rtol=1e-12, atol=1e-12)
    # without the base's scores in the cache it scores as ever
    monkeypatch.undo()
    evaluate(bench, [tmp_path / "maha_ref"], tmp_path / "fresh", progress=False)
    fresh = cached_scores(tmp_path / "maha_ref", bench, tmp_path / "fresh")
    assert all(np.allclose(fresh[n], direct[n]) for n in direct)


def test_a_per_task_combination_scores_only_its_new_members_episodes(tmp_path, monkeypatch):
    from rcnf_gym.detectors.per_task import PerTaskDetector

    bench = tmp_path / "bench.h5"
    episodes = [(f"{task}_{k}", fake_episode(30, task=task, seed=k)) for task in ("A", "B") for k in range(3)]
    episodes[0][1]["anomaly_label"] = (np.arange(30) >= 15).astype(np.int8)  # a benchmark has anomalies
    episodes[0][1]["attrs"].update(anomaly_type="slippage", t_anomaly=15, anomaly_params={})
    write_episode_file(bench, episodes, {"benchmark": "LIBERO-Anomaly-10"})

    def member(task, seed):
        train = [fake_episode(30, task=task, seed=seed + k) for k in range(3)]
        windows = ArrayWindowDataset.from_episodes(
            [{"points": e["points"], "robot_state": e["robot_state"], "task": task} for e in train], window=12
        )
        det = MahalanobisDetector().fit(windows)
        det.thresholds = {task: 1e9}
        return det

    a, b_old, b_new = member("A", 10), member("B", 20), member("B", 30)
    PerTaskDetector({"A": a, "B": b_old}).save(tmp_path / "first" / "model.pt")
    second = PerTaskDetector({"A": a, "B": b_new})
    second.save(tmp_path / "second" / "model.pt")
    evaluate(bench, [tmp_path / "first"], tmp_path / "eval", progress=False)
    assert len(list((tmp_path / "eval" / "scores").glob("member-*.npz"))) == 2

    scored = []
    score_episode = offline.score_episode

    def counting(detector, episode, window, *args, **kwargs):
        scored.append(episode["attrs"]["task_name"])
        return score_episode(detector, episode, window, *args, **kwargs)

    monkeypatch.setattr(offline, "score_episode", counting)
    evaluate(bench, [tmp_path / "second"], tmp_path / "eval", progress=False)
    assert scored == ["B"] * 3  # task A's member is the first combination's: its scores are reused
    reused = cached_scores(tmp_path / "second", bench, tmp_path / "eval")
    monkeypatch.undo()
    direct = {e.name: e.scores for e in score_benchmark(second, bench)}
    assert sorted(reused) == sorted(direct)
    for name in direct:
        np.testing.assert_allclose(reused[name], direct[name], rtol=1e-12, atol=1e-12)


def test_a_validation_benchmark_says_so_in_its_tables(tmp_path):
    _, ckpt = _detector(tmp_path)
    for split in ("test", "val"):
        _benchmark(tmp_path / f"{split}.h5", split)
        evaluate(tmp_path / f"{split}.h5", [ckpt.parent], tmp_path / split, progress=False)
    test_md, val_md = ((tmp_path / s / "results.md").read_text() for s in ("test", "val"))
    assert "on LIBERO-Anomaly-10**" in test_md and "val split" not in test_md
    assert "on LIBERO-Anomaly-10, val split (init states 30-33)**" in val_md


def test_a_time_varying_threshold_becomes_one_per_frame(tmp_path):
    bench = tmp_path / "bench.h5"
    _benchmark(bench)
    det, _ = _detector(tmp_path)
    det.threshold_at = lambda task, t: 2.0 * np.asarray(t, dtype=np.float64)
    episodes = list(score_benchmark(det, bench))
    np.testing.assert_array_equal(episodes[0].threshold, 2.0 * np.arange(30))
    t = np.arange(30)
    expected = (episodes[0].scores > 2.0 * t) & (t >= 11)
    np.testing.assert_array_equal(episodes[0].alarms(warmup=11), expected)


def test_a_wrong_task_file_is_named_in_its_tables(tmp_path):
    from rcnf_gym.data.wrong_task import WRONG_TASK_BENCHMARK

    _, ckpt = _detector(tmp_path)
    _benchmark(tmp_path / "wrong.h5", kind=WRONG_TASK_BENCHMARK)
    evaluate(tmp_path / "wrong.h5", [ckpt.parent], tmp_path / "out", progress=False)
    assert f"on {WRONG_TASK_BENCHMARK}**" in (tmp_path / "out" / "results.md").read_text()


def test_unverified_episodes_are_left_out_unless_asked_for(tmp_path):
    bench = tmp_path / "bench.h5"
    episodes = []
    for k in range(6):
        ep = fake_episode(30, seed=k, init_state_id=40 + k)
        if k % 2:
            ep["points"][15:] += 0.8
            ep["anomaly_label"] = (np.arange(30) >= 15).astype(np.int8)
            outcome = {"verified": k != 5, "drop_m": 0.1 if k != 5 else 0.0}  # episode 5 did not happen
            ep["attrs"].update(
                anomaly_type="slippage", t_anomaly=15, anomaly_params={}, anomaly_outcome=outcome
            )
        episodes.append((f"ep{k}", ep))
    write_episode_file(bench, episodes, {"benchmark": "LIBERO-Anomaly-10"})
    _, ckpt = _detector(tmp_path)
    verified = evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False)
    assert verified["maha"]["slippage"]["episodes"] == 2
    everything = evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False, unverified=True)
    assert everything["maha"]["slippage"]["episodes"] == 3
    row = verified["maha"]["slippage"]
    assert 0.0 <= row["onset_auc"] <= 1.0 and 0.0 <= row["detected_within_20"] <= 1.0
    assert "onset AUC" in (tmp_path / "eval" / "results.md").read_text()


BOOK, KITCHEN = 5, 2  # two LIBERO-10 tasks, by index


def _two_task_benchmark(path):
    from rcnf_gym.envs.tasks import task_by_index

    episodes = []
    for index in (KITCHEN, BOOK):
        task = task_by_index(index).name
        for k in range(4):
            ep = fake_episode(30, task=task, seed=index * 10 + k, init_state_id=40 + k)
            if k % 2:
                ep["points"][15:] += 0.8
                ep["anomaly_label"] = (np.arange(30) >= 15).astype(np.int8)
                ep["attrs"].update(anomaly_type="slippage", t_anomaly=15, anomaly_params={})
            episodes.append((f"t{index}_ep{k}", ep))
    write_episode_file(path, episodes, {"benchmark": "LIBERO-Anomaly-10"})
    return path


def _detector_of(out, indices):
    from rcnf_gym.envs.tasks import task_by_index

    tasks = [task_by_index(i).name for i in indices]
    windows = ArrayWindowDataset.from_episodes(
        [
            {"points": e["points"], "robot_state": e["robot_state"], "task": task}
            for task in tasks
            for e in (fake_episode(30, seed=50 + k) for k in range(3))
        ],
        window=12,
    )
    det = MahalanobisDetector().fit(windows)
    det.thresholds = dict.fromkeys(tasks, 1e9)
    return det.save(out / "model.pt")


def _counting(monkeypatch):
    scored = []
    score_episode = offline.score_episode

    def counting(detector, episode, window, *args, **kwargs):
        scored.append(episode["attrs"]["task_name"])
        return score_episode(detector, episode, window, *args, **kwargs)

    monkeypatch.setattr(offline, "score_episode", counting)
    return scored


def test_tasks_restricts_the_scored_episodes_and_the_cache_grows_with_them(tmp_path, monkeypatch):
    import json

    from rcnf_gym.envs.tasks import task_by_index

    book, kitchen = task_by_index(BOOK).name, task_by_index(KITCHEN).name
    bench = _two_task_benchmark(tmp_path / "bench.h5")
    ckpt = _detector_of(tmp_path / "maha", [KITCHEN, BOOK])
    names = _counting(monkeypatch)
    only_book = evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False, tasks=[BOOK])
    assert names == [book] * 4
    assert set(only_book["maha"]["slippage"]["per_task"]) == {book}
    assert only_book["maha"]["slippage"]["episodes"] == 2
    saved = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert saved["scored_tasks"] == [book] and "maha" in saved
    assert f"tasks {BOOK} only**" in (tmp_path / "eval" / "results.md").read_text()
    assert len(cached_scores(ckpt.parent, bench, tmp_path / "eval")) == 4

    names.clear()  # every task now: only the other task's episodes are scored, the cache has all
    both = evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False)
    assert names == [kitchen] * 4
    assert set(both["maha"]["slippage"]["per_task"]) == {book, kitchen}
    assert "scored_tasks" not in json.loads((tmp_path / "eval" / "results.json").read_text())
    cached = cached_scores(ckpt.parent, bench, tmp_path / "eval")
    direct = {e.name: e.scores for e in score_benchmark(load(ckpt), bench)}
    assert sorted(cached) == sorted(direct)
    assert all(np.allclose(cached[n], direct[n]) for n in direct)

    names.clear()  # the other task by its name: all cached
    only_kitchen = evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False, tasks=[kitchen])
    assert names == [] and set(only_kitchen["maha"]["slippage"]["per_task"]) == {kitchen}
    evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False, tasks=[KITCHEN, book])
    assert "scored_tasks" not in json.loads((tmp_path / "eval" / "results.json").read_text())  # all of them
    assert " only**" not in (tmp_path / "eval" / "results.md").read_text()


def test_a_detector_of_some_tasks_is_evaluated_on_them_and_bad_tasks_are_named(tmp_path, monkeypatch):
    from rcnf_gym.envs.tasks import task_by_index
    from rcnf_gym.errors import BadValueError, UnknownNameError

    book = task_by_index(BOOK).name
    bench = _two_task_benchmark(tmp_path / "bench.h5")
    ckpt = _detector_of(tmp_path / "maha", [BOOK])  # knows the book task only (a per-task run in training)
    names = _counting(monkeypatch)
    with pytest.raises(
        BadValueError,
        match=r"--tasks: got 3, expected a task with episodes in .*bench.h5; "
        r"task 3 \(KITCHEN_SCENE4\w+\) has none there, only 2 \(KITCHEN_SCENE\w+\), 5 \(STUDY",
    ):
        evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False, tasks=[3])
    with pytest.raises(
        UnknownNameError, match="--tasks: unknown name 'no_such_task'; expected one of: KITCHEN"
    ):
        evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False, tasks=[BOOK, "no_such_task"])
    assert names == [] and not (tmp_path / "eval").exists()  # refused before any work
    results = evaluate(bench, [ckpt.parent], tmp_path / "eval", progress=False, tasks=[book])
    assert names == [book] * 4 and set(results["maha"]["slippage"]["per_task"]) == {book}

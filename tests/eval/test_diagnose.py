"""The diagnosis and the smoothing table of ``rcnf-gym diagnose``, on a small benchmark whose
anomalies a Mahalanobis detector only partly separates (evaluated once for the module)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from episode_files import fit_mahalanobis, write_demos
from fake_episodes import fake_episode

from rcnf_gym.eval.diagnose import (
    auc_against,
    diagnose,
    evaluated_episodes,
    hidden_phases,
    normal_spikes,
    phase_table,
    split_levels,
    task_rows,
)
from rcnf_gym.eval.diagnose_report import diagnosis_markdown
from rcnf_gym.eval.diagnose_smoothing import (
    causal,
    check_test_settings,
    smoothing_table,
    threshold_margin,
)
from rcnf_gym.eval.metrics import EpisodeScores, frame_metrics

PHASES = ["approach"] * 8 + ["grasp"] * 6 + ["lift"] * 6 + ["transport"] * 10
T_ANOMALY = 12  # 2 grasp, 6 lift and 10 transport frames labelled abnormal


def write_phased_benchmark(path, split="val", n=8, shift=0.15):
    """``n`` episodes of 30 frames in four phases; of every four, one slippage and one gripper open
    (points shifted from frame 12 on: slippage twice as far)."""
    from rcnf_gym.data.episodes import write_episode_file

    episodes = []
    for k in range(n):
        ep = fake_episode(30, seed=200 + k, split=split, init_state_id=30 + k)
        ep["phase"] = list(PHASES)
        kind = ("", "slippage", "", "gripper_open")[k % 4]
        if kind:
            ep["points"][T_ANOMALY:] += shift * (2 if kind == "slippage" else 1)
            ep["anomaly_label"] = (np.arange(30) >= T_ANOMALY).astype(np.int8)
            ep["attrs"].update(anomaly_type=kind, t_anomaly=T_ANOMALY, anomaly_params={})
        episodes.append((f"ep{k}", ep))
    attrs = {"benchmark": "LIBERO-Anomaly-10", "benchmark_split": split, "num_points": 64}
    write_episode_file(path, episodes, attrs | {"point_source": "geometry"})
    return path


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    from rcnf_gym.eval.evaluate import evaluate

    d = tmp_path_factory.mktemp("diagnose")
    bench = write_phased_benchmark(d / "val.h5")
    fit_mahalanobis(d / "maha")
    results = evaluate(bench, [d / "maha"], d / "eval", progress=False)["maha"]
    detector, episodes = evaluated_episodes(d / "maha", bench, d / "eval")
    return SimpleNamespace(dir=d, bench=bench, results=results, detector=detector, episodes=episodes)


def test_k_1_reproduces_evaluates_own_figures(evaluated):
    table = smoothing_table(evaluated.episodes, [("max", 1), ("mean", 1)], warmup=11)
    assert [r["row"] for r in table] == ["score", "max k=1", "mean k=1"]
    assert 0.6 < evaluated.results["average"]["auc"] < 0.99  # not a trivial benchmark
    for row in table:
        for kind, figures in row["results"].items():
            for key, value in figures.items():
                assert value == pytest.approx(evaluated.results[kind][key]), (row["row"], kind, key)


def test_causal_aggregation_looks_only_backwards():
    scores = np.random.default_rng(0).normal(size=20)
    for k in (1, 3, 7):
        for how, f in (("max", np.max), ("mean", np.mean)):
            expected = [f(scores[max(0, t - k + 1) : t + 1]) for t in range(len(scores))]
            np.testing.assert_allclose(causal(scores, k, how), expected)


def test_the_margin_row_puts_every_task_on_its_threshold_scale():
    rng = np.random.default_rng(1)
    labels = (np.arange(40) >= 20).astype(np.int64)
    episodes = []
    for task, level in (("A", 0.0), ("B", 10.0)):  # B scores 10 higher everywhere, threshold too
        for k, anomaly in enumerate(("", "slippage")):
            scores = level + rng.normal(size=40) + (2.0 * labels if anomaly else 0.0)
            y = labels if anomaly else np.zeros(40, np.int64)
            episodes.append(
                EpisodeScores(f"{task}{k}", task, anomaly, scores, y, level + 1.0, 20 if anomaly else -1)
            )
    score, margin = smoothing_table(episodes, [("margin", None)], warmup=0)
    assert margin["row"] == "margin"
    pooled = frame_metrics(
        np.concatenate([e.scores for e in threshold_margin(episodes)]),
        np.concatenate([e.labels for e in episodes]),
    )
    assert margin["results"]["slippage"]["auc"] == pytest.approx(pooled["auc"])
    # each task's own figures do not move; the pooled ones no longer mix two score levels
    assert margin["results"]["slippage"]["task_auc"] == pytest.approx(
        score["results"]["slippage"]["task_auc"]
    )
    assert margin["results"]["slippage"]["auc"] > score["results"]["slippage"]["auc"] + 0.1


def test_a_test_split_is_read_for_one_chosen_row_only():
    from rcnf_gym.errors import BadValueError, ConflictingOptionsError

    assert check_test_settings(["1", "mean:5", "margin"], "val") == [
        ("max", 1),
        ("mean", 1),
        ("mean", 5),
        ("margin", None),
    ]
    assert check_test_settings(["max:5"], "test") == [("max", 5)]
    assert check_test_settings(["margin"], "test") == [("margin", None)]
    for settings in (["5"], ["max:5", "mean:5"], ["max:5", "margin"]):
        with pytest.raises(ConflictingOptionsError, match="chosen on the validation benchmark"):
            check_test_settings(settings, "test")
    with pytest.raises(BadValueError, match="max:K or mean:K"):
        check_test_settings(["median:3"], "val")


def test_the_task_rows_are_summarizes_per_task_figures(evaluated):
    (row,) = task_rows(evaluated.episodes)
    per_task = {k: r["per_task"]["TASK_A"] for k, r in evaluated.results.items() if k != "average"}
    assert row["task"] == "TASK_A" and set(row["anomalies"]) == set(per_task) == {"gripper_open", "slippage"}
    for kind, m in per_task.items():
        assert row["anomalies"][kind] == pytest.approx({"auc": m["auc"], "ap": m["ap"]})
    normal = np.concatenate([e.scores for e in evaluated.episodes if not e.anomaly])
    assert row["normal_mean"] == pytest.approx(normal.mean()) and row["threshold"] == 1e9


def test_spikes_are_the_normal_episodes_above_the_level(evaluated):
    from rcnf_gym.eval.diagnose import episode_frames

    frames = episode_frames(evaluated.bench)
    normal = [e for e in evaluated.episodes if not e.anomaly]
    level = float(np.median([e.scores.max() for e in normal]))
    spikes = normal_spikes(evaluated.episodes, frames, level)
    assert {s["episode"] for s in spikes} == {e.name for e in normal if e.scores.max() > level}
    for s in spikes:
        assert s["phase"] == PHASES[s["frame"]] and s["clipped"] in (True, False)


def test_the_phase_tables_count_each_labelled_frame_once(evaluated):
    from rcnf_gym.eval.diagnose import episode_frames

    frames, warmup = episode_frames(evaluated.bench), 11
    table = phase_table(evaluated.episodes, frames, warmup)
    rows = {r["kind"]: r["phases"] for r in table["rows"]}
    assert set(rows) == {"normal", "slippage", "gripper_open"}
    assert list(rows["slippage"]) == ["grasp", "lift", "transport"]  # from t_anomaly = 12 on
    assert [c["frames"] for c in rows["slippage"].values()] == [2 * 2, 2 * 6, 2 * 10]
    assert sum(c["share"] for c in rows["normal"].values()) == pytest.approx(1.0)
    assert table["mean"]["slippage"]["transport"] == rows["slippage"]["transport"]["auc"]  # one task
    hidden = hidden_phases(evaluated.episodes, frames, warmup)
    normal = np.concatenate([e.scores[warmup:] for e in evaluated.episodes if not e.anomaly])
    slip = [e for e in evaluated.episodes if e.anomaly == "slippage"]
    assert hidden["slippage"]["hidden_share"] == pytest.approx(8 / 18)
    assert hidden["slippage"]["all"]["auc"] == pytest.approx(
        auc_against(normal, np.concatenate([e.scores[T_ANOMALY:] for e in slip]))
    )
    assert hidden["slippage"]["without"]["auc"] == pytest.approx(
        auc_against(normal, np.concatenate([e.scores[20:] for e in slip]))  # transport only
    )


def test_split_levels_score_each_demonstration_split(evaluated):
    from rcnf_gym.data.demos import open_window_splits

    demos = write_demos(evaluated.dir / "demos.h5")
    levels = split_levels(evaluated.detector, demos, stride=4)
    splits = open_window_splits(demos, window=12, stride=4)
    assert list(levels) == ["train", "val", "calib1", "calib2"]  # no reference demos in this file
    for name, level in levels.items():
        assert level["windows"] == len(splits[name]) and level["median"] <= level["p95"]


def test_the_diagnosis_page_holds_every_part(evaluated):
    d = diagnose(evaluated.detector, evaluated.episodes, evaluated.bench, spike_level=-1e9)
    page = diagnosis_markdown(d)
    assert d["splits"] is None and len(d["spikes"]) == 4  # every normal episode is above -1e9
    for text in (
        "| task 5 | ",
        "## Normal episodes with a score above -1e+09 (4)",
        "- task 5 slippage: grasp",
    ):
        assert text in page
    assert "| slippage | 44% |" in page


def test_scores_not_cached_are_a_missing_file_error(evaluated, tmp_path):
    from rcnf_gym.errors import MissingFileError

    with pytest.raises(MissingFileError, match="the output folder of `rcnf-gym evaluate"):
        evaluated_episodes(evaluated.dir / "maha", evaluated.bench, tmp_path / "none")
    other = write_phased_benchmark(tmp_path / "other.h5", n=4)
    with pytest.raises(MissingFileError, match=r"eval/scores: no such file.*run `rcnf-gym evaluate"):
        evaluated_episodes(evaluated.dir / "maha", other, evaluated.dir / "eval")


def test_after_an_evaluation_of_some_tasks_only_theirs_are_read(tmp_path):
    from episode_files import write_benchmark

    from rcnf_gym.eval.evaluate import evaluate

    bench = write_benchmark(tmp_path / "bench.h5", tasks=("TASK_A", "TASK_B"))
    fit_mahalanobis(tmp_path / "maha")  # knows TASK_A only: TASK_B's episodes cannot be scored
    evaluate(bench, [tmp_path / "maha"], tmp_path / "eval", progress=False, tasks=["TASK_A"])
    _, episodes = evaluated_episodes(tmp_path / "maha", bench, tmp_path / "eval")
    assert {e.task for e in episodes} == {"TASK_A"} and len(episodes) == 4


@pytest.mark.parametrize(
    "module", ["rcnf_gym.eval.diagnose", "rcnf_gym.eval.diagnose_report", "rcnf_gym.eval.diagnose_smoothing"]
)
def test_docstring_examples(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0

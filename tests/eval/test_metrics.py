import numpy as np
import pytest

from rcnf_gym.eval.metrics import EpisodeScores, alarm_onsets, episode_outcome, frame_metrics, summarize
from rcnf_gym.eval.report import auc_ap_table, episode_table, per_task_table, write_report


def test_frame_metrics_match_a_hand_checked_example():
    scores = np.array([0.1, 0.4, 0.35, 0.8])
    labels = np.array([0, 0, 1, 1])
    m = frame_metrics(scores, labels)
    # pairs (abnormal, normal): (0.35>0.1) (0.35<0.4) (0.8>0.1) (0.8>0.4) -> 3 of 4
    assert m["auc"] == pytest.approx(0.75)
    # ranking 0.8(+) 0.4(-) 0.35(+) 0.1(-): AP = (1/1 + 2/3) / 2
    assert m["ap"] == pytest.approx((1 + 2 / 3) / 2)


def test_frame_metrics_refuse_one_class_and_nan():
    with pytest.raises(ValueError, match="both normal and abnormal"):
        frame_metrics(np.array([0.1, 0.2]), np.array([0, 0]))
    with pytest.raises(ValueError, match="NaN"):
        frame_metrics(np.array([np.nan, 0.2]), np.array([0, 1]))


def test_alarm_onsets_and_episode_outcome():
    assert alarm_onsets(np.array([1, 1, 0, 1, 0, 0, 1], bool)) == 3
    out = episode_outcome(np.array([0, 1, 0, 0, 0, 0, 1, 1], bool), t_anomaly=4)
    assert out == {"detected": True, "delay_steps": 2, "false_alarms_before": 1}
    assert episode_outcome(np.array([1, 1, 0, 0], bool), t_anomaly=2, warmup=2)["false_alarms_before"] == 0
    assert episode_outcome(np.zeros(5, bool), t_anomaly=2)["detected"] is False


def _episode(kind, task, scores, t_anomaly=-1, threshold=0.5):
    scores = np.asarray(scores, float)
    labels = (
        (np.arange(len(scores)) >= t_anomaly).astype(int) if t_anomaly >= 0 else np.zeros(len(scores), int)
    )
    return EpisodeScores(f"{kind}-{task}", task, kind, scores, labels, threshold, t_anomaly)


def test_summarize_pairs_each_anomaly_with_the_normals_of_its_tasks():
    eps = [
        _episode("slippage", "A", [0.1, 0.2, 0.9, 0.9], t_anomaly=2),
        _episode("slippage", "A", [0.1, 0.1, 0.2, 0.3], t_anomaly=2),  # missed
        _episode("gripper_open", "B", [0.1, 0.8, 0.9], t_anomaly=1),
        _episode("", "A", [0.1, 0.2, 0.6, 0.1]),  # one false alarm
        _episode("", "B", [0.0, 0.1, 0.2]),
    ]
    summary = summarize(eps, warmup=0)
    s = summary["slippage"]
    assert (s["episodes"], s["normal_episodes"], s["tpr"], s["tnr"]) == (2, 1, 0.5, 0.0)
    assert s["delay_steps"] == 0 and s["delay_ms"] == 0 and s["false_alarms_per_normal_episode"] == 1
    g = summary["gripper_open"]
    assert (g["normal_episodes"], g["tpr"], g["tnr"], g["auc"]) == (1, 1.0, 1.0, 1.0)
    assert summary["average"]["tpr"] == pytest.approx(0.75)
    table = auc_ap_table({"det": summary}, "Table 1")
    assert "Gripper Slippage AUC" in table and "| det |" in table
    assert "Gripper Open" in episode_table({"det": summary})


def test_per_task_figures_do_not_mix_score_scales():
    # each task separates perfectly on its own, but task B's normal frames score above task A's
    # abnormal ones: pooled, the tasks' scales collide; per task, both are perfect
    eps = [
        _episode("slippage", "A", [0.1, 0.1, 0.5, 0.5], t_anomaly=2),
        _episode("slippage", "B", [5.0, 5.0, 9.0, 9.0], t_anomaly=2),
        _episode("", "A", [0.1, 0.2, 0.1, 0.2]),
        _episode("", "B", [5.0, 5.1, 5.0, 5.1]),
    ]
    s = summarize(eps, warmup=0)["slippage"]
    assert s["per_task"]["A"]["auc"] == s["per_task"]["B"]["auc"] == 1.0
    assert s["task_auc"] == s["task_ap"] == 1.0
    a = [e for e in eps if e.task == "A"]
    assert s["per_task"]["A"] == frame_metrics(
        np.concatenate([e.scores for e in a]), np.concatenate([e.labels for e in a])
    )
    assert s["auc"] < 0.8  # B's normal 5.0 outranks A's abnormal 0.5
    summary = summarize(eps, warmup=0)
    assert summary["average"]["task_auc"] == 1.0
    opened = [_episode("gripper_open", "A", [0.1, 0.1, 0.9, 0.9], t_anomaly=2), eps[2]]
    only_abnormal = summarize([*opened, _episode("gripper_open", "C", [0.9, 0.9], t_anomaly=0)], warmup=0)
    assert "C" not in only_abnormal["gripper_open"]["per_task"]  # no normal frame of C: no AUC of its own
    assert only_abnormal["gripper_open"]["task_auc"] == 1.0  # A's
    table = per_task_table({"det": summary})
    assert "| det | A | 1.000 | 1.000 |" in table and "| det | B | 1.000 | 1.000 |" in table


def test_report_has_the_per_task_tables(tmp_path):
    summary = summarize(
        [_episode("gripper_open", "B", [0.1, 0.8, 0.9], t_anomaly=1), _episode("", "B", [0.0, 0.1, 0.2])], 0
    )
    text = write_report({"det": summary}, tmp_path).read_text()
    assert "averaged over the tasks" in text and "**Per task: frame-level" in text


def test_onset_metrics_use_only_the_first_frames_after_t_anomaly():
    from rcnf_gym.eval.metrics import EpisodeScores, onset_metrics, summarize

    late = np.r_[np.zeros(10), np.zeros(40), np.full(10, 5.0)]  # fires only 40 frames after t_anomaly
    labels = (np.arange(60) >= 10).astype(int)
    abnormal = EpisodeScores("a", "T", "x", late, labels, 1.0, t_anomaly=10)
    normal = EpisodeScores("n", "T", "", np.zeros(60) + 0.1, np.zeros(60, int), 1.0)
    assert onset_metrics([abnormal], [normal])["auc"] < 0.5  # the onset window scores as low as normal
    row = summarize([abnormal, normal], warmup=0)["x"]
    assert row["tpr"] == 1.0 and row["detected_within_20"] == 0.0 and row["auc"] > row["onset_auc"]

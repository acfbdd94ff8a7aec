"""``examples/libero_eval_loop.py``: a loop written as LIBERO's evaluation scripts are, with a
monitor around its own OffScreenRenderEnv and the book-task expert standing in for a VLA."""

from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_libero_style_loop_runs_monitored_to_success(tmp_path, monkeypatch):
    from episode_files import fit_mahalanobis

    from rcnf_gym.envs.tasks import resolve_task

    monkeypatch.syspath_prepend(str(EXAMPLES))
    from libero_eval_loop import main

    detector = fit_mahalanobis(tmp_path / "det", tasks=(resolve_task(5).name,))
    (row,) = main(["--detector", str(detector), "--suite", "libero_10", "--task", "5", "--episodes", "1"])
    assert row["success"] and 50 < row["steps"] < 520
    assert np.isfinite(row["max_score"]) and row["first_alarm"] is None  # the threshold is 1e9
    assert row["image"] == (128, 128, 3)  # the loop's own camera observation, kept

"""experiments/demo.toml end to end on the real book-task scene (about 5 minutes on 2 loaded
cores, collection most of it): marked slow."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rcnf_gym.experiments.runner import run_experiment

DEMO = Path(__file__).parents[2] / "experiments" / "demo.toml"


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_the_demo_experiment_runs_end_to_end_then_skips_everything(tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.chdir(tmp_path)
    ran = run_experiment(DEMO, progress=False)
    assert len(ran) == 10
    out = Path("runs/experiment_demo")
    results = json.loads((out / "eval" / "results.json").read_text())
    assert set(results) == {"rcnf", "rcnf_window", "knn", "knn_ref"}
    assert {"gripper_open", "slippage", "spatial_misalignment"} <= set(results["knn"])
    assert (out / "eval" / "per_task_auc.png").stat().st_size > 0
    assert run_experiment(DEMO, progress=False) == []

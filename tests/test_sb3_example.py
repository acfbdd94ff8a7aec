"""``examples/sb3_ppo_anomaly.py`` end to end on the book task, on a small budget: expert demos, a
Mahalanobis monitor, PPO trained against the anomaly penalty, and the evaluation's statistics."""

import json
import os
import subprocess
import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sb3_ppo_anomaly.py"


def test_sb3_ppo_example_trains_and_evaluates_with_anomaly_statistics(tmp_path):
    args = "--timesteps 1536 --n-envs 2 --n-steps 128 --batch-size 64 --n-epochs 2 --max-episode-steps 100"
    args += " --demos 2 --eval-episodes 2 --penalty 0.01 --max-penalty 1.0"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    out = subprocess.run(
        [sys.executable, str(EXAMPLE), *args.split(), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=420,
        env=env,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    report = json.loads((tmp_path / "eval.json").read_text())
    assert (tmp_path / "model.zip").exists()

    train = report["train"]
    assert train["timesteps"] >= 1536 and train["steps"] == train["timesteps"]
    assert train["episodes"] >= 1536 // 100 - 2  # 100-step episodes, ended by SB3's auto-reset
    assert 0.0 <= train["mean_penalty"] <= 1.0 and 0.0 <= train["alarm_rate"] <= 1.0

    rows = report["eval"]["episodes"]
    assert len(rows) == 2 and report["eval"]["summary"]["episodes"] == 2
    for row in rows:
        assert 1 <= row["length"] <= 100 and 0 <= row["alarms"] <= row["length"] + 1
        assert row["max_score"] >= row["mean_score"]
    assert report["eval"]["summary"]["alarms_per_episode"] == sum(r["alarms"] for r in rows) / 2
    assert "alarms per episode" in out.stdout

"""Small episode dicts in the HDF5 layout, for tests that need an episode file without a simulator."""

from __future__ import annotations

import numpy as np


def fake_episode(length, task="TASK_A", init_state_id=0, seed=0, split="train", rng=None):
    rng = rng or np.random.default_rng(seed)
    return {
        "actions": rng.uniform(-1, 1, (length, 7)).astype(np.float32),
        "robot_state": rng.normal(size=(length, 16)).astype(np.float32),
        "points": rng.uniform(-1, 1, (length, 64, 2)).astype(np.float32),
        "object_poses": rng.normal(size=(length, 2, 7)),
        "object_names": ["book", "caddy"],
        "phase": ["approach"] * (length // 2) + ["grasp"] * (length - length // 2),
        "is_success": np.arange(length) > length - 3,
        "attrs": {
            "task_index": 5,
            "task_name": task,
            "prompt": f"prompt of {task}",
            "init_state_id": init_state_id,
            "seed": seed,
            "split": split,
            "success": True,
            "reason": "",
            "expert_params": {"speed": 0.8, "approach_offset": [0.0, 0.001, -0.002]},
        },
    }

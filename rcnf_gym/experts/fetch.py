"""The scripted expert of Fetch pick-and-place: reach above the cube, descend, pinch, carry, hold.

Fetch moves its grip site by position deltas (1.0 = 5 cm) with a fixed hand orientation, and the
gripper's +1 opens it, -1 closes it. The expert reads the cube and the goal from ``info``
(privileged state, like the LIBERO experts); the goal may be on the table or in the air, and the
cube counts as placed once it is within Fetch's 5 cm of it, so the expert holds it at the goal
(Fetch's own success check is then true) and is ``done`` when the cube has stayed there a few steps.
It has the same interface as the LIBERO experts (``phase``, ``done``, ``params``, ``restart``).

>>> expert = FetchExpert(seed=0)
>>> expert.phase, expert.done
('approach', False)
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from rcnf_gym.envs.adapter import eef_position
from rcnf_gym.envs.tasks import FETCH_TASK_INDEX, TaskSpec, task_spec

POS_SCALE = 0.05
OPEN, CLOSE = 1.0, -1.0
FETCH_PHASES = ("approach", "descend", "grasp", "lift", "transport", "hold", "done")


class FetchExpert:
    """Pick-and-place for the Fetch task, with per-episode variation drawn from ``seed``."""

    task_indices: ClassVar[tuple[int, ...]] = (FETCH_TASK_INDEX,)

    def __init__(self, task: int | str | TaskSpec = FETCH_TASK_INDEX, seed: int | None = None) -> None:
        self.task = task_spec(task)
        if self.task.index not in self.task_indices:
            raise ValueError(f"FetchExpert solves tasks {self.task_indices}, not {self.task.index}")
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode; draws this episode's variation from ``seed``."""
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.params: dict[str, Any] = {
            "speed": float(self.rng.uniform(0.6, 1.0)),
            "approach_height": float(self.rng.uniform(0.06, 0.12)),
            "grasp_offset": self.rng.uniform(-0.004, 0.004, 3).round(5).tolist(),
            "grasp_steps": int(self.rng.integers(4, 8)),
            "hold_steps": int(self.rng.integers(3, 7)),
        }
        self.phase_index = 0
        self.elapsed = 0

    @property
    def phase(self) -> str:
        return FETCH_PHASES[self.phase_index]

    @property
    def done(self) -> bool:
        return self.phase == "done"

    @property
    def current_object(self) -> str | None:
        return None if self.done else "object0"

    def restart(self, obs: dict, info: dict) -> None:
        """Re-plan from the current scene: start again from the approach."""
        self.phase_index, self.elapsed = 0, 0

    def _advance(self) -> None:
        self.phase_index += 1
        self.elapsed = 0

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        eef = eef_position(obs)
        cube = np.asarray(info["object_poses"]["object0"][:3], dtype=np.float64)
        goal = np.asarray(info["object_poses"]["target"][:3], dtype=np.float64)
        grasp = cube + np.asarray(self.params["grasp_offset"])
        above = grasp + np.array([0, 0, self.params["approach_height"]])
        self.elapsed += 1
        # each phase: (target, gripper, finished?)
        for _ in range(len(FETCH_PHASES)):
            phase = self.phase
            if phase == "approach":
                target, grip = above, OPEN
                finished = np.linalg.norm(above - eef) < 0.01 or self.elapsed > 40
            elif phase == "descend":
                target, grip = grasp, OPEN
                finished = np.linalg.norm(grasp - eef) < 0.006 or self.elapsed > 30
            elif phase == "grasp":
                target, grip = grasp, CLOSE
                finished = self.elapsed > self.params["grasp_steps"]
            elif phase == "lift":
                target, grip = np.array([eef[0], eef[1], max(goal[2], cube[2]) + 0.05]), CLOSE
                finished = eef[2] > target[2] - 0.01 or self.elapsed > 20
            elif phase == "transport":
                target, grip = goal + (eef - cube), CLOSE
                finished = np.linalg.norm(goal - cube) < 0.01 or self.elapsed > 50
            elif phase == "hold":
                target, grip = goal + (eef - cube), CLOSE
                finished = self.elapsed > self.params["hold_steps"]
            else:
                return np.array([0, 0, 0, CLOSE], np.float32)  # done: hold still
            if not finished:
                break
            self._advance()
            self.elapsed = 1
        speed = self.params["speed"]
        delta = np.clip((target - eef) / POS_SCALE * 1.5, -speed, speed)
        return np.array([*delta, grip], dtype=np.float32)

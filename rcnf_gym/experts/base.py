"""The scripted-expert interface: ``expert(obs, info) -> action`` with a readable phase.

An :class:`Expert` runs a plan, a list of :class:`~rcnf_gym.experts.primitives.Stage`, that a
task subclass builds from the scene as it finds it (``plan``). Like an imitation policy it does
not check its own grasps. Per-episode variation (speed, offsets, pauses) comes from a seeded
generator, so the same seed gives the same trajectory. ``phase`` tells wrappers where it is
(anomalies are timed by phase); ``restart`` re-plans from whatever state the scene is in.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from rcnf_gym.envs.tasks import TaskSpec, resolve_task
from rcnf_gym.experts.primitives import OPEN, Stage, eef_pose, fixed

PHASES = ("approach", "grasp", "lift", "transport", "place", "release", "retreat", "push", "turn", "done")


class Expert:
    """Base class: subclasses list the task indices they solve and implement :meth:`plan`."""

    task_indices: ClassVar[tuple[int, ...]] = ()
    safe_height: ClassVar[float] = 1.20

    def __init__(self, task: int | str | TaskSpec, seed: int | None = None) -> None:
        self.task = resolve_task(task)
        if self.task.index not in self.task_indices:
            raise ValueError(f"{type(self).__name__} solves tasks {self.task_indices}, not {self.task.index}")
        self.reset(seed)

    # --------------------------------------------------------------- episode
    def reset(self, seed: int | None = None) -> None:
        """Start a new episode; draws this episode's variation from ``seed``."""
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.params: dict[str, Any] = self.sample_params(self.rng)
        self.stages: list[Stage] | None = None
        self.index = 0
        self.elapsed = 0
        self.pause_left = 0

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        """Per-episode variation; subclasses may add task-specific entries."""
        return {
            "speed": float(rng.uniform(0.6, 1.0)),
            "approach_offset": rng.uniform(-0.004, 0.004, 3).round(5).tolist(),
            "waypoint_noise": float(rng.uniform(0.0, 0.01)),
            "pause_steps": int(rng.integers(0, 6)),
        }

    def plan(self, obs: dict, info: dict) -> list[Stage]:
        """The stages for this scene (targets may read the live ``info``)."""
        raise NotImplementedError

    def restart(self, obs: dict, info: dict) -> None:
        """Re-plan from the current scene: open the gripper, rise to a safe height, then plan anew."""
        pos, quat = eef_pose(obs)
        rise = Stage(
            "retreat", fixed([pos[0], pos[1], max(pos[2], self.safe_height)], quat), OPEN, max_steps=60
        )
        self.stages = [Stage("release", fixed(pos, quat), OPEN, steps=8), rise, *self.plan(obs, info)]
        self.index, self.elapsed, self.pause_left = 0, 0, 0

    # --------------------------------------------------------------- acting
    @property
    def phase(self) -> str:
        """The current phase label (``approach``, ``grasp``, ``lift``, ..., ``done``)."""
        if self.stages is None:
            return "approach"
        if self.index >= len(self.stages):
            return "done"
        return self.stages[self.index].phase

    @property
    def current_object(self) -> str | None:
        """The object the current stage handles (grasps, carries, places), if any."""
        if self.stages is None or self.index >= len(self.stages):
            return None
        return self.stages[self.index].obj

    @property
    def done(self) -> bool:
        return self.stages is not None and self.index >= len(self.stages)

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        if self.stages is None:
            self.stages = self.plan(obs, info)
        while self.index < len(self.stages) and self.stages[self.index].done(obs, info, self.elapsed):
            self.index += 1
            self.elapsed = 0
            self.pause_left = self.params.get("pause_steps", 0) if self.rng.random() < 0.3 else 0
        if self.index >= len(self.stages):
            gripper = self.stages[-1].gripper if self.stages else OPEN
            return np.array([0, 0, 0, 0, 0, 0, gripper], np.float32)  # hold still
        stage = self.stages[self.index]
        if self.pause_left > 0:
            self.pause_left -= 1
            return np.array([0, 0, 0, 0, 0, 0, stage.gripper], np.float32)
        self.elapsed += 1
        return stage.action(obs, info)

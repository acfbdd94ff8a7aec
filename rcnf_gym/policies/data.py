"""What the imitation policy learns from: per-frame observation features and action chunks.

A policy sees, at step ``t``, the frames ``t, t - gap, ..., t - (frames - 1) * gap`` (frame 0
repeated before the episode's start, as a monitor pads its window) of what the env observes:
``robot_state`` (16) and ``points`` (N x 2), flattened. Its target is the chunk of the next
``chunk`` actions (the episode's last action repeated past its end). :func:`frame_features` is
the one function that turns frames into features, in training and at run time alike.

>>> import numpy as np
>>> rs, pts = np.zeros((5, 16), np.float32), np.zeros((5, 4, 2), np.float32)
>>> frame_features(rs, pts, t=3, frames=2, gap=2).shape
(48,)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rcnf_gym.envs.adapter import ROBOT_STATE_DIM

ACTION_DIM = 7
STD_FLOOR = 1e-2
"""the smallest per-feature scale: a coordinate that never moves in the demonstrations (an object
out of view) must not blow up a small change at run time"""


def history_frames(t: int, frames: int, gap: int) -> list[int]:
    """The frame indices a policy sees at step ``t``, oldest first (clipped at frame 0).

    >>> history_frames(5, 3, 4)
    [0, 1, 5]
    """
    return [max(t - k * gap, 0) for k in reversed(range(frames))]


def frame_features(robot_state: np.ndarray, points: np.ndarray, t: int, frames: int, gap: int) -> np.ndarray:
    """The flat feature vector at step ``t`` of an episode's ``robot_state`` ``(L, 16)`` and
    ``points`` ``(L, N, 2)`` (only frames up to ``t`` are read)."""
    idx = history_frames(t, frames, gap)
    return np.concatenate([robot_state[idx].reshape(-1), points[idx].reshape(-1)]).astype(np.float32)


def episode_features(robot_state: np.ndarray, points: np.ndarray, frames: int, gap: int) -> np.ndarray:
    """Every step's features of one episode, ``(L, frames * (16 + 2N))``."""
    length = len(robot_state)
    ks = np.arange(length)[:, None] - gap * np.arange(frames)[::-1][None]
    idx = np.clip(ks, 0, None)
    rs = robot_state[idx].reshape(length, -1)
    pts = points[idx].reshape(length, -1)
    return np.concatenate([rs, pts], axis=1).astype(np.float32)


def episode_chunks(actions: np.ndarray, chunk: int) -> np.ndarray:
    """Every step's target chunk ``(L, chunk, 7)``: actions ``t .. t+chunk-1``, the last repeated."""
    length = len(actions)
    idx = np.minimum(np.arange(length)[:, None] + np.arange(chunk)[None], length - 1)
    return actions[idx].astype(np.float32)


@dataclass
class PolicyData:
    """Features, chunks and task indices of the selected episodes, plus the task vocabulary."""

    features: np.ndarray
    chunks: np.ndarray
    tasks: np.ndarray
    vocabulary: list[str]
    episodes: int

    def __len__(self) -> int:
        return len(self.features)


def load_policy_data(
    path: str | Path,
    splits: Sequence[str],
    frames: int,
    gap: int,
    chunk: int,
    tasks: Sequence[str] | None = None,
    vocabulary: Sequence[str] | None = None,
) -> PolicyData:
    """Every step of the successful episodes of ``splits`` (and ``tasks``, LIBERO task names; by
    default all in the file) in a demonstrations file. ``vocabulary`` fixes the task order (a
    validation split uses the training split's)."""
    from rcnf_gym.data.episodes import episode_index, open_episode_file

    index = episode_index(path)
    chosen = [
        name
        for name, a in index.items()
        if a.get("split") in splits
        and a.get("success", True)
        and (tasks is None or a.get("task_name") in tasks)
    ]
    names = sorted({index[n]["task_name"] for n in chosen})
    vocab = list(vocabulary) if vocabulary is not None else names
    feats, chunks, task_ids = [], [], []
    with open_episode_file(path) as f:
        for name in chosen:
            task = index[name]["task_name"]
            if task not in vocab:
                continue
            g = f["episodes"][name]
            rs, pts, act = g["robot_state"][()], g["points"][()], g["actions"][()]
            if rs.shape[1] != ROBOT_STATE_DIM or act.shape[1] != ACTION_DIM:
                raise ValueError(
                    f"{str(path)!r} episode {name}: robot_state {rs.shape} and actions {act.shape}; "
                    f"expected (L, {ROBOT_STATE_DIM}) and (L, {ACTION_DIM})"
                )
            feats.append(episode_features(rs, pts, frames, gap))
            chunks.append(episode_chunks(act, chunk))
            task_ids.append(np.full(len(rs), vocab.index(task), np.int64))
    if not feats:
        return PolicyData(
            np.zeros((0, 0), np.float32),
            np.zeros((0, chunk, ACTION_DIM), np.float32),
            np.zeros(0, np.int64),
            vocab,
            0,
        )
    return PolicyData(
        np.concatenate(feats), np.concatenate(chunks), np.concatenate(task_ids), vocab, len(feats)
    )


def feature_stats(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-feature mean and scale (standard deviation, at least :data:`STD_FLOOR`)."""
    return features.mean(0).astype(np.float32), np.maximum(features.std(0), STD_FLOOR).astype(np.float32)

"""Features and chunks: what training reads is what the policy computes at run time."""

from __future__ import annotations

import numpy as np
from episode_files import write_demos
from policy_files import BOOK

from rcnf_gym.policies.data import (
    episode_chunks,
    episode_features,
    feature_stats,
    frame_features,
    load_policy_data,
)


def test_episode_features_are_the_run_time_features_of_every_step():
    rng = np.random.default_rng(0)
    rs, pts = rng.normal(size=(13, 16)).astype(np.float32), rng.normal(size=(13, 5, 2)).astype(np.float32)
    every = episode_features(rs, pts, frames=3, gap=4)
    for t in range(13):
        np.testing.assert_array_equal(every[t], frame_features(rs[: t + 1], pts[: t + 1], t, 3, 4))
    # before the history exists, frame 0 stands in (as a monitor pads its window)
    np.testing.assert_array_equal(every[0][:16], rs[0])
    np.testing.assert_array_equal(every[9][:16], rs[1])


def test_chunks_repeat_the_last_action_past_the_end():
    actions = np.arange(5 * 7, dtype=np.float32).reshape(5, 7)
    chunks = episode_chunks(actions, 3)
    np.testing.assert_array_equal(chunks[1], actions[1:4])
    np.testing.assert_array_equal(chunks[4], actions[[4, 4, 4]])


def test_load_reads_the_split_with_the_given_vocabulary(tmp_path):
    demos = write_demos(tmp_path / "d.h5", length=10, tasks=(BOOK, "OTHER_TASK"))
    train = load_policy_data(demos, ["train"], 2, 1, 4)
    assert train.vocabulary == sorted([BOOK, "OTHER_TASK"])
    assert len(train) == 2 * 4 * 10 and train.episodes == 8
    assert train.features.shape == (80, 2 * (16 + 128)) and train.chunks.shape == (80, 4, 7)
    only = load_policy_data(demos, ["val"], 2, 1, 4, tasks=[BOOK], vocabulary=train.vocabulary)
    assert set(only.tasks) == {train.vocabulary.index(BOOK)}


def test_feature_scale_has_a_floor():
    feats = np.zeros((10, 3), np.float32)
    feats[:, 0] = np.arange(10)
    mean, scale = feature_stats(feats)
    assert scale[1] == scale[2] > 0 and scale[0] > 1

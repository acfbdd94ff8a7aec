import h5py
import numpy as np
import pytest
from fake_episodes import fake_episode

from rcnf_gym.data.demos import HDF5WindowDataset, open_window_splits
from rcnf_gym.data.episodes import (
    SCHEMA_VERSION,
    EpisodeFileError,
    episode_index,
    file_attrs,
    iter_episodes,
    write_episode_file,
)


def test_round_trip_keeps_every_field(tmp_path):
    ep = fake_episode(30)
    path = tmp_path / "demos.h5"
    assert write_episode_file(path, [("ep0", ep)], {"splits": {"train": [0]}, "num_points": 64}) == 1
    [(name, back)] = list(iter_episodes(path))
    assert name == "ep0"
    for key in ("actions", "robot_state", "points", "object_poses", "is_success"):
        np.testing.assert_array_equal(back[key], ep[key])
        assert back[key].dtype == np.asarray(ep[key]).dtype
    assert back["phase"].tolist() == ep["phase"]
    assert back["object_names"] == ["book", "caddy"]
    for key, value in ep["attrs"].items():
        assert back["attrs"][key] == value
    assert back["attrs"]["length"] == 30
    attrs = file_attrs(path)
    assert attrs["schema_version"] == SCHEMA_VERSION and attrs["splits"] == {"train": [0]}


def test_mismatched_step_counts_are_refused(tmp_path):
    ep = fake_episode(10)
    ep["points"] = ep["points"][:9]
    with pytest.raises(ValueError, match="'points' has 9 steps; actions have 10"):
        write_episode_file(tmp_path / "x.h5", [("ep0", ep)], {})
    assert not (tmp_path / "x.h5").exists()  # nothing half-written is left


def test_truncated_file_gives_a_clear_error(tmp_path):
    path = tmp_path / "demos.h5"
    write_episode_file(path, [(f"ep{k}", fake_episode(40, seed=k)) for k in range(3)], {})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(EpisodeFileError, match="truncated or corrupt"):
        episode_index(path)


def test_foreign_or_missing_or_newer_file_gives_a_clear_error(tmp_path):
    foreign = tmp_path / "other.h5"
    with h5py.File(foreign, "w") as f:
        f["data/demo_0/actions"] = np.zeros((3, 7))
    with pytest.raises(EpisodeFileError, match="not an rcnf-gym episode file"):
        episode_index(foreign)
    with pytest.raises(EpisodeFileError, match="no episode file"):
        episode_index(tmp_path / "missing.h5")
    newer = tmp_path / "newer.h5"
    write_episode_file(newer, [], {})
    with h5py.File(newer, "a") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION + 1
    with pytest.raises(EpisodeFileError, match="schema version"):
        episode_index(newer)


def test_windows_are_read_lazily_with_window_and_stride(tmp_path):
    path = tmp_path / "demos.h5"
    eps = [(f"ep{k}", fake_episode(20 + k, seed=k)) for k in range(2)]
    write_episode_file(path, eps, {})
    ds = HDF5WindowDataset(path, window=12, stride=4)
    # ends at 11, 15, 19 for length 20 and 11, 15, 19 for 21
    assert len(ds) == 6 and ds.tasks == ["TASK_A"]
    assert ds._cache == {}
    w = ds[1]
    assert w["points"].shape == (12, 64, 2) and w["robot_state"].shape == (12, 16)
    np.testing.assert_array_equal(w["points"], eps[0][1]["points"][4:16])
    assert (w["episode"], w["t"], w["task"]) == (0, 15, "TASK_A")
    assert list(ds._cache) == [0]
    padded = HDF5WindowDataset(path, window=12, stride=1, pad_start=True)
    first = padded[0]
    assert first["t"] == 0 and np.array_equal(first["points"][0], first["points"][-1])
    batch = ds.get_batch([0, 5])
    assert batch["points"].shape == (2, 12, 64, 2) and batch["task"] == ["TASK_A", "TASK_A"]


def test_splits_never_share_an_episode(tmp_path):
    path = tmp_path / "demos.h5"
    eps = []
    for k, split in enumerate(["train", "train", "val", "calib1", "calib2", "train"]):
        eps.append((f"ep{k}", fake_episode(15, seed=k, init_state_id=k, split=split)))
    write_episode_file(path, eps, {})
    splits = open_window_splits(path, window=12, stride=1)
    names = {s: set(ds.episode_names) for s, ds in splits.items()}
    assert names["train"] == {"ep0", "ep1", "ep5"} and names["val"] == {"ep2"}
    for a in names:
        for b in names:
            if a != b:
                assert not names[a] & names[b]
    assert len(splits["train"]) == 3 * (15 - 11)  # windows end at frames 11..14
    padded = open_window_splits(path, window=12, stride=1, pad_start=True)
    assert len(padded["train"]) == 3 * 15  # and at every frame, padded, as a monitor sees them


def test_splits_leave_out_the_test_split_and_keep_only_the_tasks_asked_for(tmp_path):
    path = tmp_path / "demos.h5"
    eps = [
        ("a_train", fake_episode(15, task="TASK_A", init_state_id=0, split="train")),
        ("b_train", fake_episode(15, task="TASK_B", init_state_id=1, split="train")),
        ("a_test", fake_episode(15, task="TASK_A", init_state_id=40, split="test")),
    ]
    write_episode_file(path, eps, {})
    every = open_window_splits(path, window=12)
    assert set(every["train"].episode_names) == {"a_train", "b_train"}
    assert not any("a_test" in ds.episode_names for ds in every.values())
    only_a = open_window_splits(path, window=12, tasks=["TASK_A"])
    assert only_a["train"].episode_names == ["a_train"] and only_a["train"].tasks == ["TASK_A"]
    with pytest.raises(ValueError, match=r"no episodes of tasks \['TASK_C'\]"):
        open_window_splits(path, window=12, tasks=["TASK_C"])

"""The window contract: ArrayWindowDataset, from_episodes, collate/to_batch, check_batch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rcnf_gym.data.windows import (
    ArrayWindowDataset,
    WindowDataset,
    check_batch,
    collate,
    iter_batches,
    to_batch,
)


def _arrays(m=5, T=4, N=3, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (m, T, N, 2)), rng.normal(size=(m, T, 16))


def test_dataset_items_follow_the_contract():
    pts, rs = _arrays()
    ds = ArrayWindowDataset(pts, rs, ["a", "b", "a", "a", "b"], episode=[0, 0, 1, 1, 2], t=[3, 4, 3, 4, 3])
    assert isinstance(ds, WindowDataset)
    assert len(ds) == 5 and ds.tasks == ["a", "b"] and ds.prompts == {}
    w = ds[1]
    assert set(w) == {"points", "robot_state", "task", "episode", "t"}
    assert w["points"].shape == (4, 3, 2) and w["robot_state"].shape == (4, 16)
    assert (w["task"], w["episode"], w["t"]) == ("b", 0, 4)
    assert isinstance(w["episode"], int) and isinstance(w["t"], int)
    np.testing.assert_allclose(w["points"], pts[1], rtol=1e-6)
    with pytest.raises(IndexError, match="window index 5 out of range for 5"):
        ds[5]


def test_get_batch_equals_collate_of_items():
    pts, rs = _arrays()
    ds = ArrayWindowDataset(pts, rs, list("ababa"))
    fast = to_batch(ds, [4, 0, 2])
    slow = collate([ds[4], ds[0], ds[2]])
    assert set(fast) == set(slow) == {"points", "robot_state", "task", "episode", "t"}
    for key in ("points", "robot_state", "episode", "t"):
        np.testing.assert_array_equal(fast[key], slow[key])
    assert fast["task"] == slow["task"] == ["a", "a", "a"]


def test_to_batch_collates_datasets_without_get_batch():
    pts, rs = _arrays()
    inner = ArrayWindowDataset(pts, rs, list("ababa"))

    class Plain:
        tasks = inner.tasks

        def __len__(self):
            return len(inner)

        def __getitem__(self, i):
            return inner[i]

    batches = list(iter_batches(Plain(), 2))
    assert [len(b["task"]) for b in batches] == [2, 2, 1]
    np.testing.assert_array_equal(np.concatenate([b["points"] for b in batches]), inner.points)


def test_constructor_names_the_bad_shape():
    pts, rs = _arrays()
    with pytest.raises(ValueError, match=r"robot_state must have shape \(M=5, T=4, 16\); got \(5, 4, 15\)"):
        ArrayWindowDataset(pts, rs[..., :15], list("aaaaa"))
    with pytest.raises(ValueError, match=r"points must have shape \(M=4, T, N, 2\)"):
        ArrayWindowDataset(pts, rs, list("aaaa"))
    with pytest.raises(ValueError, match=r"tasks \['b'\] that are not in tasks=\['a'\]"):
        ArrayWindowDataset(pts, rs, list("aaaab"), tasks=["a"])


def test_from_episodes_cuts_windows_ending_at_t():
    L, N = 7, 2
    frames = np.arange(L, dtype=np.float32)
    ep = {
        "points": np.broadcast_to(frames[:, None, None], (L, N, 2)),
        "robot_state": np.broadcast_to(frames[:, None], (L, 16)),
        "task": "a",
        "episode": 11,
    }
    ds = ArrayWindowDataset.from_episodes([ep], window=3, stride=2)
    assert ds.t.tolist() == [2, 4, 6] and ds.episode.tolist() == [11, 11, 11]
    for i in range(len(ds)):
        w = ds[i]
        assert w["points"][:, 0, 0].tolist() == [w["t"] - 2, w["t"] - 1, w["t"]]
        assert w["robot_state"][:, 5].tolist() == [w["t"] - 2, w["t"] - 1, w["t"]]
    padded = ArrayWindowDataset.from_episodes([ep], window=3, pad_start=True)
    assert padded.t.tolist() == list(range(L))
    assert padded[0]["points"][:, 0, 0].tolist() == [0, 0, 0]
    assert padded[1]["points"][:, 0, 0].tolist() == [0, 0, 1]
    with pytest.raises(ValueError, match="no episode is long enough for a window of 9"):
        ArrayWindowDataset.from_episodes([ep], window=9)


def test_check_batch_accepts_numpy_and_torch():
    pts, rs = _arrays(m=2)
    assert check_batch({"points": pts, "robot_state": rs, "task": ["a", "b"]}) == 2
    batch = {"points": torch.as_tensor(pts), "robot_state": torch.as_tensor(rs), "task": ("a", "b")}
    assert check_batch(batch, window=4, num_points=3) == 2


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda b: b.pop("task"), r"lacks \['task'\]"),
        (
            lambda b: b.update(points=b["points"][0]),
            r"points must have shape \(B, T=4, N=3, 2\); got \(4, 3, 2\).*batch",
        ),
        (
            lambda b: b.update(points=b["points"][:, :, :2]),
            r"points must have shape \(B, T=4, N=3, 2\); got \(2, 4, 2, 2\)",
        ),
        (
            lambda b: b.update(robot_state=b["robot_state"][:, :3]),
            r"robot_state must have shape \(B=2, T=4, 16\)",
        ),
        (lambda b: b.update(task="a"), r"task must be a sequence of B=2 strings; got 'a'"),
        (lambda b: b.update(task=["a"]), r"task must be a sequence of B=2 strings; got 1 items"),
    ],
)
def test_check_batch_names_what_is_wrong(change, message):
    pts, rs = _arrays(m=2)
    batch = {"points": pts, "robot_state": rs, "task": ["a", "b"]}
    change(batch)
    with pytest.raises(ValueError, match=message):
        check_batch(batch, window=4, num_points=3)


@pytest.mark.parametrize("as_torch", [False, True])
def test_check_batch_reports_nan_with_its_index(as_torch):
    pts, rs = _arrays(m=2)
    rs[1, 2, 7] = np.nan
    if as_torch:
        pts, rs = torch.as_tensor(pts), torch.as_tensor(rs)
    with pytest.raises(ValueError, match=r"robot_state must be finite; found nan at index \(1, 2, 7\)"):
        check_batch({"points": pts, "robot_state": rs, "task": ["a", "b"]})

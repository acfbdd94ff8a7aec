"""``PerTaskDetector``: one trained detector per task behind the one :class:`Detector` interface.

RC-NF conditions a single flow on the task embedding; a per-task detector is the other end of that
choice: each task gets its own model (``rcnf-gym train --per-task``, or ``--tasks K`` each), and windows are
routed to their task's member. It is how one checks whether one shared model costs detection (the
README's per-task experiment), and how a user deploys specialists under a monitor that expects one
detector. Members bring their calibrated thresholds; members of any kind can be mixed, but all must
use the same window length and one static threshold per task (FailDetect's band is not supported).

>>> import numpy as np
>>> from rcnf_gym.data.windows import ArrayWindowDataset
>>> from rcnf_gym.detectors.baselines import KNNDetector
>>> rng = np.random.default_rng(0)
>>> a = ArrayWindowDataset(rng.normal(size=(20, 4, 3, 2)), rng.normal(size=(20, 4, 16)), ["a"] * 20)
>>> b = ArrayWindowDataset(rng.normal(size=(20, 4, 3, 2)) + 5, rng.normal(size=(20, 4, 16)), ["b"] * 20)
>>> det = PerTaskDetector({"a": KNNDetector(k=3).fit(a), "b": KNNDetector(k=3).fit(b)})
>>> det.tasks, det.window
(['a', 'b'], 4)
>>> batch = {**a.get_batch([0]), "task": ["b"]}  # task a's window judged by task b's member
>>> bool(det.score(batch)[0] > det.score(b.get_batch([0]))[0])
True
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from rcnf_gym.data.windows import WindowDataset, check_batch, is_torch
from rcnf_gym.detectors.base import CheckpointError, Detector, checked_checkpoint, detector_class


def _take(value: Any, idx: np.ndarray) -> Any:
    """Rows ``idx`` of a batch entry: an array or tensor (indexed) or a sequence (a list)."""
    if hasattr(value, "shape"):
        if is_torch(value):
            import torch

            return value[torch.as_tensor(idx, dtype=torch.long, device=value.device)]
        return value[idx]
    return [value[i] for i in idx]


class PerTaskDetector(Detector):
    """Route each window to the detector of its task; thresholds are the members' own."""

    kind = "per_task"

    def __init__(self, members: Mapping[str, Detector]) -> None:
        from rcnf_gym.monitoring import detector_warmup, detector_window

        super().__init__()
        if not members:
            raise ValueError("PerTaskDetector needs at least one member detector")
        self.members: dict[str, Detector] = {}
        self._owner: dict[str, str] = {}  # task key -> member key
        windows = {}
        for name, member in members.items():
            if not isinstance(member, Detector):
                raise TypeError(f"member {name!r} is a {type(member).__name__}, not a Detector")
            if hasattr(member, "threshold_at"):
                raise ValueError(
                    f"member {name!r} ({member.kind}) has a time-varying threshold; PerTaskDetector "
                    "combines detectors with one static threshold per task (RC-NF, Mahalanobis, kNN)"
                )
            self.members[str(name)] = member
            windows[str(name)] = detector_window(member)
            for task in member.tasks:  # type: ignore[attr-defined]
                if task in self._owner:
                    raise ValueError(
                        f"task {task!r} is known to two members, {self._owner[task]!r} and {name!r}; "
                        "each task must have exactly one detector"
                    )
                self._owner[task] = str(name)
        if len(set(windows.values())) > 1:
            raise ValueError(f"members use different window lengths {windows}; all must share one T")
        self.window = next(iter(windows.values()))
        self.pad_start = any(getattr(m, "pad_start", False) for m in self.members.values())
        self.warmup = max(detector_warmup(m) for m in self.members.values())
        self.thresholds = {
            t: m.thresholds[t] for m in self.members.values() for t in m.thresholds if t in self._owner
        }
        self.calibration = {"method": "per_member", "members": sorted(self.members)}
        # calibrate() (the base one) replaces these with thresholds from the composite's own scores,
        # which are the members' scores: the same per-task quantiles the members would set.

    @property
    def tasks(self) -> list[str]:
        """Task keys this detector knows (every member's)."""
        return list(self._owner)

    def member(self, task: str) -> Detector:
        """The detector that judges ``task`` (a key, or a prompt one of the members knows)."""
        return self.members[self._owner[self.resolve_task(task)]]

    def resolve_task(self, task: str) -> str:
        if task in self._owner:
            return task
        for member in self.members.values():
            try:
                key = member.resolve_task(task)
            except KeyError:
                continue
            if key in self._owner:
                return key
        raise KeyError(f"unknown task {task!r}; this detector knows the tasks {self.tasks}")

    def fit(self, train: WindowDataset, val: WindowDataset | None = None, **kw: Any) -> PerTaskDetector:
        """Members are trained on their own and combined afterwards (``rcnf-gym train --per-task``
        does both for RC-NF)."""
        raise NotImplementedError(
            "PerTaskDetector combines detectors that are already trained: `rcnf-gym train --per-task`, "
            "or train one per task (e.g. `rcnf-gym train --tasks 5`) and join them with "
            "PerTaskDetector({name: detector, ...}) or `rcnf-gym combine`"
        )

    def score(self, batch: Mapping[str, Any]) -> np.ndarray:
        """Each window's score from its task's member, float64 ``(B,)``."""
        n = check_batch(batch, window=self.window)
        owners = np.array([self._owner[self.resolve_task(t)] for t in batch["task"]], dtype=object)
        out = np.empty(n, dtype=np.float64)
        for name in dict.fromkeys(owners):
            idx = np.flatnonzero(owners == name)
            sub = {k: _take(v, idx) for k, v in batch.items()}
            out[idx] = self.members[name].score(sub)
        return out

    def checkpoint(self) -> dict[str, Any]:
        return {
            "config": {"members": list(self.members), "window": self.window},
            "state_dict": {},
            "members": {name: m.full_checkpoint() for name, m in self.members.items()},
        }

    @classmethod
    def from_checkpoint(cls, ckpt: Mapping[str, Any]) -> PerTaskDetector:
        members = ckpt.get("members")
        if not isinstance(members, Mapping) or not members:
            raise CheckpointError("a 'per_task' checkpoint needs a non-empty 'members' mapping")
        built = {}
        for name, sub in members.items():
            sub = checked_checkpoint(sub, f"member {name!r}")
            built[name] = detector_class(sub["kind"]).from_checkpoint(sub)
        det = cls(built)
        det._restore_common(ckpt)
        return det

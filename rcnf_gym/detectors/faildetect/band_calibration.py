"""FailDetect's calibration as a mixin: one functional band per task (:mod:`.band`) and the band's level
as the threshold at each time step, for every detector that scores as FailDetect does: the PyTorch
:class:`~rcnf_gym.detectors.faildetect.detector.FailDetectDetector` and its ONNX export
(:class:`~rcnf_gym.detectors.onnx_detector.ONNXBandDetector`).

A class using it is a :class:`~rcnf_gym.detectors.base.Detector` (``score``, ``resolve_task``,
``thresholds``, ``calibration``); it keeps the bands in ``calibration["bands"]``, so they travel
with the checkpoint or the exported file.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from rcnf_gym.data.windows import WindowDataset, iter_batches
from rcnf_gym.detectors.faildetect.band import FunctionalBand, group_trajectories, task_bands


class BandCalibrated:
    """FailDetect's ``calibrate``, ``band`` and ``threshold_at`` (see the module docs)."""

    thresholds: dict[str, float]
    calibration: dict[str, Any]
    calibration_splits_apart: ClassVar[bool] = True

    def score_episodes(self, dataset: WindowDataset, batch_size: int = 256) -> dict[str, list]:
        """Per task, one ``(t, scores)`` curve per episode of ``dataset`` (windows need ``episode``, ``t``)."""
        scores, tasks, episodes, ts = [], [], [], []
        for batch in iter_batches(dataset, batch_size):
            if "episode" not in batch or "t" not in batch:
                raise ValueError(
                    "FailDetect's band needs each window's 'episode' and 't' (end frame); this dataset's "
                    f"batches have only {sorted(batch)}"
                )
            scores.append(self.score(batch))
            tasks += [self.resolve_task(k) for k in batch["task"]]
            episodes.append(np.asarray(batch["episode"]))
            ts.append(np.asarray(batch["t"]))
        if not scores:
            raise ValueError("cannot calibrate on an empty dataset")
        return group_trajectories(np.concatenate(scores), tasks, np.concatenate(episodes), np.concatenate(ts))

    def calibrate(
        self,
        s1: WindowDataset,
        s2: WindowDataset,
        alpha: float = 0.05,
        batch_size: int = 256,
        min_support: float = 0.5,
        level: str = "episode",
        pooled: bool | None = None,
    ) -> dict[str, float]:
        """Fit one functional band per task (centre and shape on ``s1``, width on ``s2``).

        The band bounds whole normal trajectories (``level="episode"``, the only level it has). Its
        centre varies over time and does not cancel, so the splits stay apart (``pooled=True`` raises).

        Sets ``self.thresholds`` to each band's maximum (see the module docs) and returns them;
        the bands themselves go to ``self.calibration["bands"]`` (saved with the detector).
        """
        if level != "episode":
            raise ValueError(
                f"level={level!r}: FailDetect's functional band is per episode; expected 'episode'"
            )
        if pooled:
            raise ValueError(
                "pooled=True: FailDetect's band takes its centre from s1 and its width from s2; "
                "expected pooled=None or False"
            )
        c1, c2 = self.score_episodes(s1, batch_size), self.score_episodes(s2, batch_size)
        self._bands = task_bands(c1, c2, alpha=alpha, min_support=min_support)
        self.thresholds = {task: float(band.upper.max()) for task, band in self._bands.items()}
        self.calibration = {
            "alpha": float(alpha),
            "method": "functional_band",
            "min_support": float(min_support),
            "n_s1": sum(len(c) for c in c1.values()),
            "n_s2": sum(len(c) for c in c2.values()),
            "bands": {task: band.to_dict() for task, band in self._bands.items()},
        }
        return dict(self.thresholds)

    def band(self, task: str) -> FunctionalBand:
        """The calibrated band of ``task`` (key or known prompt)."""
        if not getattr(self, "_bands", None):
            self._bands = {
                k: FunctionalBand.from_dict(v) for k, v in (self.calibration.get("bands") or {}).items()
            }
        if not self._bands:
            raise RuntimeError("FailDetectDetector has no band yet: call calibrate(s1, s2) first")
        key = self.resolve_task(task)
        if key not in self._bands:
            raise KeyError(f"no band for task {task!r}; calibrated tasks: {sorted(self._bands)}")
        return self._bands[key]

    def threshold_at(self, task: str, t: Any) -> float | np.ndarray:
        """The band's level at episode time step(s) ``t`` (a window's end frame): a float for an int
        ``t``, an array for an array of them."""
        level = self.band(task).level(t)
        return float(level) if np.ndim(level) == 0 else level

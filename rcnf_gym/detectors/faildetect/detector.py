"""``FailDetectDetector``: FailDetect's logpZO score behind the common :class:`Detector` interface.

Score of a window: ``||O + v(O, 0)||^2`` (sum over the window's real frames and channels), with ``O``
the standardised entangled window (points and robot state concatenated per frame, see
:mod:`.model`). Calibration is FailDetect's own: a time-varying functional conformal band per task
(:mod:`.band`); :meth:`threshold_at` gives its level at an episode time step. :meth:`threshold`
must be one float per task: it is the band's maximum over time, the static threshold that keeps the
band's guarantee (a normal episode that never crosses the band never crosses its maximum either).

>>> import numpy as np
>>> from rcnf_gym.data.windows import ArrayWindowDataset
>>> rng = np.random.default_rng(0)
>>> ds = ArrayWindowDataset(rng.normal(size=(8, 4, 3, 2)), rng.normal(size=(8, 4, 16)), ["a"] * 8)
>>> det = FailDetectDetector(window=4, num_points=3, down_dims=(8, 16), step_embed_dim=8, task_dim=4)
>>> det.fit(ds, epochs=1, progress=False).score(ds.get_batch([0, 1])).shape
(2,)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from rcnf_gym.data.windows import WindowDataset
from rcnf_gym.detectors.base import Detector
from rcnf_gym.detectors.faildetect.band_calibration import BandCalibrated
from rcnf_gym.detectors.faildetect.config import FailDetectConfig
from rcnf_gym.detectors.faildetect.model import LogpZO, ObsNorm, entangle
from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary


class FailDetectDetector(BandCalibrated, Detector):
    """FailDetect (logpZO flow matching) on the entangled window; see the module docs.

    Build with a :class:`FailDetectConfig` or its fields as keywords, then :meth:`fit` on normal windows.
    """

    kind = "faildetect"

    def __init__(
        self, config: FailDetectConfig | None = None, *, device: str = "cpu", **config_kw: Any
    ) -> None:
        super().__init__()
        config = config or FailDetectConfig()
        self.config = config.replace(**config_kw) if config_kw else config
        self.device = torch.device(device)
        self.model: LogpZO | None = None
        self.vocab: TaskVocabulary | None = None
        self.norm: ObsNorm | None = None
        self.history: list[dict[str, Any]] = []
        self._bands: dict[str, Any] = {}  # task -> FunctionalBand, built from calibration on use

    def build(self, vocab: TaskVocabulary, norm: ObsNorm, seed: int = 0) -> FailDetectDetector:
        """A fresh (untrained) model for ``vocab``'s tasks and ``norm``; weights depend only on ``seed``."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.model = LogpZO(self.config, len(vocab)).to(self.device)
        self.vocab, self.norm = vocab, norm
        return self

    def _require(self) -> tuple[LogpZO, TaskVocabulary, ObsNorm]:
        if self.model is None or self.vocab is None or self.norm is None:
            raise RuntimeError(
                "FailDetectDetector is not fitted: call fit(train) or rcnf_gym.detectors.load(path)"
            )
        return self.model, self.vocab, self.norm

    @property
    def window(self) -> int:
        """T, the frames of each window (the config's ``window``)."""
        return self.config.window

    # -- Detector interface -------------------------------------------------------------------
    def fit(self, train: WindowDataset, val: WindowDataset | None = None, **kw: Any) -> FailDetectDetector:
        """Rectified flow matching; keywords go to
        :class:`~rcnf_gym.detectors.faildetect.train.FailDetectTrainConfig` (``epochs``, ``batch_size``,
        ``lr``, ``seed``, ``device`` ...) plus ``out_dir``."""
        from rcnf_gym.detectors.faildetect.train import fit_faildetect

        fit_faildetect(self, train, val, **kw)
        return self

    def inputs(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
        """The model's input ``(B, T', 2N+16)`` and task indices ``(B,)`` (checked: shapes, NaN, tasks)."""
        _, vocab, norm = self._require()
        x = entangle(batch, self.config, norm, self.device)
        task = torch.as_tensor([vocab.index(t) for t in batch["task"]], dtype=torch.long, device=self.device)
        return x, task

    def score(self, batch: Mapping[str, Any]) -> np.ndarray:
        """``||O + v(O, 0)||^2`` of each window, float64 ``(B,)``; higher = more anomalous."""
        model, _, _ = self._require()
        x, task = self.inputs(batch)
        if model.training:
            model.eval()
        with torch.inference_mode():
            return model(x, task).to("cpu", torch.float64).numpy()

    def resolve_task(self, task: str) -> str:
        return self._require()[1].resolve(task)

    @property
    def tasks(self) -> list[str]:
        """Task keys this detector knows."""
        return list(self._require()[1].keys)

    # -- checkpoints ------------------------------------------------------------------------------
    def checkpoint(self) -> dict[str, Any]:
        model, vocab, norm = self._require()
        return {
            "config": self.config.to_dict(),
            "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
            "vocabulary": vocab.to_dict(),
            "normalization": norm.to_dict(),
            "history": list(self.history),
        }

    @classmethod
    def from_checkpoint(cls, ckpt: Mapping[str, Any], device: str = "cpu") -> FailDetectDetector:
        det = cls(FailDetectConfig.from_dict(dict(ckpt["config"])), device=device)
        det.build(TaskVocabulary.from_dict(ckpt["vocabulary"]), ObsNorm.from_dict(ckpt["normalization"]))
        assert det.model is not None
        det.model.load_state_dict(ckpt["state_dict"])
        det.model.eval()
        det.history = list(ckpt.get("history") or [])
        det._restore_common(ckpt)
        return det

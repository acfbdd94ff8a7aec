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

from rcnf_gym.data.windows import WindowDataset, iter_batches
from rcnf_gym.detectors.base import Detector
from rcnf_gym.detectors.faildetect.band import FunctionalBand, group_trajectories, task_bands
from rcnf_gym.detectors.faildetect.config import FailDetectConfig
from rcnf_gym.detectors.faildetect.model import LogpZO, ObsNorm, entangle
from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary


class FailDetectDetector(Detector):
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
        self._bands: dict[str, FunctionalBand] = {}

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

    # -- FailDetect's calibration ---------------------------------------------------------------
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
        if not self._bands:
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

"""``RCNFDetector``: the RC-NF flow behind the common :class:`~rcnf_gym.detectors.base.Detector` interface.

The score of a window is its negative log-likelihood under the flow, in nats per number
(``-log p(x | s, tau) / (T * N * 2)``): one float per window, higher = more anomalous, comparable
across window and point-set sizes. Windows are scored by the flow's inference form
(:mod:`~rcnf_gym.detectors.rcnf.inference`), on a CPU by default as one C++ loop a window
(:mod:`~rcnf_gym.detectors.rcnf.native`, built on first use where a C++ compiler is found; 0.35 ms
a window at width 32, ``benchmarks/detector_speed.py --paths``). Without it, small batches go
through ONNX Runtime where it is installed (the ``deploy`` extra), else TorchScript (traced and
frozen), and from ``EAGER_BATCH`` windows on, on a CPU, the eager flow scores, whose per-point
layer then runs as a fused kernel or in cache-sized chunks
(:mod:`~rcnf_gym.detectors.rcnf.point_pool`). ``backend`` chooses. All paths give the same scores
to float32 rounding.

>>> import numpy as np
>>> from rcnf_gym.data.windows import ArrayWindowDataset
>>> rng = np.random.default_rng(0)
>>> ds = ArrayWindowDataset(rng.normal(size=(8, 4, 3, 2)), rng.normal(size=(8, 4, 16)), ["a"] * 8)
>>> det = RCNFDetector(window=4, num_points=3, flow_steps=1, hidden=8).fit(ds, epochs=1, progress=False)
>>> det.score(ds.get_batch([0, 1])).shape
(2,)
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from rcnf_gym.data.windows import WindowDataset
from rcnf_gym.detectors.base import Detector
from rcnf_gym.detectors.rcnf.config import RCNFConfig
from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary
from rcnf_gym.detectors.rcnf.flow import RCNF
from rcnf_gym.detectors.rcnf.inputs import StateNorm, prepare

EAGER_BATCH = 64
"""Without the native scorer, batches of at least this many windows are scored eagerly on a CPU
(fused per-point kernel): the crossover with the inference form through ONNX Runtime
(``benchmarks/score_speed.py``)."""

BACKENDS = ("auto", "native", "onnxruntime", "torchscript", "eager")
"""How windows are scored: ``auto`` (on a CPU ``native`` where it is built, else ONNX Runtime where
installed, else TorchScript; on a GPU TorchScript), the inference form as C++ (``native``, every
batch size), through ``onnxruntime`` or ``torchscript`` (small batches), or the ``eager`` training
form."""


def onnxruntime_available() -> bool:
    """Whether ONNX Runtime (and ``onnx``, to export with) can be imported."""
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in ("onnxruntime", "onnx"))


class NegLogLikelihood(torch.nn.Module):
    """A window batch's negative log-likelihood under ``flow``: the module the scorer traces."""

    def __init__(self, flow: RCNF) -> None:
        super().__init__()
        self.flow = flow

    def forward(self, x: torch.Tensor, s: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        return self.flow.nll(x, s, tau)


class RCNFDetector(Detector):
    """Robot-conditioned normalizing flow detector (paper Sec. 3).

    Build with an :class:`RCNFConfig` or its fields as keywords (``RCNFDetector(hidden=64)``), then
    :meth:`fit` on normal windows. ``backend`` (one of :data:`BACKENDS`) chooses how small batches
    are scored; ``jit=False`` is ``backend="eager"``.
    """

    kind = "rcnf"

    def __init__(
        self,
        config: RCNFConfig | None = None,
        *,
        device: str = "cpu",
        jit: bool = True,
        backend: str | None = None,
        **config_kw: Any,
    ) -> None:
        super().__init__()
        config = config or RCNFConfig()
        self.config = config.replace(**config_kw) if config_kw else config
        self.device = torch.device(device)
        backend = backend or ("auto" if jit else "eager")
        if backend not in BACKENDS:
            raise ValueError(f"backend={backend!r}; expected one of {BACKENDS}")
        self.backend = backend
        self.model: RCNF | None = None
        self.vocab: TaskVocabulary | None = None
        self.norm: StateNorm | None = None
        self.history: list[dict[str, Any]] = []
        self._scorer: torch.nn.Module | None = None
        self._backend: str | None = None

    # -- building -----------------------------------------------------------------------------
    def build(self, vocab: TaskVocabulary, norm: StateNorm, seed: int = 0) -> RCNFDetector:
        """Create a fresh (untrained) flow for ``vocab`` and ``norm``; weights depend only on ``seed``."""
        if vocab.dim != self.config.window:
            raise ValueError(f"task embeddings have dim {vocab.dim}; the window is T={self.config.window}")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.model = RCNF(self.config).to(self.device)
        self.vocab, self.norm = vocab, norm
        self.invalidate()
        return self

    def invalidate(self) -> None:
        """Drop the small-batch scorer (call after changing the weights in place)."""
        self._scorer, self._backend = None, None

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_scorer"] = None  # native, an ONNX Runtime session or a traced module: rebuilt on first use
        state["_backend"] = None  # resolved again where it is unpickled
        return state

    def _require(self) -> tuple[RCNF, TaskVocabulary, StateNorm]:
        if self.model is None or self.vocab is None or self.norm is None:
            raise RuntimeError("RCNFDetector is not fitted: call fit(train) or rcnf_gym.detectors.load(path)")
        return self.model, self.vocab, self.norm

    def with_backend(self, backend: str) -> RCNFDetector:
        """A copy of this fitted detector (weights, vocabulary, thresholds) that scores through
        ``backend`` (one of :data:`BACKENDS`), e.g. to compare paths on the same windows.

        >>> import numpy as np
        >>> from rcnf_gym.data.windows import ArrayWindowDataset
        >>> rng = np.random.default_rng(0)
        >>> ds = ArrayWindowDataset(rng.normal(size=(8, 4, 3, 2)), rng.normal(size=(8, 4, 16)), ["a"] * 8)
        >>> det = RCNFDetector(window=4, num_points=3, flow_steps=1, hidden=8).fit(ds, epochs=1, progress=False)
        >>> eager = det.with_backend("eager")
        >>> batch = ds.get_batch([0, 1])
        >>> eager.active_backend, bool(np.allclose(eager.score(batch), det.score(batch), rtol=1e-4))
        ('eager', True)
        """
        other = type(self)(self.config, device=str(self.device), backend=backend)
        other.restore(self.full_checkpoint())
        return other

    def to(self, device: str | torch.device) -> RCNFDetector:
        """Move the flow to ``device`` (``"cpu"`` or ``"cuda"``)."""
        self.device = torch.device(device)
        if self.model is not None:
            self.model.to(self.device)
        self.invalidate()
        return self

    # -- Detector interface -------------------------------------------------------------------
    def fit(self, train: WindowDataset, val: WindowDataset | None = None, **kw: Any) -> RCNFDetector:
        """Maximum-likelihood training; keywords go to :class:`~rcnf_gym.detectors.rcnf.train.TrainConfig`
        (``epochs``, ``batch_size``, ``lr``, ``seed``, ``device`` ...) plus ``out_dir`` and ``resume``."""
        from rcnf_gym.detectors.rcnf.train import fit_rcnf

        fit_rcnf(self, train, val, **kw)
        return self

    def inputs(self, batch: Mapping[str, Any]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The flow's input tensors for ``batch`` (checked: shapes, finiteness, known tasks)."""
        model, vocab, norm = self._require()
        return prepare(batch, self.config, vocab, norm, self.device)

    def score(self, batch: Mapping[str, Any]) -> np.ndarray:
        """Negative log-likelihood per number of each window, float64 ``(B,)``; higher = more anomalous."""
        x, s, tau = self.inputs(batch)
        with torch.inference_mode():
            nll = self.scorer(len(x))(x, s, tau)
        return nll.to("cpu", torch.float64).numpy()

    def scorer(self, batch_size: int = 1) -> Any:
        """What maps ``(x, s, tau)`` to scores for a batch of ``batch_size`` windows (built once):
        the inference form as C++, through ONNX Runtime or TorchScript (see ``backend``); without
        the C++ form, large batches on a CPU (see ``EAGER_BATCH``) are scored by the eager flow."""
        model, _, _ = self._require()
        if model.training:  # (model.eval() walks every submodule: ~1 ms, so only when needed)
            model.eval()
        if self._backend is None:  # resolved once per scorer (invalidate() drops both)
            self._backend = self.active_backend
        if batch_size >= EAGER_BATCH and self.device.type == "cpu" and self._backend != "native":
            return NegLogLikelihood(model)
        if self._scorer is None:
            self._scorer = self._build_scorer(model, self._backend)
        return self._scorer

    @property
    def active_backend(self) -> str:
        """The backend ``auto`` resolves to here: on a CPU ``native`` where it is built (and the flow
        is float32), else ``onnxruntime`` where installed, else ``torchscript``; a chosen backend as
        it is (``native`` and ``onnxruntime`` only on a CPU)."""
        if self.backend != "auto":
            return self.backend
        if self.device.type != "cpu":
            return "torchscript"
        from rcnf_gym.detectors.rcnf.native import native_available

        float32 = self.model is None or next(self.model.parameters()).dtype == torch.float32
        if float32 and native_available():
            return "native"
        return "onnxruntime" if onnxruntime_available() else "torchscript"

    def _build_scorer(self, model: RCNF, backend: str) -> Any:
        from rcnf_gym.detectors.rcnf.inference import fold

        if backend == "eager":
            return NegLogLikelihood(model)
        if backend in ("native", "onnxruntime") and self.device.type != "cpu":
            raise ValueError(f"backend={backend!r} scores on the CPU; this detector is on {self.device}")
        folded = fold(model)
        if backend == "native":
            from rcnf_gym.detectors.rcnf.native import NativeScorer

            return NativeScorer(folded)
        if backend == "onnxruntime":
            from rcnf_gym.detectors.rcnf.session import SessionScorer

            return SessionScorer(folded, self._example())
        return self._trace(folded) or folded

    def _example(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        cfg = self.config
        g = torch.Generator().manual_seed(0)
        example = (
            torch.rand(1, cfg.window, cfg.num_points, 2, generator=g).mul(2).sub(1),
            torch.randn(1, cfg.window, cfg.state_dim, generator=g),
            torch.randn(1, cfg.window, generator=g),
        )
        return tuple(t.to(self.device) for t in example)  # type: ignore[return-value]

    def _trace(self, module: torch.nn.Module) -> torch.nn.Module | None:
        example = self._example()
        try:
            with warnings.catch_warnings(), torch.no_grad():
                warnings.simplefilter("ignore")  # torch.jit is deprecated but still the fastest CPU path
                traced = torch.jit.trace(module.eval(), example, check_trace=False)
                if self.device.type == "cpu":  # freeze + CPU op fusions: another ~10% at batch 1
                    traced = torch.jit.optimize_for_inference(traced)
                else:
                    traced = torch.jit.freeze(traced)
                traced(*example)
            return traced
        except Exception as e:  # a torch without TorchScript: score eagerly
            warnings.warn(f"could not trace the RC-NF flow ({e}); scoring with eager PyTorch", stacklevel=3)
            return None

    @property
    def window(self) -> int:
        """T, the frames of each window (the config's ``window``)."""
        return self.config.window

    def resolve_task(self, task: str) -> str:
        _, vocab, _ = self._require()
        return vocab.resolve(task)

    @property
    def tasks(self) -> list[str]:
        """Task keys this detector knows."""
        return list(self._require()[1].keys)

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
    def from_checkpoint(cls, ckpt: Mapping[str, Any], device: str = "cpu") -> RCNFDetector:
        det = cls(RCNFConfig.from_dict(dict(ckpt["config"])), device=device)
        det.restore(ckpt)
        return det

    def restore(self, ckpt: Mapping[str, Any]) -> None:
        """Load weights, vocabulary, normalisation, thresholds and history from a checkpoint dict."""
        config = RCNFConfig.from_dict(dict(ckpt["config"]))
        if config != self.config:
            raise ValueError(f"checkpoint config {config} differs from this detector's {self.config}")
        self.build(TaskVocabulary.from_dict(ckpt["vocabulary"]), StateNorm.from_dict(ckpt["normalization"]))
        assert self.model is not None
        self.model.load_state_dict(ckpt["state_dict"])
        self.model.eval()
        self.history = list(ckpt.get("history") or [])
        self._restore_common(ckpt)

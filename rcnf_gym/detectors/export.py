"""Export a trained detector to one ONNX file that ONNX Runtime (or another ONNX runtime) can score.

The file is self-contained: its graph maps the raw window, ``points (B, T, N, 2)`` and
``robot_state (B, T, 16)`` as float32 and the task's index ``task (B,)`` as int64, to ``score (B,)``,
with normalisation and task embeddings inside; its metadata (key :data:`METADATA_KEY`, JSON) holds
what a monitor needs besides: the kind, the window, the task vocabulary (keys and prompts, in the
order of ``task``), thresholds and calibration. :func:`rcnf_gym.detectors.load` reads it back as an
:class:`~rcnf_gym.detectors.onnx.ONNXDetector`.

RC-NF (every Table 2 ablation) is exported in its inference form
(:mod:`~rcnf_gym.detectors.rcnf.inference`), FailDetect as its network. By default the graph uses
two of ONNX Runtime's fused operators (:mod:`~rcnf_gym.detectors.fused_ops`); ``portable=True``
keeps to standard ONNX operators (opset :data:`OPSET`), for TensorRT and other runtimes. The
feature baselines (Mahalanobis, kNN, context) are a few NumPy operations and gain nothing from it.

>>> from rcnf_gym.detectors.faildetect.detector import FailDetectDetector
>>> exportable(FailDetectDetector()), exportable(object())
(True, False)
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import os
import warnings
from pathlib import Path
from typing import Any

import torch
from torch import nn

from rcnf_gym.detectors.base import Detector, atomic_write
from rcnf_gym.detectors.onnx_detector import EXPORT_FORMAT_VERSION, MAX_OPSET, METADATA_KEY, jsonable

OPSET = MAX_OPSET
"""The standard ONNX opset the graphs are written in (20: ``Gelu`` is one operator)."""

INPUT_NAMES = ("points", "robot_state", "task")
OUTPUT_NAME = "score"
EXPORTABLE_KINDS = ("rcnf", "faildetect")


def exportable(detector: Any) -> bool:
    """Whether ``detector`` can be exported (an RC-NF or FailDetect detector)."""
    return getattr(detector, "kind", None) in EXPORTABLE_KINDS


class RCNFGraph(nn.Module):
    """``(points, robot_state, task) -> score`` of an RC-NF detector: state normalisation, the task's
    sphere embedding and the folded flow."""

    def __init__(self, detector: Any) -> None:
        super().__init__()
        from rcnf_gym.detectors.rcnf.inference import fold

        model, vocab, norm = detector._require()
        self.flow = fold(model)
        self.register_buffer("state_mean", torch.as_tensor(norm.mean, dtype=torch.float32))
        self.register_buffer("state_std", torch.as_tensor(norm.std, dtype=torch.float32))
        self.register_buffer("embeddings", torch.as_tensor(vocab.embeddings, dtype=torch.float32))

    def forward(self, points: torch.Tensor, robot_state: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        s = (robot_state - self.state_mean) / self.state_std
        return self.flow(points, s, self.embeddings[task])


class FailDetectGraph(nn.Module):
    """``(points, robot_state, task) -> score`` of a FailDetect detector: the entangled, standardised,
    zero-padded window (:func:`~rcnf_gym.detectors.faildetect.model.entangle`) and the U-Net."""

    def __init__(self, detector: Any) -> None:
        super().__init__()
        model, _, norm = detector._require()
        cfg = detector.config
        self.model = copy.deepcopy(model).eval()
        self.register_buffer("mean", torch.as_tensor(norm.mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(norm.std, dtype=torch.float32))
        self.window, self.features = cfg.window, 2 * cfg.num_points
        self.pad = cfg.padded_window - cfg.window

    def forward(self, points: torch.Tensor, robot_state: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        x = torch.cat([points.reshape(-1, self.window, self.features), robot_state], dim=-1)
        x = (x - self.mean) / self.std
        if self.pad:
            x = nn.functional.pad(x, (0, 0, 0, self.pad))
        return self.model(x, task)


def export_module(detector: Detector) -> nn.Module:
    """The ``(points, robot_state, task) -> score`` module of ``detector`` (in eval mode, on the CPU)."""
    kind = getattr(detector, "kind", None)
    if kind == "rcnf":
        module: nn.Module = RCNFGraph(detector)
    elif kind == "faildetect":
        module = FailDetectGraph(detector)
    else:
        raise TypeError(
            f"a {kind!r} detector has no ONNX export; exportable kinds: {list(EXPORTABLE_KINDS)} "
            "(the feature baselines are a few NumPy operations and run as fast as they are)"
        )
    return module.cpu().eval().requires_grad_(False)


def example_inputs(window: int, num_points: int, state_dim: int, batch: int = 1) -> tuple[torch.Tensor, ...]:
    """Inputs of the exported graph's shapes, to trace it with."""
    g = torch.Generator().manual_seed(0)
    return (
        torch.rand(batch, window, num_points, 2, generator=g).mul(2).sub(1),
        torch.randn(batch, window, state_dim, generator=g),
        torch.zeros(batch, dtype=torch.long),
    )


def onnx_bytes(
    module: nn.Module,
    inputs: tuple[torch.Tensor, ...],
    input_names: tuple[str, ...],
    output_name: str,
    portable: bool = False,
) -> bytes:
    """``module`` as a serialised ONNX model with a dynamic batch axis (opset :data:`OPSET`; with
    ONNX Runtime's fused operators unless ``portable``)."""
    from rcnf_gym.detectors.fused_ops import onnxruntime_ops
    from rcnf_gym.detectors.rcnf.point_pool import plain_autograd

    buffer = io.BytesIO()
    dynamic = {name: {0: "batch"} for name in (*input_names, output_name)}
    contrib = onnxruntime_ops() if not portable else contextlib.nullcontext()
    with warnings.catch_warnings(), torch.no_grad(), plain_autograd(), contrib:
        warnings.simplefilter("ignore")  # the TorchScript-based exporter's deprecation and RNN notes
        torch.onnx.export(
            module,
            inputs,
            buffer,
            input_names=list(input_names),
            output_names=[output_name],
            dynamic_axes=dynamic,
            opset_version=OPSET,
            dynamo=False,
        )
    return buffer.getvalue()


def header(detector: Detector, portable: bool, inputs: list[str]) -> dict[str, Any]:
    """The metadata an export carries besides its graph (see the module docs); ``portable``: the
    graph has standard ONNX operators only; ``inputs``: the graph's inputs (an RC-NF without task
    embedding takes no ``task``)."""
    from rcnf_gym import __version__

    _, vocab, _ = detector._require()  # type: ignore[attr-defined]
    cfg = detector.config  # type: ignore[attr-defined]
    return jsonable(
        {
            "format_version": EXPORT_FORMAT_VERSION,
            "kind": detector.kind,
            "window": int(cfg.window),
            "num_points": int(cfg.num_points),
            "state_dim": int(getattr(cfg, "state_dim", 16)),
            "inputs": list(inputs),
            "output": OUTPUT_NAME,
            "portable": bool(portable),
            "config": cfg.to_dict(),
            "vocabulary": vocab.to_dict(),
            "thresholds": {str(k): float(v) for k, v in detector.thresholds.items()},
            "calibration": dict(detector.calibration),
            "package_version": __version__,
        }
    )


def with_metadata(model: Any, meta: dict[str, Any]) -> bytes:
    """The ONNX ``model`` (a ``ModelProto``) serialised with ``meta`` as its :data:`METADATA_KEY`
    metadata entry (replacing one)."""
    kept = [p for p in model.metadata_props if p.key != METADATA_KEY]
    del model.metadata_props[:]
    model.metadata_props.extend(kept)
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(meta)
    model.producer_name = "rcnf-gym"
    return model.SerializeToString()


def _fused(model: Any) -> bool:
    from rcnf_gym.detectors.fused_ops import CONTRIB_DOMAIN

    return any(node.domain == CONTRIB_DOMAIN for node in model.graph.node)


def uses_fused_ops(model_bytes: bytes) -> bool:
    """Whether a serialised ONNX model has ONNX Runtime's own operators (not portable)."""
    import onnx

    return _fused(onnx.load_from_string(model_bytes))


def export_bytes(detector: Detector, portable: bool = False) -> bytes:
    """The ONNX file of ``detector`` (what :func:`export_onnx` writes), in memory."""
    import onnx

    module = export_module(detector)
    cfg = detector.config  # type: ignore[attr-defined]
    inputs = example_inputs(cfg.window, cfg.num_points, getattr(cfg, "state_dim", 16))
    model = onnx.load_from_string(onnx_bytes(module, inputs, INPUT_NAMES, OUTPUT_NAME, portable=portable))
    names = [i.name for i in model.graph.input]
    return with_metadata(model, header(detector, portable=not _fused(model), inputs=names))


def export_onnx(detector: Detector, path: str | os.PathLike, portable: bool = False) -> Path:
    """Write ``detector`` to the ONNX file ``path`` (atomically); :func:`rcnf_gym.detectors.load`
    reads it back. ``portable``: standard ONNX operators only (see the module docs)."""
    data = export_bytes(detector, portable=portable)
    return atomic_write(path, lambda f: f.write(data))

"""RC-NF's inference form run by ONNX Runtime inside ``RCNFDetector.score`` (small batches).

:class:`SessionScorer` exports a folded flow (:mod:`~rcnf_gym.detectors.rcnf.inference`) to an
in-memory ONNX graph with ONNX Runtime's fused operators and scores ``(x, s, tau)`` tensors with it,
so that ``RCNFDetector`` can use it where it used a traced module. Building it takes about as long
as tracing, once per detector.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from rcnf_gym.detectors.export import onnx_bytes
from rcnf_gym.detectors.onnx_detector import ort_session

NAMES = ("x", "s", "tau")


class SessionScorer:
    """``(x, s, tau) -> nll`` tensors through an ONNX Runtime session of ``module`` (one thread)."""

    def __init__(self, module: nn.Module, example: tuple[torch.Tensor, ...]) -> None:
        self.session = ort_session(onnx_bytes(module, example, NAMES, "nll"))
        self.inputs = [i.name for i in self.session.get_inputs()]  # an unused input is dropped

    def __call__(self, x: torch.Tensor, s: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        feed = dict(zip(NAMES, (x, s, tau), strict=True))
        arrays = {name: np.ascontiguousarray(feed[name].detach().cpu().numpy()) for name in self.inputs}
        return torch.from_numpy(self.session.run(None, arrays)[0])

"""The C++ form of the folded flow scores what the training form scores (every ablation, within a
relative 1e-5), the same window alike in any batch, and refuses what it does not take by name."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from rcnf_gym.detectors.rcnf import native
from rcnf_gym.detectors.rcnf.config import ABLATIONS, RCNFConfig
from rcnf_gym.detectors.rcnf.flow import RCNF
from rcnf_gym.detectors.rcnf.inference import fold

needs_compiler = pytest.mark.skipif(
    shutil.which("c++") is None, reason="no C++ compiler on this machine: nothing to build"
)


def _flow(dense_gru: bool = False, **kw) -> RCNF:
    """A flow far from its identity start (the head starts near zero), in eval mode; its GRUs
    block-diagonal by stream as training keeps them, or ``dense_gru``."""
    torch.manual_seed(0)
    flow = RCNF(RCNFConfig(**{"flow_steps": 3, **kw}))
    with torch.no_grad():
        for p in flow.parameters():
            p.add_(0.05 * torch.randn_like(p))
        for step in flow.steps:
            gru = step.coupling.net.gru
            if hasattr(gru, "mask") and not dense_gru:
                for w in (gru.gru.weight_ih_l0, gru.gru.weight_hh_l0):
                    w.mul_(gru.mask)
    return flow.eval()


def _windows(cfg: RCNFConfig, n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    x = torch.rand(n, cfg.window, cfg.num_points, 2, generator=g) * 2 - 1
    return x, torch.randn(n, cfg.window, cfg.state_dim, generator=g), torch.randn(n, cfg.window, generator=g)


@needs_compiler
def test_the_native_flow_is_built_here():
    assert native.native_available()


@needs_compiler
@pytest.mark.parametrize(
    "kw",
    [{**ABLATIONS[name]} for name in ABLATIONS]
    + [{"hidden": 64, "heads": 4}, {"encoder_layers": 2}, {"dense_gru": True}]
    + [{"hidden": 12, "heads": 3, "num_points": 5, "shape_branch": False}],
    ids=[*ABLATIONS, "width-64", "two-encoder-layers", "dense-gru", "odd-sizes"],
)
def test_native_scores_equal_the_training_form(kw):
    flow = _flow(**kw)
    dims, _ = native.pack(fold(flow))
    assert dims[-1] == (flow.steps[0].coupling.net.n_streams == 1 or not kw.get("dense_gru", False))
    x, s, tau = _windows(flow.cfg, 6)
    with torch.no_grad():
        reference = flow.nll(x, s, tau).double()
    scores = native.NativeScorer(fold(flow))(x, s, tau).double()
    assert scores.shape == (6,) and scores.dtype == torch.float64
    torch.testing.assert_close(scores, reference, rtol=1e-5, atol=0)


@needs_compiler
def test_a_window_scores_alike_in_any_batch_bit_for_bit():
    flow = _flow()
    scorer = native.NativeScorer(fold(flow))
    x, s, tau = _windows(flow.cfg, 9)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)  # the batch's windows split over two threads
        together = scorer(x, s, tau)
    finally:
        torch.set_num_threads(before)
    for i in range(9):
        assert scorer(x[i : i + 1], s[i : i + 1], tau[i : i + 1]).item() == together[i].item()


@needs_compiler
@pytest.mark.parametrize(
    ("which", "bad", "match"),
    [
        (0, torch.zeros(2, 12, 64, 3), r"x must be \(B, 12, 64, 2\)"),
        (1, torch.zeros(2, 12, 15), r"s must be \(2, 12, 16\)"),
        (2, torch.zeros(2, 11), r"tau must be \(2, 12\)"),
        (0, torch.zeros(2, 12, 64, 2, dtype=torch.float64), "x must be a float32 CPU tensor"),
    ],
)
def test_the_native_flow_names_what_it_does_not_take(which, bad, match):
    scorer = native.NativeScorer(fold(_flow(flow_steps=1)))
    inputs = list(_windows(RCNFConfig(), 2))  # T = 12, N = 64
    inputs[which] = bad
    with pytest.raises(RuntimeError, match=match):
        scorer(*inputs)


@needs_compiler
def test_parameters_that_do_not_fit_the_dims_are_refused():
    dims, params = native.pack(fold(_flow(flow_steps=1)))
    kernel = native.load_kernel()
    with pytest.raises(ValueError, match="parameters, but these dims use"):
        kernel.FoldedFlow(dims, torch.cat([params, torch.zeros(3)]))
    with pytest.raises(ValueError, match="fewer than these dims need"):
        kernel.FoldedFlow(dims, params[:-1])


def test_without_the_built_code_auto_falls_back_and_native_is_refused(monkeypatch):
    from rcnf_gym.detectors.rcnf import pool_kernel
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector

    monkeypatch.setattr(pool_kernel, "_loaded", None)  # as before the first load
    monkeypatch.setenv("RCNF_POOL_KERNEL", "0")
    assert not native.native_available()
    assert RCNFDetector().active_backend in ("onnxruntime", "torchscript")
    with pytest.raises(RuntimeError, match="native RC-NF scorer is not built here"):
        native.NativeScorer(fold(_flow(flow_steps=1)))


@needs_compiler
def test_a_detector_scores_every_batch_size_natively(tiny_detector, tiny_data):
    from rcnf_gym.detectors.rcnf.detector import EAGER_BATCH

    assert tiny_detector.active_backend == "native"
    assert isinstance(tiny_detector.scorer(1), native.NativeScorer)
    assert tiny_detector.scorer(EAGER_BATCH + 5) is tiny_detector.scorer(1)
    batch = tiny_data.get_batch(np.arange(8))
    with torch.no_grad():
        x, s, tau = tiny_detector.inputs(batch)
        reference = tiny_detector.model.nll(x, s, tau).double().numpy()
    np.testing.assert_allclose(tiny_detector.score(batch), reference, rtol=1e-5, atol=0)

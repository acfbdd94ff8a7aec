"""RC-NF's inference form (``fold``): the training form's scores for every ablation, exactly in float64
and to the training form's own float32 rounding, traced or not, and independent of later training."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rcnf_gym.detectors.rcnf.config import ABLATIONS, RCNFConfig
from rcnf_gym.detectors.rcnf.flow import RCNF
from rcnf_gym.detectors.rcnf.inference import fold

SIZES = dict(window=6, num_points=8, flow_steps=3, hidden=16, heads=2)


def _inputs(data, n: int = 40, dtype=torch.float32):
    batch = data.get_batch(np.arange(n))
    x = torch.as_tensor(batch["points"], dtype=dtype)
    s = torch.as_tensor(batch["robot_state"], dtype=dtype)
    s = (s - s.mean(dim=(0, 1))) / (s.std(dim=(0, 1)) + 1e-3)
    tau = torch.randn(1, x.shape[1], generator=torch.Generator().manual_seed(0), dtype=dtype).expand(n, -1)
    return x, s, tau


def _trained_flow(cfg: RCNFConfig, inputs) -> RCNF:
    """A flow with data-initialised ActNorms and a few Adam steps: no parameter at its initial value."""
    torch.manual_seed(0)
    flow = RCNF(cfg)
    opt = torch.optim.Adam(flow.parameters(), lr=1e-2)
    for _ in range(5):
        loss = flow.train().nll(*inputs).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return flow.eval()


@pytest.mark.parametrize("ablation", list(ABLATIONS))
def test_folding_is_exact_in_float64_and_within_float32_rounding_in_float32(ablation, tiny_data):
    cfg = RCNFConfig.ablation(ablation, **SIZES)
    inputs = _inputs(tiny_data)
    flow = _trained_flow(cfg, inputs)
    with torch.no_grad():
        reference = flow.double().nll(*(t.double() for t in inputs))
        folded64 = fold(flow)(*(t.double() for t in inputs))
        flow.float()
        training32 = flow.nll(*inputs).double()
        folded32 = fold(flow)(*inputs).double()
    # the fold changes nothing but the order of the arithmetic
    np.testing.assert_allclose(folded64.numpy(), reference.numpy(), rtol=1e-10, atol=0)
    # in float32 it rounds no worse than the training form itself (and agrees with it to 1e-5)
    training_error = (training32 - reference).abs().max().item()
    folded_error = (folded32 - reference).abs().max().item()
    assert folded_error <= 2 * training_error + 1e-6 * reference.abs().max().item()
    np.testing.assert_allclose(folded32.numpy(), training32.numpy(), rtol=1e-5, atol=1e-5)


@pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
def test_the_folded_flow_traces_and_keeps_its_weights_when_the_flow_trains_on(tiny_data):
    cfg = RCNFConfig(**SIZES)
    inputs = _inputs(tiny_data)
    flow = _trained_flow(cfg, inputs)
    folded = fold(flow)
    with torch.no_grad():
        before = folded(*inputs)
        traced = torch.jit.trace(folded, inputs, check_trace=False)
        np.testing.assert_allclose(traced(*inputs).numpy(), before.numpy(), rtol=1e-6)
        np.testing.assert_allclose(traced(*(t[:1] for t in inputs)).numpy(), before[:1].numpy(), rtol=1e-5)
        for p in flow.parameters():
            p.add_(0.1)
        assert torch.equal(folded(*inputs), before)  # a copy: refold to see new weights
        assert not torch.allclose(fold(flow)(*inputs), before)


def test_a_flow_without_state_or_task_conditioning_folds_for_any_batch(tiny_data):
    cfg = RCNFConfig(**SIZES, robot_state=False, task_embedding=False)
    inputs = _inputs(tiny_data, n=5)
    flow = _trained_flow(cfg, inputs)
    with torch.no_grad():
        np.testing.assert_allclose(
            fold(flow)(*inputs).numpy(), flow.nll(*inputs).numpy(), rtol=1e-5, atol=1e-5
        )

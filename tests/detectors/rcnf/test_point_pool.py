"""The chunked per-point layer computes the plain expression's value and gradients."""

from __future__ import annotations

import pytest
import torch

from rcnf_gym.detectors.rcnf import point_pool
from rcnf_gym.detectors.rcnf.config import RCNFConfig
from rcnf_gym.detectors.rcnf.flow import RCNF
from rcnf_gym.detectors.rcnf.point_pool import plain_autograd, pooled_relu_linear


@pytest.fixture
def small_chunks(monkeypatch):
    """Chunks of a few frames, so that every test crosses chunk borders (and has a ragged last one)."""
    monkeypatch.setattr(point_pool, "CHUNK_ELEMENTS", 3 * 7 * 5)


@pytest.mark.parametrize("with_frame", [False, True])
def test_gradients_pass_gradcheck_across_chunks(small_chunks, with_frame):
    torch.manual_seed(0)
    x = torch.randn(2, 11, 7, 2, dtype=torch.float64, requires_grad=True)
    w = torch.randn(5, 2, dtype=torch.float64, requires_grad=True)
    b = torch.randn(5, dtype=torch.float64, requires_grad=True)
    f = torch.randn(2, 11, 5, dtype=torch.float64, requires_grad=True) if with_frame else None
    inputs = (x, w, b, f) if with_frame else (x, w, b)
    assert torch.autograd.gradcheck(lambda *a: pooled_relu_linear(*a), inputs)


@pytest.mark.parametrize("with_frame", [False, True])
def test_value_and_gradients_equal_the_plain_expression(small_chunks, with_frame):
    torch.manual_seed(1)
    x = torch.randn(3, 4, 7, 2, requires_grad=True)
    w = torch.randn(6, 2, requires_grad=True)
    b = torch.randn(6, requires_grad=True)
    f = torch.randn(3, 4, 6, requires_grad=True) if with_frame else None
    leaves = [t for t in (x, w, b, f) if t is not None]
    out = pooled_relu_linear(x, w, b, f)
    grads = torch.autograd.grad(out.square().sum(), leaves)
    with plain_autograd():
        ref = pooled_relu_linear(x, w, b, f)
        ref_grads = torch.autograd.grad(ref.square().sum(), leaves)
    pre = x @ w.T + b + (0 if f is None else f.unsqueeze(-2))
    assert out.shape == (3, 4, 6)
    torch.testing.assert_close(ref, torch.relu(pre).mean(-2))
    torch.testing.assert_close(out, ref)
    for g, r in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r)


def test_only_needed_gradients_flow(small_chunks):
    x = torch.randn(4, 7, 2, requires_grad=True)
    w, b = torch.randn(5, 2, requires_grad=True), torch.randn(5)
    (gw,) = torch.autograd.grad(pooled_relu_linear(x.detach(), w, b).sum(), [w])
    assert gw.shape == w.shape
    (gx,) = torch.autograd.grad(pooled_relu_linear(x, w.detach(), b).sum(), [x])
    assert gx.shape == x.shape


@pytest.mark.parametrize("with_frame", [False, True])
@pytest.mark.parametrize("mode", [torch.no_grad, torch.inference_mode])
def test_without_gradients_the_chunks_give_the_plain_value(small_chunks, with_frame, mode):
    torch.manual_seed(3)
    x, w, b = torch.randn(2, 9, 7, 2), torch.randn(5, 2, requires_grad=True), torch.randn(5)
    f = torch.randn(2, 9, 5) if with_frame else None
    with mode():
        out = pooled_relu_linear(x, w, b, f)
        with plain_autograd():
            ref = pooled_relu_linear(x, w, b, f)
    assert out.grad_fn is None and out.shape == (2, 9, 5)
    torch.testing.assert_close(out, ref)


def test_a_second_derivative_is_refused_not_wrong(small_chunks):
    x = torch.randn(4, 7, 2, requires_grad=True)
    w, b = torch.randn(5, 2, requires_grad=True), torch.randn(5, requires_grad=True)
    (gx,) = torch.autograd.grad(pooled_relu_linear(x, w, b).square().sum(), [x], create_graph=True)
    with pytest.raises(RuntimeError, match="once_differentiable"):
        gx.sum().backward()


def test_a_training_step_of_the_flow_is_unchanged(small_chunks):
    """The whole RC-NF's loss gradient is the same with the chunked layer as with plain autograd."""
    torch.manual_seed(2)
    cfg = RCNFConfig(window=4, num_points=7, flow_steps=2, hidden=8, heads=2)
    flow = RCNF(cfg).train()
    x, s, tau = torch.randn(6, 4, 7, 2), torch.randn(6, 4, 16), torch.randn(6, 4)
    flow.nll(x, s, tau)  # data-dependent ActNorm initialisation, once
    params = list(flow.parameters())
    grads = torch.autograd.grad(flow.nll(x, s, tau).mean(), params)
    with plain_autograd():
        ref = torch.autograd.grad(flow.nll(x, s, tau).mean(), params)
    for g, r in zip(grads, ref, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-6)

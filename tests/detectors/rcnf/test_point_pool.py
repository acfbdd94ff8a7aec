"""Both ways of the per-point layer (the C++ kernel and the Python chunks) compute the plain
expression's value and gradients."""

from __future__ import annotations

import pytest
import torch

from rcnf_gym.detectors.rcnf import point_pool
from rcnf_gym.detectors.rcnf.config import RCNFConfig
from rcnf_gym.detectors.rcnf.flow import RCNF
from rcnf_gym.detectors.rcnf.point_pool import plain_autograd, pooled_relu_linear, pooling
from rcnf_gym.detectors.rcnf.pool_kernel import kernel_fits

H = 16  # a width the kernel takes (a multiple of two vectors, float32 and float64)


@pytest.fixture(params=["kernel", "chunks"])
def way(request, monkeypatch):
    """Each test runs with the kernel, then with chunks of a few frames (so that it crosses chunk
    borders and has a ragged last one)."""
    monkeypatch.setattr(point_pool, "CHUNK_ELEMENTS", 3 * 7 * H)
    with pooling(request.param):
        yield request.param


def _ran(way: str, out: torch.Tensor) -> None:
    """The output came from the way under test (the kernel did take the inputs)."""
    fn = out.grad_fn
    if type(fn).__name__ == "ViewBackward0":  # the layer's output, reshaped to the input's lead
        fn = fn.next_functions[0][0]
    name = type(fn).__name__
    assert ("Kernel" in name) == (way == "kernel"), name


@pytest.mark.parametrize("with_frame", [False, True])
def test_gradients_pass_gradcheck_across_chunks(way, with_frame):
    torch.manual_seed(0)
    x = torch.randn(2, 11, 7, 2, dtype=torch.float64, requires_grad=True)
    w = torch.randn(H, 2, dtype=torch.float64, requires_grad=True)
    b = torch.randn(H, dtype=torch.float64, requires_grad=True)
    f = torch.randn(2, 11, H, dtype=torch.float64, requires_grad=True) if with_frame else None
    inputs = (x, w, b, f) if with_frame else (x, w, b)
    _ran(way, pooled_relu_linear(*inputs))
    assert torch.autograd.gradcheck(lambda *a: pooled_relu_linear(*a), inputs)


@pytest.mark.parametrize("with_frame", [False, True])
def test_value_and_gradients_equal_the_plain_expression(way, with_frame):
    torch.manual_seed(1)
    x = torch.randn(3, 4, 7, 2, requires_grad=True)
    w = torch.randn(H, 2, requires_grad=True)
    b = torch.randn(H, requires_grad=True)
    f = torch.randn(3, 4, H, requires_grad=True) if with_frame else None
    leaves = [t for t in (x, w, b, f) if t is not None]
    out = pooled_relu_linear(x, w, b, f)
    _ran(way, out)
    grads = torch.autograd.grad(out.square().sum(), leaves)
    with plain_autograd():
        ref = pooled_relu_linear(x, w, b, f)
        ref_grads = torch.autograd.grad(ref.square().sum(), leaves)
    pre = x @ w.T + b + (0 if f is None else f.unsqueeze(-2))
    assert out.shape == (3, 4, H)
    torch.testing.assert_close(ref, torch.relu(pre).mean(-2))
    torch.testing.assert_close(out, ref)
    for g, r in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r)


def test_only_needed_gradients_flow(way):
    x = torch.randn(4, 7, 2, requires_grad=True)
    w, b = torch.randn(H, 2, requires_grad=True), torch.randn(H)
    (gw,) = torch.autograd.grad(pooled_relu_linear(x.detach(), w, b).sum(), [w])
    assert gw.shape == w.shape
    (gx,) = torch.autograd.grad(pooled_relu_linear(x, w.detach(), b).sum(), [x])
    assert gx.shape == x.shape


@pytest.mark.parametrize("with_frame", [False, True])
@pytest.mark.parametrize("mode", [torch.no_grad, torch.inference_mode])
def test_without_gradients_the_chunks_give_the_plain_value(way, with_frame, mode):
    torch.manual_seed(3)
    x, w, b = torch.randn(2, 9, 7, 2), torch.randn(H, 2, requires_grad=True), torch.randn(H)
    f = torch.randn(2, 9, H) if with_frame else None
    with mode():
        out = pooled_relu_linear(x, w, b, f)
        with plain_autograd():
            ref = pooled_relu_linear(x, w, b, f)
    assert out.grad_fn is None and out.shape == (2, 9, H)
    torch.testing.assert_close(out, ref)


def test_a_second_derivative_is_refused_not_wrong(way):
    x = torch.randn(4, 7, 2, requires_grad=True)
    w, b = torch.randn(H, 2, requires_grad=True), torch.randn(H, requires_grad=True)
    (gx,) = torch.autograd.grad(pooled_relu_linear(x, w, b).square().sum(), [x], create_graph=True)
    with pytest.raises(RuntimeError, match="once_differentiable"):
        gx.sum().backward()


def test_a_training_step_of_the_flow_is_unchanged(way):
    """The whole RC-NF's loss gradient is the same with the kernel or the chunks as with plain autograd."""
    torch.manual_seed(2)
    cfg = RCNFConfig(window=4, num_points=7, flow_steps=2, hidden=H, heads=2)
    flow = RCNF(cfg).train()
    x, s, tau = torch.randn(6, 4, 7, 2), torch.randn(6, 4, 16), torch.randn(6, 4)
    flow.nll(x, s, tau)  # data-dependent ActNorm initialisation, once
    params = list(flow.parameters())
    grads = torch.autograd.grad(flow.nll(x, s, tau).mean(), params)
    with plain_autograd():
        ref = torch.autograd.grad(flow.nll(x, s, tau).mean(), params)
    for g, r in zip(grads, ref, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-6)


def test_inputs_the_kernel_does_not_take_run_as_chunks():
    """A width it does not block evenly, or 3-D points: the chunks, with the plain value."""
    torch.manual_seed(4)
    for d, width in ((2, 5), (3, H)):
        x, w = torch.randn(4, 7, d), torch.randn(width, 2 if d == 2 else 3, requires_grad=True)
        b = torch.randn(width)
        out = pooled_relu_linear(x, w, b)
        assert not kernel_fits(x, w, b, None)
        _ran("chunks", out)
        torch.testing.assert_close(out, torch.relu(x @ w.T + b).mean(-2))


def test_an_unknown_way_is_refused():
    with pytest.raises(ValueError, match="unknown pooling mode 'fast'"):
        with pooling("fast"):
            pass

"""ActNorm and the LU 1x1 convolution, in float64 on small shapes."""

from __future__ import annotations

import pytest
import torch
from torch.autograd.functional import jacobian

from rcnf_gym.detectors.rcnf.layers import ActNorm, InvConv1x1

T, N = 4, 3


def _jacobian_logdet(fn, x: torch.Tensor) -> torch.Tensor:
    """log|det d fn(x_i) / d x_i| for each sample, from autograd."""
    out = []
    for xi in x:
        jac = jacobian(lambda v, xi=xi: fn(v.view(1, *xi.shape))[0].flatten(), xi.flatten())
        out.append(torch.linalg.slogdet(jac)[1])
    return torch.stack(out)


@pytest.fixture
def x():
    torch.manual_seed(0)
    return torch.randn(5, T, N, 2, dtype=torch.float64) * 3 + 1


def test_actnorm_data_init_gives_zero_mean_unit_variance(x):
    layer = ActNorm(T).double().train()
    y, _ = layer(x)
    assert bool(layer.initialized)
    dims = (0, 2, 3)
    torch.testing.assert_close(y.mean(dim=dims), torch.zeros(T, dtype=torch.float64), atol=1e-10, rtol=0)
    torch.testing.assert_close(
        y.var(dim=dims, unbiased=False), torch.ones(T, dtype=torch.float64), atol=1e-5, rtol=0
    )
    # the second batch does not re-initialise
    before = layer.bias.clone()
    layer(x * 2)
    torch.testing.assert_close(layer.bias, before)


def test_actnorm_eval_does_not_initialise(x):
    layer = ActNorm(T).double().eval()
    with torch.no_grad():
        y, logdet = layer(x)
    assert not bool(layer.initialized)
    torch.testing.assert_close(y, x)
    assert logdet.shape == (5,) and float(logdet.abs().max()) == 0.0


@pytest.mark.parametrize("layer_cls", [ActNorm, InvConv1x1])
def test_layer_inverts_and_logdet_matches_jacobian(layer_cls, x):
    torch.manual_seed(1)
    layer = layer_cls(T).double()
    layer.train()
    layer(x)  # ActNorm data init
    with torch.no_grad():
        for p in layer.parameters():  # move away from the initial values (rotation, data init)
            p.add_(0.3 * torch.randn_like(p))
    layer.eval()
    y, logdet = layer(x)
    assert (layer.inverse(y) - x).abs().max() < 1e-6
    torch.testing.assert_close(logdet, _jacobian_logdet(layer, x), atol=1e-8, rtol=1e-8)


def test_invconv_weight_is_lu_factorised_and_starts_as_rotation():
    torch.manual_seed(2)
    conv = InvConv1x1(T).double()
    w = conv.weight()
    torch.testing.assert_close(w @ w.T, torch.eye(T, dtype=torch.float64), atol=1e-6, rtol=0)
    torch.testing.assert_close(torch.linalg.slogdet(w)[1], conv.log_s.sum(), atol=1e-6, rtol=0)
    # L is unit lower-triangular whatever the raw parameter holds
    with torch.no_grad():
        conv.lower.fill_(5.0)
    torch.testing.assert_close(torch.linalg.slogdet(conv.weight())[1], conv.log_s.sum(), atol=1e-8, rtol=0)

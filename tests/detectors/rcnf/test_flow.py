"""The coupling, one Glow step and the whole flow: inversion, log-determinants, gradients, modes."""

from __future__ import annotations

import math

import pytest
import torch
from torch.autograd.functional import jacobian

from rcnf_gym.detectors.rcnf.blocks import MultiStreamGRU
from rcnf_gym.detectors.rcnf.config import ABLATIONS, RCNFConfig
from rcnf_gym.detectors.rcnf.flow import RCNF, FlowStep
from rcnf_gym.detectors.rcnf.rcpqnet import AffineCoupling

SMALL = dict(window=4, num_points=3, flow_steps=2, hidden=8, heads=2)


def _inputs(cfg: RCNFConfig, batch: int = 3, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(batch, cfg.window, cfg.num_points, 2, generator=g, dtype=torch.float64)
    s = torch.randn(batch, cfg.window, cfg.state_dim, generator=g, dtype=torch.float64)
    tau = 5 * torch.nn.functional.normalize(
        torch.randn(batch, cfg.window, generator=g, dtype=torch.float64), dim=1
    )
    return x, s, tau


def _nontrivial(module: torch.nn.Module, x, s, tau) -> torch.nn.Module:
    """Data-initialise ActNorms and make the couplings far from the identity."""
    torch.manual_seed(3)
    module.double().train()
    module(x, s, tau)
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, AffineCoupling):
                m.net.head.weight.normal_(0, 0.3)
                m.net.head.bias.normal_(0, 0.3)
    return module.eval()


def _jacobian_logdet(fn, x):
    """log|det d fn(x_i, i) / d x_i| for each sample ``i`` (``i`` selects that sample's condition)."""
    out = []
    for i, xi in enumerate(x):
        jac = jacobian(lambda v, i=i, xi=xi: fn(v.view(1, *xi.shape), i).flatten(), xi.flatten())
        out.append(torch.linalg.slogdet(jac)[1])
    return torch.stack(out)


@pytest.mark.parametrize("ablation", list(ABLATIONS))
@pytest.mark.parametrize("piece", ["coupling", "step", "flow"])
def test_invertible_and_logdet_matches_jacobian(piece, ablation):
    cfg = RCNFConfig.ablation(ablation, **SMALL)
    x, s, tau = _inputs(cfg)
    torch.manual_seed(0)
    module = {"coupling": AffineCoupling, "step": FlowStep, "flow": RCNF}[piece](cfg)
    if piece == "coupling":
        module.double()
        with torch.no_grad():
            module.net.head.weight.normal_(0, 0.3)
        module.eval()
    else:
        _nontrivial(module, x, s, tau)
    tau_in = tau if cfg.task_embedding else None
    with torch.no_grad():
        y, logdet = module(x, s, tau_in)
        back = module.inverse(y, s, tau_in)
    assert (back - x).abs().max() < 1e-6
    assert (y - x).abs().max() > 1e-2  # not the identity: the test would notice a broken inverse
    expected = _jacobian_logdet(
        lambda v, i: module(v, s[i : i + 1], None if tau_in is None else tau_in[i : i + 1])[0], x
    )
    torch.testing.assert_close(logdet, expected, atol=1e-7, rtol=1e-7)


def test_odd_window_splits_and_inverts():
    cfg = RCNFConfig(**{**SMALL, "window": 5})
    x, s, tau = _inputs(cfg)
    flow = _nontrivial(RCNF(cfg), x, s, tau)
    with torch.no_grad():
        assert (flow.inverse(flow(x, s, tau)[0], s, tau) - x).abs().max() < 1e-6


def test_log_prob_is_change_of_variables_with_task_prior():
    cfg = RCNFConfig(**SMALL)
    x, s, tau = _inputs(cfg)
    flow = _nontrivial(RCNF(cfg), x, s, tau)
    with torch.no_grad():
        z, logdet = flow(x, s, tau)
        mu = tau[:, :, None, None].expand_as(z)
        prior = torch.distributions.Normal(mu, 1.0).log_prob(z).flatten(1).sum(1)
        torch.testing.assert_close(flow.log_prob(x, s, tau), prior + logdet)
        torch.testing.assert_close(flow.nll(x, s, tau), -(prior + logdet) / (cfg.window * cfg.num_points * 2))


def test_without_task_embedding_prior_is_standard_normal_and_tau_is_ignored():
    cfg = RCNFConfig.ablation("no_task_embedding", **SMALL)
    x, s, tau = _inputs(cfg)
    flow = _nontrivial(RCNF(cfg), x, s, tau)
    with torch.no_grad():
        z, logdet = flow(x, s, None)
        prior = -0.5 * z.pow(2).flatten(1).sum(1) - 0.5 * z[0].numel() * math.log(2 * math.pi)
        torch.testing.assert_close(flow.log_prob(x, s, tau), prior + logdet)
        torch.testing.assert_close(flow.log_prob(x, s, tau), flow.log_prob(x, s, -tau))


def test_without_robot_state_the_state_is_ignored():
    cfg = RCNFConfig.ablation("no_robot_state", **SMALL)
    x, s, tau = _inputs(cfg)
    flow = _nontrivial(RCNF(cfg), x, s, tau)
    with torch.no_grad():
        torch.testing.assert_close(flow.log_prob(x, s, tau), flow.log_prob(x, 10 * s + 1, tau))
    full = _nontrivial(RCNF(RCNFConfig(**SMALL)), x, s, tau)
    with torch.no_grad():
        assert (full.log_prob(x, s, tau) - full.log_prob(x, 10 * s + 1, tau)).abs().max() > 1e-3


@pytest.mark.parametrize("ablation", list(ABLATIONS))
def test_every_parameter_gets_a_gradient(ablation):
    cfg = RCNFConfig.ablation(ablation, **SMALL)
    x, s, tau = _inputs(cfg, batch=4)
    torch.manual_seed(0)
    flow = RCNF(cfg).double().train()
    flow.nll(x, s, tau).mean().backward()
    missing = [n for n, p in flow.named_parameters() if p.grad is None or float(p.grad.abs().max()) == 0.0]
    assert not missing, f"parameters without gradient: {missing}"


def test_eval_and_train_agree_after_initialisation():
    cfg = RCNFConfig(**SMALL)
    x, s, tau = _inputs(cfg, batch=6)
    torch.manual_seed(0)
    flow = RCNF(cfg).double().train()
    flow(x, s, tau)  # data init
    x2, s2, tau2 = _inputs(cfg, batch=6, seed=1)
    with torch.no_grad():
        train_out = flow.log_prob(x2, s2, tau2)
        flow.eval()
        eval_out = flow.log_prob(x2, s2, tau2)
    torch.testing.assert_close(train_out, eval_out, atol=0, rtol=0)


def test_sample_inverts_to_the_conditioned_latent():
    cfg = RCNFConfig(**SMALL)
    x, s, tau = _inputs(cfg)
    flow = _nontrivial(RCNF(cfg), x, s, tau)
    torch.manual_seed(4)
    with torch.no_grad():
        samples = flow.sample(s, tau)
        z, _ = flow(samples, s, tau)
    assert samples.shape == x.shape
    # latents of samples sit around mu_task (unit variance): their mean offset is small vs R = 5
    assert (z - tau[:, :, None, None]).mean().abs() < 1.0


def test_multistream_gru_streams_stay_independent():
    torch.manual_seed(0)
    gru = MultiStreamGRU(hidden=4, streams=2).double()
    opt = torch.optim.Adam(gru.parameters(), lr=0.1)
    for _ in range(3):
        opt.zero_grad()
        gru(torch.randn(2, 5, 8, dtype=torch.float64)).pow(2).sum().backward()
        opt.step()
    for w in (gru.gru.weight_ih_l0, gru.gru.weight_hh_l0):
        assert float((w.detach() * (1 - gru.mask)).abs().max()) == 0.0
    x = torch.randn(1, 5, 8, dtype=torch.float64)
    x2 = x.clone()
    x2[..., 4:] += 1.0  # change stream 2 only
    with torch.no_grad():
        torch.testing.assert_close(gru(x)[..., :4], gru(x2)[..., :4])
        assert (gru(x)[..., 4:] - gru(x2)[..., 4:]).abs().max() > 1e-3


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="window must be >= 2"):
        RCNFConfig(window=1)
    with pytest.raises(ValueError, match="divisible by heads"):
        RCNFConfig(hidden=10, heads=4)
    with pytest.raises(ValueError, match="at least one of shape_branch"):
        RCNFConfig(shape_branch=False, positional_branch=False)
    with pytest.raises(ValueError, match="unknown ablation 'nope'"):
        RCNFConfig.ablation("nope")
    with pytest.raises(ValueError, match="newer rcnf-gym"):
        RCNFConfig.from_dict({**RCNFConfig().to_dict(), "future_knob": 1})

"""The policy network: both heads learn a chunk, the flow head samples reproducibly."""

from __future__ import annotations

import pytest
import torch

from rcnf_gym.policies.network import ChunkPolicyNet


def fit(head: str, steps: int = 300) -> tuple[ChunkPolicyNet, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Two tasks whose chunks are different fixed functions of the observation."""
    torch.manual_seed(0)
    net = ChunkPolicyNet(
        obs_dim=6, num_tasks=2, chunk=3, action_dim=7, hidden=64, depth=2, head=head, dropout=0.0
    )
    obs = torch.randn(256, 6)
    task = torch.arange(256) % 2
    sign = (2 * task - 1).float()[:, None, None]
    target = torch.tanh(obs[:, :1, None]).expand(256, 3, 7) * sign * 0.8
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    for _ in range(steps):
        loss = net.loss(obs, task, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net.eval(), obs, task, target


@pytest.mark.parametrize("head", ["regression", "flow"])
def test_each_head_learns_the_chunks_of_two_tasks(head):
    net, obs, task, target = fit(head, 300 if head == "regression" else 600)
    untrained = ChunkPolicyNet(obs_dim=6, num_tasks=2, chunk=3, hidden=64, depth=2, head=head).eval()
    error = (net.predict(obs, task) - target).abs().mean()
    baseline = (untrained.predict(obs, task) - target).abs().mean()
    assert error < 0.25 * baseline, (float(error), float(baseline))
    assert net.predict(obs, task).shape == (256, 3, 7)


def test_flow_head_draws_its_noise_from_the_generator():
    net = ChunkPolicyNet(obs_dim=4, num_tasks=1, chunk=2, hidden=8, depth=1, head="flow").eval()
    obs, task = torch.randn(3, 4), torch.zeros(3, dtype=torch.long)
    first = net.predict(obs, task, torch.Generator().manual_seed(7))
    again = net.predict(obs, task, torch.Generator().manual_seed(7))
    other = net.predict(obs, task, torch.Generator().manual_seed(8))
    assert torch.equal(first, again)
    assert not torch.equal(first, other)


def test_unknown_head_is_refused():
    with pytest.raises(ValueError, match="head='diffusion'"):
        ChunkPolicyNet(obs_dim=4, num_tasks=1, head="diffusion")

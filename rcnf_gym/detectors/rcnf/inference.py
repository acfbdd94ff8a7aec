"""The inference form of a trained RC-NF flow: the same scores with what is fixed after training folded.

:func:`fold` turns an :class:`~rcnf_gym.detectors.rcnf.flow.RCNF` into a :class:`FoldedNLL`, a pure
``nn.Module`` ``(x, s, tau) -> nll (B,)`` that computes the flow's negative log-likelihood per number
with fewer, larger operations (at batch 1 the cost of a window is the dispatch of its operations,
not their arithmetic):

- each step's ActNorm and LU-parametrised 1x1 convolution become an offset and one ``T x T``
  matrix (their log-determinants, constants, one number for the whole flow);
- the per-point MLPs' second layers, linear after the pool, go into the GRU's input weights, and
  both branches' first layers (with the positional branch's per-frame term) into one 1x1
  convolution over the points;
- the query tokens of every step depend only on the robot state and the task: they, their
  LayerNorm and their attention projection are computed for all K steps at once, before the steps;
- the token mix is one matrix product, and the head's log-scale columns come pre-divided by the
  scale bound.

Folding runs in float64, then casts to the flow's dtype, so the folded scores equal the training
form's to float32 rounding (``tests/detectors/rcnf/test_inference.py``). The folded module has no
data-dependent control flow and no custom kernels, so it traces (TorchScript) and exports (ONNX)
as it is. Training keeps the parametrised form: fold again after changing the weights.

>>> import torch
>>> from rcnf_gym.detectors.rcnf.config import RCNFConfig
>>> from rcnf_gym.detectors.rcnf.flow import RCNF
>>> flow = RCNF(RCNFConfig(window=4, num_points=3, flow_steps=2, hidden=8, heads=2)).eval()
>>> x, s, tau = torch.randn(5, 4, 3, 2), torch.randn(5, 4, 16), torch.randn(5, 4)
>>> torch.allclose(fold(flow)(x, s, tau), flow.nll(x, s, tau), rtol=1e-4, atol=1e-5)
True
"""

from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from torch import nn

from rcnf_gym.detectors.fused_ops import attention, skip_layer_norm
from rcnf_gym.detectors.rcnf.blocks import Block
from rcnf_gym.detectors.rcnf.config import RCNFConfig
from rcnf_gym.detectors.rcnf.flow import RCNF
from rcnf_gym.detectors.rcnf.rcpqnet import RCPQNet


def _f64(t: torch.Tensor) -> torch.Tensor:
    return t.detach().to(torch.float64)


def _const(module: nn.Module, name: str, value: torch.Tensor, dtype: torch.dtype) -> None:
    module.register_buffer(name, value.detach().to(dtype).contiguous())


class FoldedBlock(nn.Module):
    """A pre-norm Transformer block on flat tokens ``(B * L, H)`` (every linear layer one matrix
    product with its bias), written with constant shapes, so an exported graph holds no shape
    arithmetic, and with :mod:`~rcnf_gym.detectors.fused_ops` for attention and the residual
    LayerNorm. Self-attention takes ``x`` alone; cross-attention (``cross=True``) takes the query
    tokens ``x``, their projection ``q (B, T, H)`` and the memory ``(B * L, H)``."""

    def __init__(self, block: Block, length: int, cross: bool = False) -> None:
        super().__init__()
        attn = block.attn
        self.heads, self.dim = attn.heads, attn.q.in_features
        self.length, self.cross = length, cross
        dtype = attn.q.weight.dtype
        if cross:  # keys and values from the memory; the query arrives projected
            weight, bias = attn.kv.weight, attn.kv.bias
        else:  # one product for query, keys and values
            weight = torch.cat([attn.q.weight, attn.kv.weight])
            bias = torch.cat([attn.q.bias, attn.kv.bias])
        _const(self, "in_w", weight.T, dtype)
        _const(self, "in_b", bias, dtype)
        _const(self, "out_w", attn.out.weight.T, dtype)
        _const(self, "out_b", attn.out.bias, dtype)
        self.norm1, self.norm2 = block.norm1, block.norm2
        _const(self, "fc1_w", block.mlp.fc1.weight.T, dtype)
        _const(self, "fc1_b", block.mlp.fc1.bias, dtype)
        _const(self, "fc2_w", block.mlp.fc2.weight.T, dtype)
        _const(self, "fc2_b", block.mlp.fc2.bias, dtype)

    def forward(
        self, x: torch.Tensor, q: torch.Tensor | None = None, memory: torch.Tensor | None = None
    ) -> torch.Tensor:
        if self.cross:
            assert q is not None and memory is not None
            kv = torch.addmm(self.in_b, memory, self.in_w).reshape(-1, self.length, 2 * self.dim)
            k, v = kv.split(self.dim, dim=-1)
        else:
            qkv = torch.addmm(self.in_b, self.norm1(x), self.in_w).reshape(-1, self.length, 3 * self.dim)
            q, k, v = qkv.split(self.dim, dim=-1)
        h = attention(q, k, v, self.heads).reshape(-1, self.dim)
        h, x = skip_layer_norm(torch.mm(h, self.out_w), x, self.norm2, self.out_b)
        h = F.gelu(torch.addmm(self.fc1_b, h, self.fc1_w), approximate="tanh")
        return x + torch.addmm(self.fc2_b, h, self.fc2_w)


class FoldedStep(nn.Module):
    """One flow step on time-major, coordinate-major windows ``z (T, B * 2 * N)``: ``A (z + b)``
    (ActNorm and 1x1 convolution), then the affine coupling; returns ``(z', tanh of the log-scales
    (T_t, B, 2*N))``."""

    def __init__(self, step: nn.Module, cfg: RCNFConfig) -> None:
        super().__init__()
        net: RCPQNet = step.coupling.net
        dtype = step.conv.lower.dtype
        H, N = cfg.hidden, cfg.num_points
        self.n_b, self.n_t, self.hidden, self.num_points = net.n_b, net.n_t, H, N
        self.n_streams, self.scale_bound = net.n_streams, float(cfg.scale_bound)
        # W diag(e^s) (x + b): the bias stays apart, added before the scaling as in the training
        # form (folded into the product's offset, it would cancel against A x at the scale of e^s)
        _const(self, "mix", _f64(step.conv.weight()) * torch.exp(_f64(step.actnorm.log_scale)), dtype)
        _const(self, "shift", step.actnorm.bias[:, None], dtype)
        self._fold_point_layers(net, dtype)
        self.gru = _gru_with_input_layers(net)
        # memory tokens in (frame, stream) order (attention does not care about their order)
        embed = _f64(net.memory_embed).view(net.n_streams, net.n_b, H).transpose(0, 1)
        _const(self, "memory_embed", embed.reshape(net.n_b, net.n_streams * H), dtype)
        tokens = net.n_streams * net.n_b
        self.encoder = nn.ModuleList(FoldedBlock(b, tokens) for b in net.encoder)
        self.cross = FoldedBlock(net.cross, tokens, cross=True)
        # head(token_mix(h)) = M h W^T + (b_m (W 1)^T + b_h); log-scale columns first, over the
        # bound, each half in the windows' (coordinate, point) order
        rows = torch.arange(N * 4).view(N, 2, 2)
        order = torch.cat([rows[..., 0].T.flatten(), rows[..., 1].T.flatten()])
        div = torch.cat([torch.full((2 * N,), 1 / cfg.scale_bound), torch.ones(2 * N)]).double()
        head_w = _f64(net.head.weight)[order] * div[:, None]
        head_b = _f64(net.head.bias)[order] * div
        _const(self, "token_mix", net.token_mix.weight, dtype)
        _const(self, "head_w", head_w.T, dtype)
        _const(self, "head_b", _f64(net.token_mix.bias)[:, None] * head_w.sum(1) + head_b, dtype)

    def _fold_point_layers(self, net: RCPQNet, dtype: torch.dtype) -> None:
        """Both branches' first per-point layers as one 1x1 convolution over the channels
        ``[x / r (shape branch), x, centroid, log r^2 (positional branch)]`` of every point, so
        that the positional branch's per-frame term is part of the same product (ONNX Runtime runs
        it, the ReLU and the mean over points as two nodes)."""
        H = self.hidden
        blocks, biases = [], []
        self.shape_branch, self.positional_branch = net.shape_in is not None, net.pos_in is not None
        channels = 2 * int(self.shape_branch) + 5 * int(self.positional_branch)
        if self.shape_branch:
            w = torch.zeros(H, channels, dtype=torch.float64)
            w[:, 0:2] = _f64(net.shape_in.weight)
            blocks.append(w)
            biases.append(_f64(net.shape_in.bias))
        if self.positional_branch:
            w = torch.zeros(H, channels, dtype=torch.float64)
            first = channels - 5
            w[:, first : first + 2] = _f64(net.pos_in.weight)
            frame = _f64(net.pos_frame.weight)  # columns: centroid x, y, log radius
            w[:, first + 2 : first + 4] = frame[:, 0:2]
            w[:, first + 4] = 0.5 * frame[:, 2]  # log r = 0.5 log r^2: the channel is log r^2
            blocks.append(w)
            biases.append(_f64(net.pos_in.bias))
        _const(self, "point_w", torch.cat(blocks)[:, :, None], dtype)  # (S*H, channels, 1)
        _const(self, "point_b", torch.cat(biases), dtype)

    def memory(self, points: torch.Tensor) -> torch.Tensor:
        """Memory tokens ``(B * S * T_b, H)`` of the conditioning frames ``points (T_b * B, 2, N)``
        (coordinates first)."""
        centre = points.mean(dim=2, keepdim=True)
        rel = points - centre
        var = rel.square().mean(dim=(1, 2), keepdim=True) + 1e-6  # r^2
        channels = []
        if self.shape_branch:
            channels.append(rel / var.sqrt())
        if self.positional_branch:
            frame = torch.cat([centre, var.log()], dim=1).expand(-1, -1, self.num_points)
            channels += [points, frame]
        features = channels[0] if len(channels) == 1 else torch.cat(channels, dim=1)
        pooled = F.adaptive_avg_pool1d(F.relu(F.conv1d(features, self.point_w, self.point_b)), 1)
        h = self.gru(pooled.reshape(self.n_b, -1, self.n_streams * self.hidden))[0]  # (T_b, B, S*H)
        return (h.transpose(0, 1) + self.memory_embed).reshape(-1, self.hidden)

    def forward(
        self, z: torch.Tensor, query: torch.Tensor, query_proj: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.mm(self.mix, z + self.shift)
        xb, xt = z.split([self.n_b, self.n_t], dim=0)
        memory = self.memory(xb.reshape(-1, 2, self.num_points))
        for block in self.encoder:
            memory = block(memory)
        h = self.cross(query, query_proj, memory).reshape(-1, self.token_mix.shape[1], self.hidden)
        out = (torch.matmul(torch.matmul(self.token_mix, h), self.head_w) + self.head_b).transpose(0, 1)
        raw, beta = out.split(2 * self.num_points, dim=-1)  # (T_t, B, N*2) each
        tanh = torch.tanh(raw)
        xt = xt.reshape(self.n_t, -1, 2 * self.num_points) * torch.exp(self.scale_bound * tanh) + beta
        return torch.cat([xt.reshape(self.n_t, -1), xb]), tanh


def _gru_with_input_layers(net: RCPQNet) -> nn.GRU:
    """``net``'s GRU, time-major, with the per-point MLPs' second layers (``shape_out``, ``pos_out``,
    linear after the pool) folded into its input weights: ``W_ih diag(W_s, W_p)``, ``b_ih + W_ih [b_s; b_p]``."""
    outs = [layer for layer in (net.shape_out, net.pos_out) if layer is not None]
    w_out = torch.block_diag(*[_f64(layer.weight) for layer in outs])
    b_out = torch.cat([_f64(layer.bias) for layer in outs])
    old = net.gru.gru
    gru = nn.GRU(w_out.shape[1], old.hidden_size).to(old.weight_ih_l0.dtype)
    with torch.no_grad():
        w_ih = _f64(old.weight_ih_l0)
        gru.weight_ih_l0.copy_(w_ih @ w_out)
        gru.bias_ih_l0.copy_(_f64(old.bias_ih_l0) + w_ih @ b_out)
        gru.weight_hh_l0.copy_(old.weight_hh_l0)
        gru.bias_hh_l0.copy_(old.bias_hh_l0)
    return gru


class Queries(nn.Module):
    """Every step's query tokens ``(B * T, H)`` and their attention projections ``(B, T, H)``, for all
    K steps in a few batched products before the steps.

    Step ``k``: ``q_k = (E_k + W_k s + b_k) * (1 + gamma_k(tau)) + beta_k(tau)`` (FiLM), projected
    as ``W^q_k LN1_k(q_k) + b^q_k``: none of it depends on the points.
    """

    def __init__(self, nets: list[RCPQNet], cfg: RCNFConfig) -> None:
        super().__init__()
        K, T, H = len(nets), cfg.window, cfg.hidden
        self.steps, self.window, self.hidden = K, T, H
        dtype = nets[0].query_embed.dtype
        cat = lambda ts, dim=0: torch.cat([_f64(t) for t in ts], dim=dim)  # noqa: E731
        stack = lambda ts: torch.stack([_f64(t) for t in ts])  # noqa: E731
        self.robot_state, self.task_embedding = cfg.robot_state, cfg.task_embedding
        embed = cat([n.query_embed for n in nets], dim=1)  # (T, K*H)
        if cfg.robot_state:  # s (B*T, 16) -> every step's projection (B*T, K*H), bias with the embedding
            _const(self, "state_w", cat([n.state_proj.weight for n in nets]).T, dtype)
            embed = embed + cat([n.state_proj.bias for n in nets])
        _const(self, "embed", embed, dtype)
        if cfg.task_embedding:  # tau (B, T) -> (1 + gamma, beta) of every step, (B, K*2H) each half
            film_w = torch.stack([_f64(n.film.weight).view(2, H, T) for n in nets], dim=1) / cfg.radius
            film_b = torch.stack([_f64(n.film.bias).view(2, H) for n in nets], dim=1)
            film_b[0] += 1.0
            _const(self, "film_w", film_w.reshape(2 * K * H, T).T, dtype)
            _const(self, "film_b", film_b.reshape(2 * K * H), dtype)
        _const(self, "ln_w", stack([n.cross.norm1.weight for n in nets])[:, None], dtype)
        _const(self, "ln_b", stack([n.cross.norm1.bias for n in nets])[:, None], dtype)
        self.ln_eps = float(nets[0].cross.norm1.eps)
        _const(self, "q_w", stack([n.cross.attn.q.weight.T for n in nets]), dtype)  # (K, H, H)
        _const(self, "q_b", stack([n.cross.attn.q.bias for n in nets])[:, None], dtype)

    def forward(self, s: torch.Tensor, tau: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        K, T, H = self.steps, self.window, self.hidden
        q = self.embed  # (T, K*H)
        if self.robot_state:
            q = torch.matmul(s, self.state_w).reshape(-1, T, K * H) + q
        elif not self.task_embedding:  # the same queries for every window: one set per window
            q = q + torch.zeros_like(s[:, :1]).reshape(-1, T, 1)
        if self.task_embedding:
            gain, shift = (torch.matmul(tau, self.film_w) + self.film_b).unsqueeze(1).split(K * H, dim=-1)
            q = q * gain + shift  # (B, T, K*H)
        q = q.reshape(-1, K, H)  # (B*T, K, H); without state or task: (T, K, H), the same for all windows
        normed = F.layer_norm(q, (H,), eps=self.ln_eps).transpose(0, 1) * self.ln_w + self.ln_b
        proj = (torch.matmul(normed, self.q_w) + self.q_b).reshape(K, -1, T, H)
        return list(q.reshape(-1, K * H).split(H, dim=1)), list(proj.unbind(0))


class FoldedNLL(nn.Module):
    """``(x (B, T, N, 2), s (B, T, 16), tau (B, T)) -> -log p(x | s, tau) / (T*N*2)`` of a folded flow."""

    def __init__(self, flow: RCNF) -> None:
        super().__init__()
        cfg = flow.cfg
        self.cfg = cfg
        self.queries = Queries([step.coupling.net for step in flow.steps], cfg)
        self.steps = nn.ModuleList(FoldedStep(step, cfg) for step in flow.steps)
        fixed = sum(
            float(_f64(step.actnorm.log_scale).sum() + _f64(step.conv.log_s).sum()) for step in flow.steps
        )
        # log p = -0.5 |z - mu|^2 + [fixed log-dets - D/2 log 2 pi] + sum of coupling log-scales
        dim = flow.event_dim
        self.constant = fixed * cfg.num_points * 2 - 0.5 * dim * math.log(2 * math.pi)
        self.event_dim = dim

    def forward(self, x: torch.Tensor, s: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg
        T, P = cfg.window, cfg.num_points * 2
        query, query_proj = self.queries(s.reshape(-1, cfg.state_dim), tau)
        z = x.permute(1, 0, 3, 2).reshape(T, -1)  # (T, B*2*N): time-major, coordinates before points
        tanhs = []
        for step, q, q_proj in zip(self.steps, query, query_proj, strict=True):
            z, tanh = step(z, q, q_proj)
            tanhs.append(tanh)
        z = z.reshape(T, -1, P)
        if cfg.task_embedding:
            z = z - tau.transpose(0, 1).unsqueeze(-1)
        logdet = cfg.scale_bound * torch.cat(tanhs).sum(dim=(0, 2))
        return (0.5 * z.square().sum(dim=(0, 2)) - logdet - self.constant) / self.event_dim


@torch.no_grad()
def fold(flow: RCNF) -> FoldedNLL:
    """The inference form of ``flow`` (eval mode, on its device); fold again after training it more."""
    device = next(flow.parameters()).device
    return FoldedNLL(copy.deepcopy(flow).eval()).to(device).eval().requires_grad_(False)

"""RC-NF's inference form as one C++ loop per window: ``RCNFDetector(backend="native")``.

:class:`NativeScorer` packs a folded flow (:mod:`~rcnf_gym.detectors.rcnf.inference`) into one
float32 buffer and scores ``(x, s, tau)`` with ``folded_flow.cpp``, which computes the same
function as :class:`~rcnf_gym.detectors.rcnf.inference.FoldedNLL` with no per-operation dispatch
(at batch 1 that dispatch, not the arithmetic, is what the ONNX Runtime and TorchScript paths spend
their time on; ``benchmarks/detector_speed.py --paths``). The code is built with the per-point
kernel, on first use, by :mod:`~rcnf_gym.detectors.rcnf.pool_kernel`; where no compiler is found
:func:`native_available` is false and ``backend="auto"`` uses ONNX Runtime or TorchScript.

>>> import torch
>>> from rcnf_gym.detectors.rcnf.config import RCNFConfig
>>> from rcnf_gym.detectors.rcnf.flow import RCNF
>>> from rcnf_gym.detectors.rcnf.inference import fold
>>> flow = RCNF(RCNFConfig(window=4, num_points=3, flow_steps=2, hidden=8, heads=2)).eval()
>>> x, s, tau = torch.randn(5, 4, 3, 2), torch.randn(5, 4, 16), torch.randn(5, 4)
>>> not native_available() or torch.allclose(NativeScorer(fold(flow))(x, s, tau), flow.nll(x, s, tau), atol=1e-5)
True
"""

from __future__ import annotations

import torch

from rcnf_gym.detectors.rcnf.inference import FoldedBlock, FoldedNLL, FoldedStep
from rcnf_gym.detectors.rcnf.pool_kernel import load_kernel


def native_available() -> bool:
    """Whether the C++ flow is built here (a C++ compiler was found; see ``pool_kernel``)."""
    return load_kernel() is not None


def _block_diagonal(gru: torch.nn.GRU, streams: int) -> bool:
    """Whether every gate's input and hidden weights are zero off the streams' diagonal blocks
    (``MultiStreamGRU`` keeps them exactly so; the C++ form then skips the zeros)."""
    hidden = gru.hidden_size // streams
    mask = torch.block_diag(*[torch.ones(hidden, hidden)] * streams).repeat(3, 1).bool()
    return all(not w.detach()[~mask].any() for w in (gru.weight_ih_l0, gru.weight_hh_l0))


def _point_layers(step: FoldedStep) -> list[torch.Tensor]:
    """Each branch's block of the folded per-point layer, without its zeros: the shape branch's
    (2, H) over the normalised coordinates; the positional branch's (2, H) over the raw ones and
    (3, H) over the frame's centroid and log r^2 (see ``FoldedStep._fold_point_layers``)."""
    weight, hidden = step.point_w[:, :, 0], step.hidden
    parts, row = [], 0
    if step.shape_branch:
        parts.append(weight[:hidden, 0:2].T)
        row = hidden
    if step.positional_branch:
        first = weight.shape[1] - 5
        parts += [weight[row:, first : first + 2].T, weight[row:, first + 2 :].T]
    return parts


def _block(block: FoldedBlock) -> list[torch.Tensor]:
    scalar = lambda v: torch.tensor([v])  # noqa: E731
    first = [] if block.cross else [block.norm1.weight, block.norm1.bias, scalar(block.norm1.eps)]
    return [
        *first,
        block.in_w,
        block.in_b,
        block.out_w,
        block.out_b,
        block.norm2.weight,
        block.norm2.bias,
        scalar(block.norm2.eps),
        block.fc1_w,
        block.fc1_b,
        block.fc2_w,
        block.fc2_b,
    ]


def pack(folded: FoldedNLL) -> tuple[list[int], torch.Tensor]:
    """``(dims, params)``: the sizes and switches and every constant of ``folded``, flat float32,
    in the order ``folded_flow.cpp`` reads them (it checks the count against the dims)."""
    cfg, queries = folded.cfg, folded.queries
    first = folded.steps[0]
    dims = [cfg.window, cfg.num_points, cfg.flow_steps, cfg.hidden, cfg.heads, first.n_streams]
    dims += [first.n_b, first.n_t, cfg.state_dim, cfg.encoder_layers]
    dims += [int(cfg.robot_state), int(cfg.task_embedding), int(cfg.shape_branch), int(cfg.positional_branch)]
    dims.append(int(all(_block_diagonal(step.gru, first.n_streams) for step in folded.steps)))
    parts = [torch.tensor([cfg.scale_bound, folded.constant]), queries.embed]
    if cfg.robot_state:
        parts.append(queries.state_w)
    if cfg.task_embedding:
        parts += [queries.film_w, queries.film_b]
    parts += [queries.ln_w, queries.ln_b, torch.tensor([queries.ln_eps]), queries.q_w, queries.q_b]
    for step in folded.steps:
        gru = step.gru
        parts += [step.mix, step.shift, *_point_layers(step), step.point_b]
        parts += [gru.weight_ih_l0.T, gru.bias_ih_l0, gru.weight_hh_l0.T, gru.bias_hh_l0]
        parts.append(step.memory_embed)
        for block in step.encoder:
            parts += _block(block)
        parts += _block(step.cross)
        parts += [step.token_mix, step.head_w, step.head_b]
    params = torch.cat([p.detach().to("cpu", torch.float32).reshape(-1) for p in parts])
    return dims, params


class NativeScorer:
    """``(x, s, tau) -> nll`` float32 tensors through the C++ form of ``folded`` (CPU, float32).

    Windows of a batch are scored in parallel over torch's intra-op threads."""

    def __init__(self, folded: FoldedNLL) -> None:
        if not native_available():
            raise RuntimeError(
                "the native RC-NF scorer is not built here (no C++ compiler was found, or "
                "RCNF_POOL_KERNEL=0); use backend='onnxruntime' or 'torchscript'"
            )
        dims, params = pack(folded)
        self.flow = load_kernel().FoldedFlow(dims, params)

    def __call__(self, x: torch.Tensor, s: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        return self.flow.nll(x, s, tau)

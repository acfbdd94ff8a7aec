"""RC-NF scoring speed by batch size: the inference form by each of ``--backends`` (the C++ form,
ONNX Runtime, TorchScript), and the eager flow with each way of the per-point layer (the C++
kernel, the Python chunks, the plain expression).

Where the C++ inference form is built, ``RCNFDetector.score`` uses it at every batch size. Without
it, batches under ``EAGER_BATCH`` windows go through ONNX Runtime or TorchScript and larger ones
through the eager flow (kernel, or chunks without it; :mod:`rcnf_gym.detectors.rcnf.point_pool`);
this measures which is faster where. The ways take turns in alternating blocks of calls, so load
from other processes hits them alike; read the ratios. Every way's scores are checked equal to the
plain eager flow's.

    python benchmarks/score_speed.py [--hidden 64] [--batch-sizes 1 8 16 32 64 256 1024]
    python benchmarks/score_speed.py --model runs/rcnf_per_task_h64/tasks/TASK/model.pt

Default model: the full-size RC-NF (T = 12, K = 12, 64 points) at ``--hidden``, untrained with its
ActNorms initialised on random windows (scoring costs the same as a trained one's). Writes
benchmarks/results/score_speed.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from timing import markdown_table, time_blocks  # benchmarks/timing.py, beside this script

OUT = Path(__file__).parent / "results"


def _detector(model: str | None, hidden: int) -> Any:
    import torch

    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector
    from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary
    from rcnf_gym.detectors.rcnf.inputs import StateNorm

    if model is not None:
        return load(model)
    det = RCNFDetector(hidden=hidden)
    det.build(TaskVocabulary.build(["task"], dim=det.config.window), StateNorm.identity())
    with torch.no_grad():
        det.model.train()(*det.inputs(_windows(det, 256, seed=1)))
    det.invalidate()
    return det


def _windows(det: Any, n: int, seed: int = 0) -> dict[str, Any]:
    cfg, rng = det.config, np.random.default_rng(seed)
    task = det.vocab.keys[0]
    return {
        "points": rng.uniform(-1, 1, (n, cfg.window, cfg.num_points, 2)).astype(np.float32),
        "robot_state": rng.normal(size=(n, cfg.window, cfg.state_dim)).astype(np.float32),
        "task": [task] * n,
    }


def _scorers(det: Any, backends: list[str]) -> dict[str, Any]:
    """``backend -> (x, s, tau) -> nll``: the inference form by each backend, built from ``det``."""
    return {backend: det.with_backend(backend).scorer(1) for backend in backends}


def batch_row(det: Any, scorers: dict[str, Any], batch_size: int, calls: int, block: int) -> dict[str, Any]:
    import torch

    from rcnf_gym.detectors.rcnf.detector import NegLogLikelihood
    from rcnf_gym.detectors.rcnf.point_pool import MODES, pooling

    x, s, tau = det.inputs(_windows(det, batch_size))
    eager = NegLogLikelihood(det.model.eval())

    def way(mode: str):
        def run() -> torch.Tensor:
            with pooling(mode):
                return eager(x, s, tau)

        return run

    plain = way("plain")
    fns = {b: (lambda f=f: f(x, s, tau)) for b, f in scorers.items()}
    fns |= {f"eager_{m}": way(m) for m in MODES}
    with torch.inference_mode():
        ref = plain()
        diffs = {k: float(((fn() - ref).abs() / ref.abs().clamp(min=1.0)).max()) for k, fn in fns.items()}
        per_call = time_blocks({k: lambda _, fn=fn: fn() for k, fn in fns.items()}, np.arange(calls), block)
    row: dict[str, Any] = {"batch_size": batch_size, "calls": calls}
    for k in fns:
        row[f"{k}_ms"] = 1e3 * per_call[k]
        row[f"{k}_max_rel_diff"] = diffs[k]
    print(
        f"batch {batch_size}: " + ", ".join(f"{k} {1e3 * per_call[k]:.1f} ms" for k in fns),
        file=sys.stderr,
        flush=True,
    )
    return row


def markdown(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    ways = [*meta["backends"], "eager_kernel", "eager_chunks", "eager_plain"]
    columns = {"batch": lambda r: str(r["batch_size"])}
    columns |= {f"{w.replace('_', ' ')} ms": (lambda r, w=w: f"{r[f'{w}_ms']:.1f}") for w in ways}
    first = meta["backends"][0] if meta["backends"] else "eager_chunks"
    columns |= {
        f"{first} vs eager kernel": lambda r: f"{r['eager_kernel_ms'] / r[f'{first}_ms']:.2f}x",
        "kernel vs chunks": lambda r: f"{r['eager_chunks_ms'] / r['eager_kernel_ms']:.2f}x",
        "fastest": lambda r: min(ways, key=lambda w: r[f"{w}_ms"]).replace("_", " "),
    }
    title = (
        f"# RC-NF scoring: the inference form by backend and the eager flow's three per-point layers by batch size\n\n"
        f"Model: {meta['model']} (hidden {meta['hidden']}), {meta['threads']} torch thread(s); "
        f"`EAGER_BATCH` = {meta['eager_batch']}; kernel built: {meta['kernel_built']}; "
        f"the default backend here: {meta['default_backend']}.\n"
    )
    return "\n".join([title, *markdown_table(columns, rows)]) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", help="an RC-NF checkpoint (default: a full-size untrained one)")
    parser.add_argument("--hidden", type=int, default=64, help="width of the default model")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 8, 16, 32, 64, 256, 1024])
    parser.add_argument("--windows", type=int, default=512, help="windows scored per way and batch size")
    parser.add_argument("--block", type=int, default=2, help="calls per alternating block")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (evaluation workers use 1)")
    parser.add_argument(
        "--backends",
        nargs="*",
        default=["native", "onnxruntime"],
        choices=("native", "onnxruntime", "torchscript"),
        help="inference-form backends to time (default: native onnxruntime)",
    )
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()

    import torch

    from rcnf_gym.detectors.rcnf.detector import EAGER_BATCH
    from rcnf_gym.detectors.rcnf.pool_kernel import load_kernel

    torch.set_num_threads(args.threads)
    det = _detector(args.model, args.hidden)
    scorers = _scorers(det, args.backends)
    rows = []
    for b in args.batch_sizes:
        calls = max(2 * args.block, -(-args.windows // b) // args.block * args.block)
        rows.append(batch_row(det, scorers, b, calls, args.block))
    meta = {
        "model": args.model or "full-size, untrained",
        "hidden": det.config.hidden,
        "threads": args.threads,
        "eager_batch": EAGER_BATCH,
        "kernel_built": load_kernel() is not None,  # without it, "kernel" runs as the chunks
        "backends": args.backends,
        "default_backend": det.active_backend,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "score_speed.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    text = markdown(rows, meta)
    (args.out / "score_speed.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()

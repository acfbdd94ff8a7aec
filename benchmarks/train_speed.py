"""RC-NF training speed and autograd memory: the per-point layer's kernel and chunks against plain autograd.

One training step is what ``rcnf-gym train`` does per batch: forward, backward, gradient clipping
and an Adam step at batch 256. For each width, the three ways of computing RCPQNet's per-point layer
(:mod:`rcnf_gym.detectors.rcnf.point_pool`: the fused C++ kernel, the Python chunks, plain autograd)
train the same model in alternating blocks of steps, so that load from other processes hits them
alike; the ratios are the figures to read. Memory is the size
of the tensors autograd keeps for the backward pass of one step (deduplicated by storage), which
does not depend on the machine.

    python benchmarks/train_speed.py --data data/libero10_demos.h5 --tasks 0 [--hidden 32 64 128]
    python benchmarks/train_speed.py   # random windows of the default shape, no data needed

Writes benchmarks/results/train_speed.{json,md}.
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


def _windows(data: str | None, tasks: list[str] | None, stride: int) -> Any:
    """The training windows of ``data``, or 2048 random windows of the default shape."""
    from rcnf_gym.data.windows import DEFAULT_NUM_POINTS, DEFAULT_WINDOW, ArrayWindowDataset

    if data is not None:
        from rcnf_gym.cli.train import task_names
        from rcnf_gym.data.demos import open_window_splits

        names = task_names(",".join(tasks)) if tasks else None
        return open_window_splits(data, stride=stride, tasks=names)["train"]
    rng = np.random.default_rng(0)
    n = 2048
    return ArrayWindowDataset(
        points=rng.uniform(-1, 1, (n, DEFAULT_WINDOW, DEFAULT_NUM_POINTS, 2)).astype(np.float32),
        robot_state=rng.normal(size=(n, DEFAULT_WINDOW, 16)).astype(np.float32),
        task=[f"task_{i % 10}" for i in range(n)],
    )


def _saved_bytes(step) -> int:
    """Bytes of the distinct storages autograd saves for backward during ``step()``."""
    import torch

    seen: dict[int, int] = {}

    def pack(t: torch.Tensor) -> torch.Tensor:
        storage = t.untyped_storage()
        seen[storage.data_ptr()] = storage.nbytes()
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        step()
    return sum(seen.values())


def width_row(train: Any, hidden: int, steps: int, block: int, batch_size: int) -> dict[str, Any]:
    import torch

    from rcnf_gym.data.windows import to_batch
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector
    from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary
    from rcnf_gym.detectors.rcnf.inputs import StateNorm
    from rcnf_gym.detectors.rcnf.point_pool import MODES, pooling

    num_points = len(train[0]["points"][0])
    det = RCNFDetector(hidden=hidden, num_points=num_points)
    vocab = TaskVocabulary.build(
        train.tasks, getattr(train, "prompts", None), det.config.window, det.config.radius
    )
    det.build(vocab, StateNorm.fit(train), seed=0)
    model = det.model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, fused=True)  # as rcnf-gym train
    rng = np.random.default_rng(0)
    batches = [
        det.inputs(to_batch(train, np.sort(rng.choice(len(train), batch_size, replace=False))))
        for _ in range(4)
    ]

    def step(i: int = 0) -> None:
        loss = model.nll(*batches[i % len(batches)]).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()

    def way(mode: str):
        def run(i: int = 0) -> None:
            with pooling(mode):
                step(i)

        return run

    fns = {mode: way(mode) for mode in MODES}
    for fn in fns.values():  # warm-up (ActNorm initialisation on the first)
        fn()
    per_step = time_blocks(fns, np.arange(steps), block)
    row: dict[str, Any] = {"hidden": hidden, "batch_size": batch_size, "steps": steps}
    for name, fn in fns.items():
        row[f"{name}_s_per_step"] = per_step[name]
        row[f"{name}_saved_mb"] = _saved_bytes(fn) / 2**20
        row[f"epoch_s_{name}"] = per_step[name] * len(train) / batch_size
    row["kernel_vs_plain"] = row["plain_s_per_step"] / row["kernel_s_per_step"]
    row["kernel_vs_chunks"] = row["chunks_s_per_step"] / row["kernel_s_per_step"]
    row["chunks_vs_plain"] = row["plain_s_per_step"] / row["chunks_s_per_step"]
    print(
        f"hidden {hidden}: s/step kernel {row['kernel_s_per_step']:.2f}, chunks "
        f"{row['chunks_s_per_step']:.2f}, plain {row['plain_s_per_step']:.2f} (kernel "
        f"{row['kernel_vs_chunks']:.2f}x the chunks, {row['kernel_vs_plain']:.2f}x plain); saved "
        f"{row['kernel_saved_mb']:.0f} / {row['chunks_saved_mb']:.0f} / {row['plain_saved_mb']:.0f} MB",
        file=sys.stderr,
        flush=True,
    )
    return row


def markdown(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    from rcnf_gym.detectors.rcnf.point_pool import MODES

    columns = {
        "hidden": lambda r: str(r["hidden"]),
        **{f"s/step {m}": (lambda r, m=m: f"{r[f'{m}_s_per_step']:.2f}") for m in MODES},
        "kernel / chunks": lambda r: f"{r['kernel_vs_chunks']:.2f}x",
        "kernel / plain": lambda r: f"{r['kernel_vs_plain']:.2f}x",
        "chunks / plain": lambda r: f"{r['chunks_vs_plain']:.2f}x",
        **{f"epoch s {m}": (lambda r, m=m: f"{r[f'epoch_s_{m}']:.0f}") for m in MODES},
        **{f"autograd MB {m}": (lambda r, m=m: f"{r[f'{m}_saved_mb']:.0f}") for m in MODES},
    }
    title = (
        f"# RC-NF training step: the per-point layer's kernel and chunks against plain autograd\n\n"
        f"{meta['windows']} training windows ({meta['source']}), batch {rows[0]['batch_size']}, "
        f"{meta['threads']} torch thread(s), {rows[0]['steps']} timed steps per way in alternating blocks; "
        f"kernel built: {meta['kernel_built']} ({' '.join(meta['kernel_flags'])}).\n"
    )
    return "\n".join([title, *markdown_table(columns, rows)]) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", help="demonstrations file (default: random windows)")
    parser.add_argument("--tasks", nargs="*", help="task indices or names to take windows from")
    parser.add_argument("--stride", type=int, default=3)
    parser.add_argument("--hidden", type=int, nargs="+", default=[32, 64, 128])
    parser.add_argument("--steps", type=int, default=8, help="timed steps per way and width")
    parser.add_argument("--block", type=int, default=2, help="steps per alternating block")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (training runs on 1)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    train = _windows(args.data, args.tasks, args.stride)
    rows = [width_row(train, h, args.steps, args.block, args.batch_size) for h in args.hidden]
    from rcnf_gym.detectors.rcnf.pool_kernel import compile_flags, load_kernel

    meta = {
        # without a built kernel, "kernel" runs as the chunks (pool_kernel warns why)
        "kernel_built": load_kernel() is not None,
        "kernel_flags": compile_flags(),
        "windows": len(train),
        "source": args.data or "random",
        "tasks": args.tasks,
        "stride": args.stride,
        "threads": args.threads,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "train_speed.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    text = markdown(rows, meta)
    (args.out / "train_speed.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()

"""Speed and memory of the RC-NF detector, the default model and each Table 2 ablation, on the CPU.

For each model: the latency of ``detector.score`` at batch 1 (the monitor's case: input checks,
normalisation, the traced flow) on 1 and on 2 CPU threads, as wall-clock medians over ``--calls``
calls, with the 90th percentile and the median of the quietest tenth of the calls; its CPU time on
1 thread (what a call costs with a core to itself: on a shared machine the wall clock also counts
waiting for one), and the same CPU time for the eager (untraced) flow; scoring throughput at batch
64; parameter count and peak resident memory while scoring; training throughput (forward, backward
and Adam step at batch 256, 2 threads) and its peak memory. Each model runs in a fresh process, so
that peak memory is its own. The goal is <= 5 ms a window at batch 1 on one core.

    python benchmarks/detector_speed.py [--models full no_robot_state] [--calls 300]

Writes benchmarks/results/detector_speed.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

OUT = Path(__file__).parent / "results"
ABLATIONS = ["full", "no_task_embedding", "no_robot_state", "no_positional_branch", "no_shape_branch"]


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _latencies(fn, calls: int, warmup: int = 20, clock=time.perf_counter) -> list[float]:
    for _ in range(min(warmup, calls)):
        fn()
    out = []
    for _ in range(calls):
        t0 = clock()
        fn()
        out.append(clock() - t0)
    return out


def bench_one(name: str, calls: int) -> dict:
    """Measure one model (runs in its own process; see main)."""
    import numpy as np
    import torch

    from rcnf_gym.detectors.rcnf.config import RCNFConfig
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector
    from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary
    from rcnf_gym.detectors.rcnf.inputs import StateNorm

    base_rss = _rss_mb()
    cfg = RCNFConfig.ablation(name)
    tasks = [f"task_{i}" for i in range(10)]
    rng = np.random.default_rng(0)

    def batch(b: int) -> dict:
        return {
            "points": rng.uniform(-1, 1, (b, cfg.window, cfg.num_points, 2)).astype(np.float32),
            "robot_state": rng.normal(size=(b, cfg.window, 16)).astype(np.float32),
            "task": [tasks[i % 10] for i in range(b)],
        }

    det = RCNFDetector(cfg).build(TaskVocabulary.build(tasks, dim=cfg.window), StateNorm.identity())
    model = det.model
    one, big = batch(1), batch(64)
    with torch.no_grad():
        model.train()(*det.inputs(big))  # ActNorm data initialisation
    row = {"model": name, "parameters": sum(p.numel() for p in model.parameters())}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        lat = np.array(_latencies(lambda: det.score(one), calls)) * 1e3
        row[f"b1_ms_{threads}t"] = float(np.median(lat))
        row[f"b1_p90_ms_{threads}t"] = float(np.percentile(lat, 90))
        # the least disturbed of 10 consecutive rounds: the figure when nothing else shares the cores
        row[f"b1_best_round_ms_{threads}t"] = float(min(np.median(r) for r in np.array_split(lat, 10)))
        row[f"b64_windows_per_s_{threads}t"] = 64 / float(np.median(_latencies(lambda: det.score(big), 20)))
    torch.set_num_threads(1)
    # CPU time of the calling thread: with 1 intra-op thread all the work runs on it
    cpu = np.array(_latencies(lambda: det.score(one), calls, clock=time.thread_time)) * 1e3
    row["b1_cpu_ms_1t"] = float(np.median(cpu))
    eager = RCNFDetector(cfg, jit=False)
    eager.model, eager.vocab, eager.norm = model, det.vocab, det.norm
    eager_cpu = np.array(_latencies(lambda: eager.score(one), calls, clock=time.thread_time)) * 1e3
    row["b1_eager_cpu_ms_1t"] = float(np.median(eager_cpu))
    row["scoring_peak_rss_mb"] = _rss_mb()
    row["scoring_rss_over_import_mb"] = _rss_mb() - base_rss

    torch.set_num_threads(2)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    train_batch = batch(256)
    model.train()

    def train_step() -> None:
        loss = model.nll(*det.inputs(train_batch)).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    row["train_windows_per_s_2t"] = 256 / float(np.median(_latencies(train_step, 5)))
    row["training_peak_rss_mb"] = _rss_mb()
    return row


def to_markdown(rows: list[dict], meta: dict) -> str:
    lines = [
        f"RC-NF detector speed on {meta['cpu']} ({meta['cores']} cores), torch {meta['torch']}; "
        f"load average {meta['load_before']} before, {meta['load_after']} after. Latency = median of "
        f"{meta['calls']} calls of `detector.score` at batch 1 (p90; median of the quietest tenth of the calls).",
        "",
        "| model | params | b1 ms, 1 thread | b1 CPU ms, 1 thread | b1 ms, 2 threads | b1 CPU ms eager, 1 thread "
        "| windows/s b64, 1 thread "
        "| windows/s b64, 2 threads | scoring peak RSS MB (over import) | train windows/s b256, 2 threads "
        "| training peak RSS MB |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['parameters']:,} "
            f"| {r['b1_ms_1t']:.2f} ({r['b1_p90_ms_1t']:.2f}; {r['b1_best_round_ms_1t']:.2f}) "
            f"| {r['b1_cpu_ms_1t']:.2f} "
            f"| {r['b1_ms_2t']:.2f} ({r['b1_p90_ms_2t']:.2f}; {r['b1_best_round_ms_2t']:.2f}) "
            f"| {r['b1_eager_cpu_ms_1t']:.2f} | "
            f"{r['b64_windows_per_s_1t']:.0f} | {r['b64_windows_per_s_2t']:.0f} | "
            f"{r['scoring_peak_rss_mb']:.0f} ({r['scoring_rss_over_import_mb']:.0f}) | "
            f"{r['train_windows_per_s_2t']:.0f} | {r['training_peak_rss_mb']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--models", nargs="*", default=ABLATIONS, choices=ABLATIONS)
    parser.add_argument("--calls", type=int, default=300, help="batch-1 calls per measurement")
    parser.add_argument("--one", choices=ABLATIONS, help=argparse.SUPPRESS)  # child process mode
    args = parser.parse_args()
    if args.one:
        print(json.dumps(bench_one(args.one, args.calls)))
        return
    import torch

    meta = {
        "cpu": _cpu_name(),
        "cores": os.cpu_count(),
        "torch": torch.__version__,
        "calls": args.calls,
        "load_before": round(os.getloadavg()[0], 2),
    }
    rows = []
    for name in args.models:
        cmd = [sys.executable, __file__, "--one", name, "--calls", str(args.calls)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
        print(f"{name}: {rows[-1]['b1_ms_1t']:.2f} ms a window at batch 1 on 1 thread", flush=True)
    meta["load_after"] = round(os.getloadavg()[0], 2)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "detector_speed.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    table = to_markdown(rows, meta)
    (OUT / "detector_speed.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()

"""Speed and memory of the RC-NF detector, the default model and each Table 2 ablation, on the CPU.

Latency is that of ``detector.score`` at batch 1 (the monitor's case: input checks, normalisation,
the traced flow), on 1 and on 2 CPU threads: the median over ``--calls`` calls, the 90th percentile,
and the CPU time of a call on 1 thread (what it costs with a core to itself; on a shared machine the
wall clock also counts waiting for one). The eager (untraced) flow's CPU time is shown beside it.
All models are timed in one process in alternating rounds, so that machine noise hits them alike.
Throughput is windows/s scored at batch 64. Memory and training are measured in a fresh process per
model: peak resident memory after scoring, then training throughput (forward, backward and Adam step
at batch 256, 2 threads) and the peak memory with it. The goal is <= 5 ms a window at batch 1 on one core.

``--paths`` compares instead the ways a window can be scored, in one process and on one core: RC-NF at
width 32 and 64 by its TorchScript-traced training form, the TorchScript-traced inference form
(:mod:`rcnf_gym.detectors.rcnf.inference`), the inference form as C++ (:mod:`rcnf_gym.detectors.rcnf.native`,
what ``detector.score`` uses on a CPU where it is built), ONNX Runtime with its fused operators (an
exported file, and the small-batch path where the C++ form is not built), ONNX Runtime on the
portable export and the eager training form; FailDetect by
PyTorch and by ONNX Runtime. Each is timed through the scoring call a monitor makes (input checks and
normalisation included) at batch 1 (CPU time per call) and at batch 256 (wall time per window).

    python benchmarks/detector_speed.py [--models full no_robot_state] [--calls 300]
    python benchmarks/detector_speed.py --paths [--calls 300]

Writes benchmarks/results/detector_speed.{json,md} (``--paths``: detector_speed_paths.{json,md}).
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

import numpy as np
from timing import markdown_table  # benchmarks/timing.py, beside this script

OUT = Path(__file__).parent / "results"
ABLATIONS = ["full", "no_task_embedding", "no_robot_state", "no_positional_branch", "no_shape_branch"]
TASKS = [f"task_{i}" for i in range(10)]


def _rss_mb() -> float:
    """Peak resident memory of this process (VmHWM: unlike ru_maxrss, not inherited over fork+exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _batch(rng: np.random.Generator, b: int, window: int = 12, points: int = 64) -> dict:
    return {
        "points": rng.uniform(-1, 1, (b, window, points, 2)).astype(np.float32),
        "robot_state": rng.normal(size=(b, window, 16)).astype(np.float32),
        "task": [TASKS[i % len(TASKS)] for i in range(b)],
    }


def _detector(name: str, jit: bool = True, hidden: int = 32):
    """An untrained detector for 10 tasks, its ActNorms data-initialised."""
    import torch

    from rcnf_gym.detectors.rcnf.config import RCNFConfig
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector
    from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary
    from rcnf_gym.detectors.rcnf.inputs import StateNorm

    cfg = RCNFConfig.ablation(name, hidden=hidden)
    det = RCNFDetector(cfg, jit=jit).build(TaskVocabulary.build(TASKS, dim=cfg.window), StateNorm.identity())
    with torch.no_grad():
        det.model.train()(*det.inputs(_batch(np.random.default_rng(1), 64)))
    det.invalidate()
    return det


def _timed(fn, clock) -> float:
    t0 = clock()
    fn()
    return clock() - t0


def interleaved(fns: dict, calls: int, clock=time.perf_counter, rounds: int = 10) -> dict[str, np.ndarray]:
    """Seconds per call of each function, ``calls`` calls each in ``rounds`` alternating rounds."""
    for fn in fns.values():
        for _ in range(5):
            fn()
    out: dict[str, list[float]] = {name: [] for name in fns}
    per_round = max(1, calls // rounds)
    for _ in range(rounds):
        for name, fn in fns.items():
            out[name] += [_timed(fn, clock) for _ in range(per_round)]
    return {name: np.asarray(v) for name, v in out.items()}


def latency_rows(models: list[str], calls: int) -> list[dict]:
    import torch

    rng = np.random.default_rng(0)
    one, big = _batch(rng, 1), _batch(rng, 64)
    dets = {name: _detector(name) for name in models}
    eager = {name: _detector(name, jit=False) for name in models}
    rows = {
        name: {"model": name, "parameters": sum(p.numel() for p in d.model.parameters())}
        for name, d in dets.items()
    }
    for threads in (1, 2):
        torch.set_num_threads(threads)
        lat = interleaved({n: (lambda d=d: d.score(one)) for n, d in dets.items()}, calls)
        thr = interleaved({n: (lambda d=d: d.score(big)) for n, d in dets.items()}, 10, rounds=5)
        print(f"timed {threads} thread(s)", file=sys.stderr, flush=True)
        for name in models:
            rows[name][f"b1_ms_{threads}t"] = float(np.median(lat[name])) * 1e3
            rows[name][f"b1_p90_ms_{threads}t"] = float(np.percentile(lat[name], 90)) * 1e3
            rows[name][f"b64_windows_per_s_{threads}t"] = 64 / float(np.median(thr[name]))
    torch.set_num_threads(1)
    cpu = interleaved({n: (lambda d=d: d.score(one)) for n, d in dets.items()}, calls, clock=time.thread_time)
    cpu_eager = interleaved(
        {n: (lambda d=d: d.score(one)) for n, d in eager.items()}, calls, clock=time.thread_time
    )
    for name in models:
        rows[name]["b1_cpu_ms_1t"] = float(np.median(cpu[name])) * 1e3
        rows[name]["b1_eager_cpu_ms_1t"] = float(np.median(cpu_eager[name])) * 1e3
    return [rows[name] for name in models]


def _path_scorers(hidden: int) -> dict:
    """``path name -> (score(batch), detector)`` for an RC-NF of width ``hidden``."""
    import torch

    from rcnf_gym.detectors.base import from_bytes
    from rcnf_gym.detectors.export import export_bytes
    from rcnf_gym.detectors.rcnf.detector import NegLogLikelihood
    from rcnf_gym.detectors.rcnf.inference import fold
    from rcnf_gym.detectors.rcnf.native import NativeScorer

    det = _detector("full", hidden=hidden)
    training_traced = det._trace(NegLogLikelihood(det.model.eval()))
    inference_traced = det._trace(fold(det.model))
    eager = NegLogLikelihood(det.model)

    def through(module):
        def score(batch):
            with torch.inference_mode():
                return module(*det.inputs(batch)).double().numpy()

        return score

    return {
        "TorchScript, training form": through(training_traced),
        "TorchScript, inference form": through(inference_traced),
        "native (C++ inference form)": through(NativeScorer(fold(det.model))),
        "ONNX Runtime (fused operators)": from_bytes(export_bytes(det)).score,
        "ONNX Runtime, portable export": from_bytes(export_bytes(det, portable=True)).score,
        "eager training form (kernel)": through(eager),
        "detector.score (the default)": det.score,
    }


def _faildetect_scorers() -> dict:
    from rcnf_gym.detectors.base import from_bytes
    from rcnf_gym.detectors.export import export_bytes
    from rcnf_gym.detectors.faildetect.detector import FailDetectDetector
    from rcnf_gym.detectors.faildetect.model import ObsNorm
    from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary

    det = FailDetectDetector()
    dim = 2 * det.config.num_points + 16
    det.build(TaskVocabulary.build(TASKS, dim=det.config.window), ObsNorm(np.zeros(dim), np.ones(dim)))
    return {"PyTorch": det.score, "ONNX Runtime": from_bytes(export_bytes(det)).score}


def path_rows(calls: int) -> list[dict]:
    """Batch-1 CPU time and batch-256 wall time of every scoring path (one thread), interleaved."""
    import torch

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    one, big = _batch(rng, 1), _batch(rng, 256)
    models = {("RC-NF, width 32", k): f for k, f in _path_scorers(32).items()}
    models |= {("RC-NF, width 64", k): f for k, f in _path_scorers(64).items()}
    models |= {("FailDetect", k): f for k, f in _faildetect_scorers().items()}
    fns = {key: (lambda f=f: f(one)) for key, f in models.items()}
    cpu = interleaved(fns, calls, clock=time.thread_time)
    wall = interleaved(fns, calls)
    print("timed batch 1", file=sys.stderr, flush=True)
    big_fns = {key: (lambda f=f: f(big)) for key, f in models.items()}
    thr = interleaved(big_fns, 6, rounds=3)
    print("timed batch 256", file=sys.stderr, flush=True)
    reference = {
        m: models[(m, "eager training form (kernel)" if m != "FailDetect" else "PyTorch")](big)
        for m, _ in models
    }
    rows = []
    for key, f in models.items():
        scores = f(big)
        ref = reference[key[0]]
        rows.append(
            {
                "model": key[0],
                "path": key[1],
                "b1_cpu_ms": float(np.median(cpu[key])) * 1e3,
                "b1_ms": float(np.median(wall[key])) * 1e3,
                "b256_ms_per_window": float(np.median(thr[key])) * 1e3 / 256,
                "max_abs_diff": float(np.abs(scores - ref).max()),
            }
        )
    return rows


def paths_markdown(rows: list[dict], meta: dict) -> str:
    lines = [
        f"Scoring paths on {meta['cpu']} ({meta['cores']} cores), one thread, torch {meta['torch']}, "
        f"onnxruntime {meta['onnxruntime']}; load average {meta['load_before']} before and "
        f"{meta['load_after']} after. Batch 1: median of {meta['calls']} calls; batch 256: median of 6. "
        "Untrained models (ActNorms initialised on random windows), random windows.",
        "",
    ]
    base = {r["model"]: r for r in rows if r["path"] in ("TorchScript, training form", "PyTorch")}
    columns = {
        "model": lambda r: r["model"],
        "path": lambda r: r["path"],
        "batch 1, CPU ms": lambda r: f"{r['b1_cpu_ms']:.2f}",
        "vs first row": lambda r: f"{r['b1_cpu_ms'] / base[r['model']]['b1_cpu_ms']:.2f}x",
        "batch 1, wall ms": lambda r: f"{r['b1_ms']:.2f}",
        "batch 256, ms a window": lambda r: f"{r['b256_ms_per_window']:.3f}",
        "max score difference": lambda r: f"{r['max_abs_diff']:.1e}",
    }
    return "\n".join(lines + markdown_table(columns, rows)) + "\n"


def memory_row(name: str) -> dict:
    """Peak memory when scoring, then training speed and peak memory (run in a fresh process)."""
    import torch

    base = _rss_mb()
    rng = np.random.default_rng(0)
    det = _detector(name)
    det.score(_batch(rng, 1))
    det.score(_batch(rng, 64))
    row = {"scoring_peak_rss_mb": _rss_mb(), "scoring_rss_over_import_mb": _rss_mb() - base}
    torch.set_num_threads(2)
    model, train = det.model.train(), _batch(rng, 256)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)

    def step() -> None:
        loss = model.nll(*det.inputs(train)).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()
    row["train_windows_per_s_2t"] = 256 / float(
        np.median([_timed(step, time.perf_counter) for _ in range(3)])
    )
    row["training_peak_rss_mb"] = _rss_mb()
    return row


def to_markdown(rows: list[dict], meta: dict) -> str:
    lines = [
        f"RC-NF detector on {meta['cpu']} ({meta['cores']} cores), torch {meta['torch']}, load average "
        f"{meta['load_before']} before and {meta['load_after']} after; batch-1 figures: median (p90) of "
        f"{meta['calls']} calls of `detector.score`.",
        "",
    ]
    columns = {
        "model": lambda r: str(r["model"]),
        "params": lambda r: f"{r['parameters']:,}",
        "b1 ms, 1 thread": lambda r: f"{r['b1_ms_1t']:.2f} ({r['b1_p90_ms_1t']:.2f})",
        "b1 CPU ms, 1 thread": lambda r: f"{r['b1_cpu_ms_1t']:.2f}",
        "b1 ms, 2 threads": lambda r: f"{r['b1_ms_2t']:.2f} ({r['b1_p90_ms_2t']:.2f})",
        "eager b1 CPU ms": lambda r: f"{r['b1_eager_cpu_ms_1t']:.2f}",
        "windows/s b64, 1 / 2 threads": lambda r: (
            f"{r['b64_windows_per_s_1t']:.0f} / {r['b64_windows_per_s_2t']:.0f}"
        ),
        "scoring peak RSS MB (over import)": lambda r: (
            f"{r['scoring_peak_rss_mb']:.0f} ({r['scoring_rss_over_import_mb']:.0f})"
        ),
        "train windows/s b256": lambda r: f"{r['train_windows_per_s_2t']:.0f}",
        "training peak RSS MB": lambda r: f"{r['training_peak_rss_mb']:.0f}",
    }
    return "\n".join(lines + markdown_table(columns, rows)) + "\n"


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
    parser.add_argument("--calls", type=int, default=300, help="batch-1 calls per model and measurement")
    parser.add_argument("--paths", action="store_true", help="compare the scoring paths instead")
    parser.add_argument("--memory", choices=ABLATIONS, help=argparse.SUPPRESS)  # child process mode
    args = parser.parse_args()
    if args.memory:
        print(json.dumps(memory_row(args.memory)))
        return
    import torch

    meta = {"cpu": _cpu_name(), "cores": os.cpu_count(), "torch": torch.__version__, "calls": args.calls}
    meta["load_before"] = round(os.getloadavg()[0], 2)
    if args.paths:
        import onnxruntime

        meta["onnxruntime"] = onnxruntime.__version__
        rows = path_rows(args.calls)
        meta["load_after"] = round(os.getloadavg()[0], 2)
        write_results("detector_speed_paths", meta, rows, paths_markdown(rows, meta))
        return
    rows = latency_rows(args.models, args.calls)
    for row in rows:
        cmd = [sys.executable, __file__, "--memory", row["model"]]
        row.update(
            json.loads(
                subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines()[-1]
            )
        )
    meta["load_after"] = round(os.getloadavg()[0], 2)
    write_results("detector_speed", meta, rows, to_markdown(rows, meta))


def write_results(stem: str, meta: dict, rows: list[dict], table: str) -> None:
    """``OUT/STEM.json`` (meta and rows) and ``OUT/STEM.md`` (the table), which is also printed."""
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{stem}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    (OUT / f"{stem}.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()

"""Rollout steps/s of the book task (or Fetch) with and without the monitor, per detector, in one run.

    python benchmarks/monitor_overhead.py --detectors runs/rcnf runs/faildetect [--steps 200] [--score-every 1 4]
    python benchmarks/monitor_overhead.py --env fetch --detectors runs/fetch/rcnf runs/fetch/faildetect
    python benchmarks/monitor_overhead.py --detectors runs/rcnf runs/deploy/rcnf_onnx.onnx --backends onnxruntime torchscript

The plain env and each monitored env are stepped with the same actions in alternating blocks, so
machine noise hits them alike; the overhead is the ratio of seconds per step. The detector's own
per-window latency (batch 1) is measured beside it. ``--score-every`` adds monitors that score only
every k-th step (``RCNFMonitorWrapper(score_every=k)``); ``--asynchronous`` adds monitors that score
every step in a process of their own (``RCNFMonitorWrapper(asynchronous=True)``: one step behind,
on another core); ``--backends`` adds each RC-NF checkpoint scored through those backends
(``RCNFDetector(backend=...)``) beside the default (the C++ inference form where it is built). A detector may be an
exported ``.onnx`` file (``rcnf-gym export``). Writes
benchmarks/results/monitor_overhead.{json,md} (``--env fetch``: monitor_overhead_fetch.{json,md};
``--name NAME``: NAME.{json,md}).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from timing import markdown_table, time_blocks  # benchmarks/timing.py, beside this script

from rcnf_gym.eval.evaluate import checkpoint_path
from rcnf_gym.wrappers import RCNFMonitorWrapper

OUT = Path(__file__).parent / "results"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--detectors", nargs="+", required=True)
    parser.add_argument("--env", choices=("libero", "fetch"), default="libero", help="book task or Fetch")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--block", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1, help="torch threads for scoring (default 1)")
    parser.add_argument(
        "--score-every", type=int, nargs="+", default=[1, 4], help="monitors scoring every k-th step"
    )
    parser.add_argument(
        "--asynchronous", action="store_true", help="also each detector scoring in a process of its own"
    )
    parser.add_argument(
        "--backends",
        nargs="+",
        default=[],
        choices=("native", "onnxruntime", "torchscript", "eager"),
        help="also each RC-NF checkpoint scored through these backends (beside the default)",
    )
    parser.add_argument(
        "--name",
        default=None,
        help="results file stem (default monitor_overhead[_fetch]), in benchmarks/results",
    )
    args = parser.parse_args()
    import torch

    from rcnf_gym.detectors import load

    torch.set_num_threads(args.threads)
    if args.env == "fetch":
        from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv

        base = FetchPickPlaceEnv(horizon=None, terminate_on_success=False)
    else:
        from rcnf_gym.envs.libero_env import LiberoEnv

        base = LiberoEnv(task=5, horizon=None)
    envs = {"no monitor": base}
    detectors, every = {}, {}
    for path in args.detectors:
        ckpt = checkpoint_path(path)
        det_name = ckpt.parent.name if ckpt.name == "model.pt" else ckpt.name  # rcnf, rcnf.onnx
        det = load(ckpt)
        variants = {det_name: det}
        for backend in args.backends if type(det).__name__ == "RCNFDetector" else ():
            variants[f"{det_name}, {backend}"] = det.with_backend(backend)
        for base_name, variant in variants.items():
            for k in args.score_every:
                name = base_name if k == 1 else f"{base_name}, every {k} steps"
                detectors[name], every[name] = variant, k
                envs[name] = RCNFMonitorWrapper(base, variant, score_every=k)
        if args.asynchronous:
            name = f"{det_name}, asynchronous"
            detectors[name], every[name] = det, 1
            envs[name] = RCNFMonitorWrapper(base, det, asynchronous=True)
    shape = (args.steps, *base.action_space.shape)
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, shape).astype(np.float32)
    per_step = time_blocks(
        {name: env.step for name, env in envs.items()},
        actions,
        args.block,
        before_block=lambda name, start: envs[name].reset(seed=start),
    )
    for env in envs.values():  # stop the scoring processes
        if getattr(env, "scoring", None) is not None:
            env.scoring.close()
    rows = []
    for name, det in detectors.items():
        batch = envs[name].core.batch([envs[name].episode])  # the last window the monitor scored
        det.score(batch)
        t0 = time.perf_counter()
        for _ in range(50):
            det.score(batch)
        latency = (time.perf_counter() - t0) / 50
        rows.append(
            {
                "detector": name,
                "score_every": every[name],
                "asynchronous": envs[name].asynchronous,
                "steps_per_s": 1 / per_step[name],
                "plain_steps_per_s": 1 / per_step["no monitor"],
                "overhead": per_step[name] / per_step["no monitor"] - 1,
                "window_latency_ms": 1e3 * latency,
            }
        )
    OUT.mkdir(parents=True, exist_ok=True)
    stem = args.name or "monitor_overhead" + ("_fetch" if args.env == "fetch" else "")
    (OUT / f"{stem}.json").write_text(json.dumps(rows, indent=2))
    columns = {
        "detector": lambda r: str(r["detector"]),
        "plain steps/s": lambda r: f"{r['plain_steps_per_s']:.1f}",
        "monitored steps/s": lambda r: f"{r['steps_per_s']:.1f}",
        "overhead": lambda r: f"{100 * r['overhead']:+.1f}%",
        "score latency (batch 1)": lambda r: f"{r['window_latency_ms']:.2f} ms",
    }
    table = "\n".join(markdown_table(columns, rows)) + "\n"
    (OUT / f"{stem}.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()

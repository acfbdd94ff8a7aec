"""Vectorised monitoring on Fetch: env steps/s of a ``SyncVectorEnv`` plain, with one
``RCNFMonitorWrapper`` per sub-env (a batch-1 call each), and with ``VectorRCNFMonitor`` (one batched
call for all sub-envs), in one run.

    python benchmarks/vector_monitor.py --detector runs/fetch/rcnf --num-envs 1 4 16 [--steps 200]

The three stacks are stepped with the same random actions in alternating blocks, so machine noise
hits them alike. Writes benchmarks/results/vector_monitor.{json,md}.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
from timing import markdown_table, time_blocks  # benchmarks/timing.py, beside this script

import rcnf_gym  # noqa: F401  (registers the ids)
from rcnf_gym.eval.evaluate import checkpoint_path
from rcnf_gym.wrappers import RCNFMonitorWrapper, VectorRCNFMonitor

OUT = Path(__file__).parent / "results"


def stacks(n: int, detector) -> dict[str, gym.vector.VectorEnv]:
    def plain():
        return gym.make("FetchPickPlace-v0", terminate_on_success=False)

    def monitored():
        return RCNFMonitorWrapper(plain(), detector)

    return {
        "no monitor": gym.vector.SyncVectorEnv([plain] * n),
        "per-env monitors": gym.vector.SyncVectorEnv([monitored] * n),
        "VectorRCNFMonitor": VectorRCNFMonitor(gym.vector.SyncVectorEnv([plain] * n), detector),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--detector", required=True)
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--steps", type=int, default=200, help="vector steps per stack")
    parser.add_argument("--block", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    import torch

    from rcnf_gym.detectors import load

    torch.set_num_threads(args.threads)
    detector = load(checkpoint_path(args.detector))
    rows = []
    for n in args.num_envs:
        envs = stacks(n, detector)
        rng = np.random.default_rng(n)
        actions = rng.uniform(-0.3, 0.3, (args.steps, n, 4)).astype(np.float32)
        per_step = time_blocks(
            {name: env.step for name, env in envs.items()},
            actions,
            args.block,
            before_block=lambda name, start, envs=envs: envs[name].reset(seed=start),
        )
        plain = n / per_step["no monitor"]
        for name, seconds in per_step.items():
            rate = n / seconds
            rows.append({"num_envs": n, "stack": name, "env_steps_per_s": rate, "relative": rate / plain})
        for env in envs.values():
            env.close()
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "vector_monitor.json").write_text(json.dumps(rows, indent=2))
    columns = {
        "sub-envs": lambda r: str(r["num_envs"]),
        "stack": lambda r: str(r["stack"]),
        "env steps/s": lambda r: f"{r['env_steps_per_s']:.0f}",
        "of plain": lambda r: f"{r['relative']:.2f}x",
    }
    table = "\n".join(markdown_table(columns, rows)) + "\n"
    (OUT / "vector_monitor.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()

"""Where a monitored step's extra time goes: the monitor's bookkeeping, the detector's call inside
the rollout against the same call in a tight loop and after the caches were flushed, and the
physics step itself.

    python benchmarks/monitor_cost.py --detector runs/demo/rcnf [--steps 300]

Steps the book scene (random actions) plain, with ``RCNFMonitorWrapper`` around the detector, and
with the wrapper around a stand-in that returns zeros (the monitor's own bookkeeping), in
alternating blocks; then times, inside a monitored rollout, the RC-NF detector's input preparation
(``detector.inputs``: checks, normalisation) and its scorer's call separately, and the scorer on the
same window in a tight loop and after touching 32 MB. Writes benchmarks/results/monitor_cost.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from timing import markdown_table, time_blocks  # benchmarks/timing.py, beside this script

from rcnf_gym.eval.evaluate import checkpoint_path
from rcnf_gym.wrappers import RCNFMonitorWrapper

OUT = Path(__file__).parent / "results"


class ZeroScores:
    """The detector's attributes, but every window scores 0: what the monitor costs without it."""

    def __init__(self, detector: Any) -> None:
        self._detector = detector

    def __getattr__(self, name: str) -> Any:
        return getattr(self._detector, name)

    def score(self, batch: dict) -> np.ndarray:
        return np.zeros(len(batch["task"]))


def _median_ms(times: list[float]) -> float:
    return float(np.median(times)) * 1e3


def inside_rollout(env: RCNFMonitorWrapper, detector: Any, actions: np.ndarray) -> dict[str, float]:
    """Median ms of ``detector.inputs`` and of the scorer's call inside a monitored rollout, and of
    the scorer on the last window in a tight loop and after touching 32 MB."""
    scorer, original = detector.scorer(1), detector.score
    prepare, call = [], []

    def timed(batch: dict) -> np.ndarray:
        t0 = time.perf_counter()
        x, s, tau = detector.inputs(batch)
        t1 = time.perf_counter()
        scores = scorer(x, s, tau)
        call.append(time.perf_counter() - t1)
        prepare.append(t1 - t0)
        return scores.double().numpy()

    detector.score = timed
    try:
        env.reset(seed=1)
        for action in actions:
            env.step(action)
    finally:
        detector.score = original
    x, s, tau = detector.inputs(env.core.batch([env.episode]))
    hot, cold = [], []
    junk = np.ones(8_000_000, dtype=np.float32)
    for _ in range(200):
        t0 = time.perf_counter()
        scorer(x, s, tau)
        hot.append(time.perf_counter() - t0)
    for _ in range(50):
        junk += 1.0
        t0 = time.perf_counter()
        scorer(x, s, tau)
        cold.append(time.perf_counter() - t0)
    return {
        "inputs_in_rollout_ms": _median_ms(prepare),
        "scorer_in_rollout_ms": _median_ms(call),
        "scorer_tight_loop_ms": _median_ms(hot),
        "scorer_after_32mb_ms": _median_ms(cold),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--detector", required=True, help="an RC-NF checkpoint (its run folder or model.pt)")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--block", type=int, default=20)
    args = parser.parse_args()
    import torch

    from rcnf_gym.detectors import load
    from rcnf_gym.envs.libero_env import LiberoEnv

    torch.set_num_threads(1)
    detector = load(checkpoint_path(args.detector))
    base = LiberoEnv(task=5, horizon=None)
    monitored = RCNFMonitorWrapper(base, detector)
    envs = {
        "no monitor": base,
        "monitor": monitored,
        "bookkeeping only": RCNFMonitorWrapper(base, ZeroScores(detector)),
    }
    actions = (
        np.random.default_rng(0).uniform(-0.3, 0.3, (args.steps, *base.action_space.shape)).astype(np.float32)
    )
    per_step = time_blocks(
        {name: env.step for name, env in envs.items()},
        actions,
        args.block,
        before_block=lambda name, start: envs[name].reset(seed=start),
    )
    inside = inside_rollout(monitored, detector, actions[:200])
    rows = [
        {
            "what": f"step, {name}",
            "ms": 1e3 * per_step[name],
            "vs plain": per_step[name] / per_step["no monitor"] - 1,
        }
        for name in envs
    ]
    rows += [
        {"what": key.removesuffix("_ms").replace("_", " "), "ms": value} for key, value in inside.items()
    ]
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "monitor_cost.json").write_text(
        json.dumps({"detector": str(args.detector), "rows": rows}, indent=2)
    )
    columns = {
        "what": lambda r: r["what"],
        "ms": lambda r: f"{r['ms']:.2f}",
        "vs plain": lambda r: f"{100 * r['vs plain']:+.1f}%" if "vs plain" in r else "",
    }
    table = "\n".join(markdown_table(columns, rows)) + "\n"
    (OUT / "monitor_cost.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()

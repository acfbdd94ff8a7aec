"""Steps/s of LiberoEnv (geometry and segmentation points) against the raw LIBERO env, per task.

A task is a LIBERO-10 index or ``SUITE:K``, task K of one of LIBERO's suites (``libero_spatial:0``).

Both are stepped with the same random actions, in alternating blocks in one process so that
machine noise hits them alike; the figure that matters is the ratio. Also the mean reset time.

    python benchmarks/env_speed.py [--tasks 0 5 libero_spatial:0] [--steps 200]

Writes benchmarks/results/env_speed.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from timing import markdown_table, time_blocks  # benchmarks/timing.py, beside this script
from tqdm import tqdm

from rcnf_gym.envs.libero_env import NOOP_ACTION, LiberoEnv
from rcnf_gym.envs.libero_scene import load_init_states, make_raw_env
from rcnf_gym.envs.suites import suite_task
from rcnf_gym.envs.tasks import LIBERO10_TASKS, TaskSpec

OUT = Path(__file__).parent / "results"


def task_of(text: str) -> TaskSpec:
    """A LIBERO-10 index, or SUITE:K."""
    suite, _, k = text.rpartition(":")
    return suite_task(suite, int(k)) if suite else LIBERO10_TASKS[int(k)]


def bench_task(spec: TaskSpec, steps: int, block: int, resets: int) -> dict:
    index = spec.index
    raw = make_raw_env(spec, offscreen=False)
    raw.env.reset()
    raw.set_init_state(load_init_states(spec)[0])
    for _ in range(15):
        raw.step(NOOP_ACTION)
    geometry = LiberoEnv(task=spec.name, horizon=None)
    segmentation = LiberoEnv(task=spec.name, point_source="segmentation", horizon=None)
    for env in (geometry, segmentation):
        env.reset(seed=0, options={"init_state_id": 0})
    actions = np.random.default_rng(index).uniform(-0.3, 0.3, (steps, 7))
    per_step = time_blocks(
        {"raw": raw.step, "geometry": geometry.step, "segmentation": segmentation.step}, actions, block
    )
    t0 = time.perf_counter()
    for s in range(resets):
        geometry.reset(seed=s)
    reset_s = (time.perf_counter() - t0) / resets
    # the work LiberoEnv adds to a raw step (points, robot state, info), timed on its own: on a
    # shared machine this is steadier than the difference of two noisy step rates
    calls = 1000
    t0 = time.perf_counter()
    for _ in range(calls):
        geometry._read_state()  # positions brought up to the stepped state
        _, point_info = geometry._observe()
        geometry._info(False, point_info)
    added_s = (time.perf_counter() - t0) / calls
    for env in (raw, geometry, segmentation):
        env.close()
    return {
        "task": index,
        "suite": spec.suite,
        "raw_steps_per_s": 1 / per_step["raw"],
        "geometry_steps_per_s": 1 / per_step["geometry"],
        "segmentation_steps_per_s": 1 / per_step["segmentation"],
        "geometry_overhead": per_step["geometry"] / per_step["raw"] - 1,
        "segmentation_overhead": per_step["segmentation"] / per_step["raw"] - 1,
        "reset_s": reset_s,
        "added_ms_per_step": 1e3 * added_s,
        "added_share_of_raw_step": added_s / per_step["raw"],
    }


def to_markdown(rows: list[dict]) -> str:
    columns = {
        "task": lambda r: str(r["task"]),
        "suite": lambda r: r.get("suite", "libero_10"),
        "raw LIBERO steps/s": lambda r: f"{r['raw_steps_per_s']:.1f}",
        "geometry steps/s": lambda r: f"{r['geometry_steps_per_s']:.1f}",
        "geometry overhead": lambda r: f"{100 * r['geometry_overhead']:+.1f}%",
        "added work per step": lambda r: (
            f"{r['added_ms_per_step']:.2f} ms ({100 * r['added_share_of_raw_step']:.1f}%)"
        ),
        "segmentation steps/s": lambda r: f"{r['segmentation_steps_per_s']:.1f}",
        "segmentation overhead": lambda r: f"{100 * r['segmentation_overhead']:+.1f}%",
        "reset s": lambda r: f"{r['reset_s']:.3f}",
    }
    return "\n".join(markdown_table(columns, rows)) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tasks", type=task_of, nargs="*", default=list(LIBERO10_TASKS))
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--block", type=int, default=25)
    parser.add_argument("--resets", type=int, default=10)
    args = parser.parse_args()
    rows = [
        bench_task(spec, args.steps, args.block, args.resets)
        for spec in tqdm(args.tasks, desc="tasks", unit="task")
    ]
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "env_speed.json").write_text(json.dumps(rows, indent=2))
    table = to_markdown(rows)
    (OUT / "env_speed.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()

"""Demonstration collection: episodes per minute with 1 and 2 workers, against raw env stepping.

The same jobs (``--episodes`` per task, demo seeds) are collected into a fresh file with 1 worker
and with 2 workers. Then the 1-worker file's actions are replayed on the raw LIBERO env (no
points, no expert, no recording, no HDF5), one scene per task as collection builds it: the ratio
collection time / raw time says what the collection pipeline costs on top of the physics. Both
figures come from the same run, so machine noise hits them alike.

    python benchmarks/collect_speed.py [--tasks 5 2 0] [--episodes 4]

Writes benchmarks/results/collect_speed.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from timing import markdown_table  # benchmarks/timing.py, beside this script
from tqdm import tqdm

from rcnf_gym.data.collect import collect, demo_jobs
from rcnf_gym.data.episodes import iter_episodes
from rcnf_gym.envs.libero_env import NOOP_ACTION
from rcnf_gym.envs.libero_scene import load_init_states, make_raw_env
from rcnf_gym.envs.tasks import ALL_TASKS

OUT = Path(__file__).parent / "results"
SETTLE_STEPS = 15  # LiberoEnv's no-op steps after each reset


def time_collection(jobs, workers: int, workdir: Path) -> tuple[float, Path]:
    out = workdir / f"demos_w{workers}.h5"
    t0 = time.perf_counter()
    report = collect(jobs, out, workers=workers, progress=False)
    seconds = time.perf_counter() - t0
    if report["failures"]:
        print(f"note: {len(report['failures'])} failed episodes with {workers} worker(s)")
    return seconds, out


def time_raw_replay(demos: Path) -> tuple[float, int]:
    """Seconds to build each task's raw scene once and replay every episode's actions on it."""
    by_task: dict[int, list[dict]] = {}
    for _, episode in iter_episodes(demos, keys=["actions"]):
        by_task.setdefault(int(episode["attrs"]["task_index"]), []).append(episode)
    seconds, steps = 0.0, 0
    for task, episodes in by_task.items():
        spec = ALL_TASKS[task]
        t0 = time.perf_counter()
        raw = make_raw_env(spec, offscreen=False)
        init_states = load_init_states(spec)
        for episode in episodes:
            raw.env.reset()
            raw.set_init_state(init_states[int(episode["attrs"]["init_state_id"])])
            for _ in range(SETTLE_STEPS):
                raw.step(NOOP_ACTION)
            for action in episode["actions"]:
                raw.step(action)
            steps += len(episode["actions"])
        seconds += time.perf_counter() - t0
        raw.close()
    return seconds, steps


def to_markdown(row: dict) -> str:
    rate = row["episodes_per_min"]
    columns = {
        "tasks": lambda r: " ".join(map(str, r["tasks"])),
        "episodes": lambda r: str(r["episodes"]),
        "steps": lambda r: str(r["steps"]),
        "1 worker ep/min": lambda r: f"{rate[1]:.1f}",
        "2 workers ep/min": lambda r: f"{rate[2]:.1f}",
        "speed-up": lambda r: f"{rate[2] / rate[1]:.2f}x",
        "raw replay s": lambda r: f"{r['raw_seconds']:.1f}",
        "collection / raw (1 worker)": lambda r: f"{r['collection_over_raw']:.2f}",
    }
    return "\n".join(markdown_table(columns, [row])) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tasks", type=int, nargs="*", default=[5, 2, 0])
    parser.add_argument("--episodes", type=int, default=4, help="episodes per task")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    jobs = demo_jobs(args.tasks, args.episodes)
    with tempfile.TemporaryDirectory(prefix="collect_speed_") as tmp:
        seconds = {}
        for workers in tqdm((1, 2), desc="collections", unit="run"):
            seconds[workers], out = time_collection(jobs, workers, Path(tmp))
            if workers == 1:
                demos = out
        raw_seconds, steps = time_raw_replay(demos)
    row = {
        "tasks": args.tasks,
        "episodes": len(jobs),
        "steps": steps,
        "cores": os.cpu_count(),
        "seconds": seconds,
        "episodes_per_min": {w: 60 * len(jobs) / s for w, s in seconds.items()},
        "raw_seconds": raw_seconds,
        "collection_over_raw": seconds[1] / raw_seconds,
        "load_average": os.getloadavg(),
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "collect_speed.json").write_text(json.dumps(row, indent=2))
    table = to_markdown(row)
    (OUT / "collect_speed.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()

"""Evaluation throughput (episodes/min) in this process, on 2 local worker processes and on Ray.

    python benchmarks/eval_throughput.py [--episodes 40 --length 250] [--benchmark F --detectors D ...]
                                         [--live --live-tasks 0,1] [--repeats 2]

Offline: ``evaluate`` of one benchmark file (no score cache) by one detector, with
``--backend local`` (1 worker: this process, one torch thread), ``--backend local --workers 2``
and ``--backend ray --workers 2`` (a local Ray instance with 2 CPUs). By default the file holds
``--episodes`` synthetic episodes of ``--length`` frames (64 points, the real shapes) over ten tasks
and the detector is a full-size RC-NF (T = 12, K = 12; untrained, its ActNorms data-initialised:
scoring costs the same as a trained one's); ``--benchmark``/``--detectors`` take real ones.
``cold`` is the first evaluation on a fresh backend (worker start-up, torch import, detector load
and tracing included, and for Ray ``ray.init``), ``warm`` the best of ``--repeats`` more on the
same backend (workers keep a detector they already hold; in this process ``evaluate`` loads and
traces it again each time, as it does for every run). The backends take turns within each round.
Every run's results are checked equal to the first one's.

``--live`` adds ``evaluate --live``: the ``build-benchmark`` jobs of ``--live-tasks`` (one episode
per task and anomaly, scripted experts, real LIBERO scenes), one sub-env per task; locally the
tasks run one after another, on 2 workers or Ray two at a time. Writes
benchmarks/results/eval_throughput.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from timing import markdown_table  # benchmarks/timing.py, beside this script

OUT = Path(__file__).parent / "results"
TASKS = [f"task_{i}" for i in range(10)]


def fake_benchmark(path: Path, episodes: int, length: int, seed: int = 0) -> None:
    """Synthetic episodes in the benchmark layout: smooth point tracks, two per task (k // 2 % 10),
    the second of each pair with slippage."""
    from rcnf_gym.data.episodes import write_episode_file

    rng = np.random.default_rng(seed)
    out = []
    for k in range(episodes):
        points = np.clip(
            rng.uniform(-0.5, 0.5, (1, 64, 2)) + np.cumsum(rng.normal(0, 0.01, (length, 64, 2)), 0), -1, 1
        )
        ep = {
            "actions": rng.uniform(-1, 1, (length, 7)).astype(np.float32),
            "robot_state": rng.normal(size=(length, 16)).astype(np.float32),
            "points": points.astype(np.float32),
            "object_poses": rng.normal(size=(length, 2, 7)),
            "object_names": ["a", "b"],
            "phase": ["move"] * length,
            "is_success": np.arange(length) > length - 3,
            "attrs": {
                "task_index": (k // 2) % 10,
                "task_name": TASKS[(k // 2) % 10],
                "prompt": TASKS[(k // 2) % 10],
                "init_state_id": 40 + k,
                "seed": k,
                "split": "test",
                "success": True,
                "reason": "",
            },
        }
        if k % 2:
            t = length // 2
            ep["points"][t:] += 0.3
            ep["anomaly_label"] = (np.arange(length) >= t).astype(np.int8)
            ep["attrs"].update(anomaly_type="slippage", t_anomaly=t, anomaly_params={})
        out.append((f"ep{k:03d}", ep))
    write_episode_file(path, out, {"benchmark": "LIBERO-Anomaly-10"})


def full_size_rcnf(tasks: list[str], path: Path) -> Path:
    """The default RC-NF for ``tasks``, ActNorms initialised on random data, thresholds set."""
    import torch

    from rcnf_gym.detectors.rcnf.config import RCNFConfig
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector
    from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary
    from rcnf_gym.detectors.rcnf.inputs import StateNorm

    cfg = RCNFConfig()
    det = RCNFDetector(cfg).build(TaskVocabulary.build(tasks, dim=cfg.window), StateNorm.identity())
    rng = np.random.default_rng(1)
    batch = {
        "points": rng.uniform(-1, 1, (64, cfg.window, cfg.num_points, 2)).astype(np.float32),
        "robot_state": rng.normal(size=(64, cfg.window, 16)).astype(np.float32),
        "task": [tasks[i % len(tasks)] for i in range(64)],
    }
    with torch.no_grad():
        det.model.train()(*det.inputs(batch))
    det.invalidate()
    det.thresholds = {t: float(np.median(det.score(batch))) for t in tasks}
    return det.save(path)


def _backends():
    from rcnf_gym.eval.backends import make_backend

    return {
        "local, 1 worker (this process)": lambda: make_backend("local", workers=1),
        "local, 2 workers": lambda: make_backend("local", workers=2),
        "ray, 2 workers (local instance)": lambda: make_backend("ray", workers=2),
    }


def measure(run, n_episodes: int, repeats: int) -> list[dict]:
    """``run(backend, out_dir) -> results`` on each backend: cold, then ``repeats`` warm rounds.

    The backends start together and take turns within each round, so that load from other jobs
    on the machine hits them alike.
    """
    backends, start = {}, {}
    for name, make in _backends().items():
        t0 = time.perf_counter()
        backends[name] = make()
        start[name] = time.perf_counter() - t0
    seconds: dict[str, list[float]] = {name: [] for name in backends}
    reference = None
    with tempfile.TemporaryDirectory() as tmp:
        try:
            for k in range(1 + repeats):
                for name, backend in backends.items():
                    t = time.perf_counter()
                    results = run(backend, Path(tmp) / f"{len(seconds[name])}-{name[:5]}")
                    seconds[name].append(time.perf_counter() - t)
                    reference = results if reference is None else reference
                    np.testing.assert_equal(results, reference)  # the same table on every backend
                    print(f"round {k}: {name}: {seconds[name][-1]:.1f} s", flush=True)
        finally:
            for backend in backends.values():
                backend.close()
    rows = []
    for name, times in seconds.items():
        cold, warm = start[name] + times[0], (min(times[1:]) if repeats else None)
        rows.append(
            {
                "backend": name,
                "episodes": n_episodes,
                "start_s": start[name],
                "cold_s": cold,
                "warm_s": warm,
                "warm_all_s": times[1:],
                "cold_episodes_per_min": 60 * n_episodes / cold,
                "warm_episodes_per_min": None if warm is None else 60 * n_episodes / warm,
            }
        )
    return rows


def _table(title: str, rows: list[dict]) -> list[str]:
    key = "warm_episodes_per_min" if rows[0]["warm_episodes_per_min"] else "cold_episodes_per_min"
    columns = {
        "backend": lambda r: str(r["backend"]),
        "episodes": lambda r: str(r["episodes"]),
        "start-up": lambda r: f"{r['start_s']:.1f} s",
        "cold: episodes/min": lambda r: f"{r['cold_episodes_per_min']:.1f}",
        "warm: episodes/min": lambda r: (
            "-" if r["warm_episodes_per_min"] is None else f"{r['warm_episodes_per_min']:.1f}"
        ),
        f"speed-up ({key[:4]})": lambda r: f"{r[key] / rows[0][key]:.2f}x",
    }
    return [f"**{title}**", "", *markdown_table(columns, rows), ""]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=40, help="synthetic benchmark episodes")
    parser.add_argument("--length", type=int, default=250, help="frames per synthetic episode")
    parser.add_argument("--benchmark", default=None, help="a real benchmark file instead")
    parser.add_argument("--detectors", nargs="+", default=None, help="with --benchmark: run dirs")
    parser.add_argument("--repeats", type=int, default=2, help="warm runs per backend")
    parser.add_argument("--live", action="store_true", help="also time evaluate --live")
    parser.add_argument("--live-tasks", default="0,1", help="tasks of the live jobs")
    parser.add_argument("--live-repeats", type=int, default=0, help="warm live runs per backend")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from rcnf_gym.data.episodes import episode_index
    from rcnf_gym.eval.evaluate import evaluate

    torch.set_num_threads(1)  # the in-process run gets one core, like each worker
    report = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.benchmark:
            bench, detectors = Path(args.benchmark), args.detectors
        else:
            bench = tmp / "bench.h5"
            fake_benchmark(bench, args.episodes, args.length)
            detectors = [full_size_rcnf(TASKS, tmp / "rcnf" / "model.pt").parent]
        n = len(episode_index(bench))
        frames = sum(int(a.get("length", 0)) for a in episode_index(bench).values())
        report["offline"] = {
            "benchmark": str(bench) if args.benchmark else f"synthetic: {n} episodes x {args.length} frames",
            "frames": frames,
            "detectors": [str(d) for d in detectors] if args.benchmark else ["rcnf (full size, untrained)"],
            "load_1min": os.getloadavg()[0],
            "rows": measure(
                lambda backend, out: evaluate(
                    bench, detectors, out, progress=False, cache=None, backend=backend
                ),
                n,
                args.repeats,
            ),
        }
        if args.live:
            from rcnf_gym.data.benchmark import benchmark_jobs
            from rcnf_gym.data.collect import ALL_TASKS, parse_tasks
            from rcnf_gym.detectors import load
            from rcnf_gym.eval.live import evaluate_live

            tasks = parse_tasks(args.live_tasks)
            jobs = benchmark_jobs(tasks, 1)
            names = [t.name for t in ALL_TASKS]
            live_det = {"rcnf": load(full_size_rcnf(names, tmp / "rcnf_live" / "model.pt"))}
            report["live"] = {
                "tasks": tasks,
                "jobs": len(jobs),
                "load_1min": os.getloadavg()[0],
                "rows": measure(
                    lambda backend, out: evaluate_live(
                        live_det, out, jobs=jobs, num_envs=1, progress=False, backend=backend
                    ),
                    len(jobs),
                    args.live_repeats,
                ),
            }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "eval_throughput.json").write_text(json.dumps(report, indent=2))
    off = report["offline"]
    lines = _table(f"Offline evaluation ({off['benchmark']}, {off['frames']} frames, one RC-NF)", off["rows"])
    if "live" in report:
        live = report["live"]
        lines += _table(
            f"Live evaluation (tasks {live['tasks']}, {live['jobs']} jobs, one sub-env per task, one RC-NF)",
            live["rows"],
        )
    table = "\n".join(lines)
    (OUT / "eval_throughput.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()

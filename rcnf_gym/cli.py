"""``rcnf-gym`` command line: one subcommand per job (rollout, ...)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path


def _rollout(args: argparse.Namespace) -> int:
    """Roll out one LIBERO-10 task with zero or random actions and print what the env returns."""
    import numpy as np

    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=args.task, point_source=args.point_source)
    rng = np.random.default_rng(args.seed)
    obs, info = env.reset(seed=args.seed)
    print(f"task {info['task_index']}: {info['task_prompt']!r} (init state {info['init_state_id']})")
    print(f"obs: robot_state {obs['robot_state'].shape}, points {obs['points'].shape}")
    for step in range(args.steps):
        action = rng.uniform(-1, 1, 7) if args.actions == "random" else np.zeros(7)
        obs, reward, terminated, truncated, info = env.step(action)
        if step % max(1, args.steps // 5) == 0 or terminated or truncated:
            eef = obs["robot_state"][9:12]
            book = {k: np.round(v[:3], 3).tolist() for k, v in info["object_poses"].items()}
            print(
                f"step {step:4d} reward {reward} success {info['is_success']} eef {np.round(eef, 3).tolist()} objects {book}"
            )
        if terminated or truncated:
            break
    env.close()
    return 0


def _collect(args: argparse.Namespace) -> int:
    """Roll out the scripted experts and keep the successful episodes as demonstrations (HDF5)."""
    from rcnf_gym.data.collect import SPLITS, collect, demo_jobs, parse_tasks

    splits = list(SPLITS) if args.splits == "all" else [s.strip() for s in args.splits.split(",")]
    jobs = demo_jobs(parse_tasks(args.tasks), args.episodes, splits)
    env_kwargs = {"point_source": args.point_source, "num_points": args.num_points}
    report = collect(jobs, args.out, workers=args.workers, env_kwargs=env_kwargs)
    _print_collect_report(report, args.out)
    return 0


def _check_benchmark_file(out: str, split: str, kind: str, suite: str = "paper") -> None:
    """Refuse to add one split's episodes, or one kind of benchmark's or suite's, to a file of
    another (a paper-suite file may grow into the extended suite: its episodes are a subset)."""
    from pathlib import Path

    from rcnf_gym.data.benchmark import benchmark_kind, benchmark_split, benchmark_suite

    if not Path(out).is_file():
        return
    existing_kind = benchmark_kind(out)
    if existing_kind != kind:
        raise SystemExit(
            f"{out!r} holds {existing_kind!r} episodes, not {kind!r}; pass another --out "
            f"(the wrong-task rollouts go to data/libero_wrong_task.h5 by default)"
        )
    existing = benchmark_split(out)
    if existing != split:
        raise SystemExit(
            f"{out!r} holds the {existing!r} split's episodes, not --split {split!r}'s; "
            f"pass another --out (e.g. data/libero_anomaly10_{split}.h5)"
        )
    existing_suite = benchmark_suite(out)
    if existing_suite != suite and not (existing_suite == "paper" and suite == "extended"):
        raise SystemExit(
            f"{out!r} holds the {existing_suite!r} suite's episodes, not {suite!r}'s; pass another --out"
        )


def _check_wrong_task_tasks(tasks: str) -> None:
    if tasks not in ("all", "5"):
        raise SystemExit(f"--wrong-task runs on the book task (5) only; got --tasks {tasks!r}")


def _benchmark_jobs(args: argparse.Namespace) -> list:
    """The ``build-benchmark`` jobs of ``--tasks --episodes --split --suite --anomalies``."""
    from rcnf_gym.data.benchmark import benchmark_jobs
    from rcnf_gym.data.collect import parse_tasks

    return benchmark_jobs(
        parse_tasks(args.tasks), args.episodes, split=args.split, suite=args.suite, anomalies=args.anomalies
    )


def _build_benchmark(args: argparse.Namespace) -> int:
    """Roll the experts under each anomaly on held-out init states: the LIBERO-Anomaly-10 file
    (--split val: the same anomalies on the validation init states, for tuning)."""
    from rcnf_gym.data.benchmark import LIBERO_ANOMALY_10
    from rcnf_gym.data.collect import collect

    if args.wrong_task:
        from rcnf_gym.data.wrong_task import WRONG_TASK_BENCHMARK, wrong_task_jobs

        _check_wrong_task_tasks(args.tasks)
        jobs, kind = wrong_task_jobs(args.episodes, split=args.split), WRONG_TASK_BENCHMARK
        args.out = args.out or "data/libero_wrong_task.h5"
        suite = "paper"
    else:
        jobs = _benchmark_jobs(args)
        kind = LIBERO_ANOMALY_10
        suite = ",".join(args.anomalies) if args.anomalies else args.suite
        default = "data/libero_anomaly10.h5" if suite == "paper" else f"data/libero_anomaly10_{args.suite}.h5"
        args.out = args.out or (default if not args.anomalies else "data/libero_anomaly10_custom.h5")
    _check_benchmark_file(args.out, args.split, kind, suite)
    env_kwargs = {"point_source": args.point_source, "num_points": args.num_points}
    report = collect(
        jobs,
        args.out,
        workers=args.workers,
        env_kwargs=env_kwargs,
        file_attrs={"benchmark": kind, "benchmark_split": args.split, "benchmark_suite": suite},
        keep_unverified=args.keep_unverified,
    )
    _print_collect_report(report, args.out)
    return 0


def _stats(args: argparse.Namespace) -> int:
    """Expert success per task and, for a benchmark file, the anomaly statistics (markdown)."""
    from rcnf_gym.data.stats import file_report, plot_t_anomaly

    report = file_report(args.file, by_task=args.by_task)
    print(report)
    if args.md:
        Path(args.md).parent.mkdir(parents=True, exist_ok=True)
        Path(args.md).write_text(report)
        print(f"wrote {args.md}")
    if args.plot:
        print(f"plot: {plot_t_anomaly(args.file, args.plot)}")
    return 0


def _show_episode(args: argparse.Namespace) -> int:
    """Plot one episode (object heights, gripper, phase, label) and optionally save rendered frames."""
    from rcnf_gym.eval.episode_plot import (
        load_episode,
        plot_episode,
        render_frames,
        save_frame_strip,
        save_gif,
    )

    name, episode = load_episode(args.file, args.episode)
    out = args.out or f"runs/episodes/{name}.png"
    print(f"plot: {plot_episode(name, episode, out)}")
    if args.frames or args.gif:
        frames = render_frames(episode, every=args.every)
        if args.frames:
            print(f"frames: {save_frame_strip(frames, args.frames)}")
        if args.gif:
            print(f"gif: {save_gif(frames, args.gif)}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    """Score a benchmark file (or, with --live, live rollouts) with each detector; print and write
    Table 1/2, per-episode stats, plots."""
    from rcnf_gym.eval.backends import make_backend

    backend = make_backend(args.backend, workers=args.workers, address=args.ray_address)
    with backend:
        if args.live:
            from rcnf_gym.data.collect import parse_tasks
            from rcnf_gym.eval.live import evaluate_live

            env_kwargs = {"point_source": args.point_source, "num_points": args.num_points}
            jobs = None
            if args.wrong_task:
                from rcnf_gym.data.wrong_task import wrong_task_jobs

                _check_wrong_task_tasks(args.tasks)
                jobs = wrong_task_jobs(args.episodes, split=args.split)
            elif args.suite != "paper" or args.anomalies:
                jobs = _benchmark_jobs(args)
            evaluate_live(
                args.detectors,
                args.out,
                jobs=jobs,
                tasks=parse_tasks(args.tasks),
                episodes=args.episodes,
                split=args.split,
                num_envs=args.num_envs,
                max_steps=args.max_steps,
                env_kwargs=env_kwargs,
                backend=backend,
                unverified=args.include_unverified,
            )
        else:
            from rcnf_gym.eval.evaluate import evaluate

            evaluate(
                args.benchmark,
                args.detectors,
                args.out,
                backend=backend,
                chunk_size=args.chunk_size,
                unverified=args.include_unverified,
            )
    print((Path(args.out) / "results.md").read_text())
    print(f"plots and results.json in {args.out}")
    return 0


def _combine(args: argparse.Namespace) -> int:
    """Combine trained detectors (one per task, e.g. `train --tasks K`) into one per-task detector."""
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.per_task import PerTaskDetector
    from rcnf_gym.eval.evaluate import checkpoint_path, detector_name

    members = {}
    for run in args.detectors:
        name = detector_name(run)  # its run directory; the whole path where two share one
        members[str(checkpoint_path(run).parent) if name in members else name] = load(checkpoint_path(run))
    det = PerTaskDetector(members)
    out = det.save(checkpoint_path(args.out))
    print(f"{len(det.tasks)} tasks from {len(members)} detectors -> {out}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    """The whole pipeline, small: book-task demos, brief RC-NF training, three anomalies, the table."""
    from rcnf_gym.demo import run_demo

    run_demo(args.out, epochs=args.epochs, workers=args.workers, suite=args.suite)
    return 0


def _print_collect_report(report: dict, out) -> None:
    failures = report["failures"]
    if report.get("verification"):
        from rcnf_gym.data.verification import rates_table

        print("verified injections (the anomaly did what it says), recorded in the file:")
        print(rates_table(report["verification"]))
    print(
        f"{report['kept']} episodes in {out} ({report['ran']} run now, {len(failures)} failed of {report['jobs']})"
    )
    for f in failures:
        print(
            f"  failed: task {f['task_index']} init state {f['init_state_id']} seed {f['seed']}: {f['reason']}"
        )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rcnf-gym", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("rollout", help=_rollout.__doc__)
    p.add_argument(
        "--task", default="5", help="index 0-9, LIBERO task name or prompt (default: 5, the book task)"
    )
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--actions", choices=("zero", "random"), default="random")
    p.add_argument("--point-source", choices=("geometry", "segmentation"), default="geometry")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_rollout)

    p = sub.add_parser("collect", help=_collect.__doc__)
    p.add_argument("--tasks", default="all", help="'all', 'all+variants', or indices/names, comma-separated")
    p.add_argument("--episodes", type=int, default=50, help="episodes per task")
    p.add_argument(
        "--splits",
        default="all",
        help="init-state splits to cycle through: 'all' (ids 0-49) or names from train,val,calib1,calib2,test",
    )
    p.add_argument("--out", default="data/libero10_demos.h5")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--point-source", choices=("geometry", "segmentation"), default="geometry")
    p.add_argument("--num-points", type=int, default=64)
    p.set_defaults(func=_collect)

    p = sub.add_parser("build-benchmark", help=_build_benchmark.__doc__)
    p.add_argument("--tasks", default="all")
    p.add_argument("--episodes", type=int, default=10, help="episodes per task and anomaly (and compartment)")
    p.add_argument(
        "--split",
        choices=("test", "val"),
        default="test",
        help="test: init states 40-49 (the benchmark); val: 30-33, for tuning (write it to its own --out)",
    )
    p.add_argument(
        "--suite",
        choices=("paper", "extended"),
        default="paper",
        help="paper: the paper's three families; extended: plus freeze, push, relocate, fixture_change "
        "where they apply (default out: data/libero_anomaly10_extended.h5)",
    )
    p.add_argument(
        "--anomalies",
        nargs="+",
        default=None,
        metavar="NAME|module:Class",
        help="instead of --suite: these anomalies (registered names or module:Class paths), each on the "
        "tasks where it applies",
    )
    p.add_argument(
        "--keep-unverified",
        action="store_true",
        help="keep anomalous episodes whose outcome check failed (flagged in anomaly_outcome)",
    )
    p.add_argument(
        "--wrong-task",
        action="store_true",
        help="instead: the book task with the variant tasks' experts driving (to data/libero_wrong_task.h5)",
    )
    p.add_argument(
        "--out",
        default=None,
        help="default data/libero_anomaly10.h5 (--wrong-task: data/libero_wrong_task.h5)",
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--point-source", choices=("geometry", "segmentation"), default="geometry")
    p.add_argument("--num-points", type=int, default=64)
    p.set_defaults(func=_build_benchmark)

    p = sub.add_parser("evaluate", help=_evaluate.__doc__)
    p.add_argument("--benchmark", default="data/libero_anomaly10.h5")
    p.add_argument(
        "--detectors", nargs="+", required=True, help="run directories (with model.pt) or checkpoint files"
    )
    p.add_argument("--out", default="runs/eval")
    p.add_argument(
        "--include-unverified",
        action="store_true",
        help="also count anomalous episodes whose anomaly's outcome check failed (left out by default)",
    )
    dist = p.add_argument_group(
        "backend", "where scoring (offline) or the tasks' rollouts (--live) run; results are the same"
    )
    dist.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: this process, or --workers processes; ray: Ray tasks (pip install 'rcnf-gym[ray]')",
    )
    dist.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local: worker processes (default 1: this process); ray: tasks in flight (default: all "
        "the cluster's CPUs; also the CPUs of a local instance started here)",
    )
    dist.add_argument(
        "--ray-address",
        default=None,
        help="ray.init address: 'auto' (the cluster `ray start` runs), HOST:6379 or ray://HOST:10001; "
        "default: a running local cluster, else a new local instance",
    )
    dist.add_argument(
        "--chunk-size", type=int, default=None, help="offline: episodes per unit (default ~4 units a worker)"
    )
    live = p.add_argument_group(
        "live", "--live: roll the build-benchmark jobs out in a vector env instead of reading --benchmark"
    )
    live.add_argument("--live", action="store_true", help="evaluate on live rollouts (scripted experts)")
    live.add_argument("--num-envs", type=int, default=2, help="sub-envs per task (AsyncVectorEnv, spawned)")
    live.add_argument("--tasks", default="all", help="as build-benchmark: 'all' or indices/names")
    live.add_argument("--episodes", type=int, default=10, help="as build-benchmark: per task and anomaly")
    live.add_argument("--split", choices=("test", "val"), default="test", help="as build-benchmark")
    live.add_argument("--suite", choices=("paper", "extended"), default="paper", help="as build-benchmark")
    live.add_argument(
        "--anomalies", nargs="+", default=None, metavar="NAME|module:Class", help="as build-benchmark"
    )
    live.add_argument(
        "--wrong-task",
        action="store_true",
        help="as build-benchmark --wrong-task: the book task with the variant tasks' experts driving",
    )
    live.add_argument("--max-steps", type=int, default=520, help="actions per episode at most")
    live.add_argument("--point-source", choices=("geometry", "segmentation"), default="geometry")
    live.add_argument("--num-points", type=int, default=64)
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("demo", help=_demo.__doc__)
    p.add_argument("--out", default="runs/demo")
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--suite",
        choices=("paper", "extended"),
        default="paper",
        help="extended: also the extended families on the book task, and Mahalanobis and kNN beside RC-NF",
    )
    p.set_defaults(func=_demo)

    p = sub.add_parser("stats", help=_stats.__doc__)
    p.add_argument("file", help="a demonstrations or benchmark HDF5 file")
    p.add_argument("--by-task", action="store_true", help="also break the anomaly table down by task")
    p.add_argument("--md", default=None, help="also write the report to this markdown file")
    p.add_argument("--plot", default=None, help="save a t_anomaly histogram (PNG) here")
    p.set_defaults(func=_stats)

    p = sub.add_parser("show-episode", help=_show_episode.__doc__)
    p.add_argument("file")
    p.add_argument("--episode", default="0", help="position in the file or group name")
    p.add_argument("--out", default=None, help="plot path (default runs/episodes/<name>.png)")
    p.add_argument("--frames", default=None, help="save a frame strip PNG here (renders the scene)")
    p.add_argument("--gif", default=None, help="save an agentview GIF here (renders the scene)")
    p.add_argument("--every", type=int, default=10, help="render every k-th frame")
    p.set_defaults(func=_show_episode)

    from rcnf_gym.detectors.rcnf.cli import add_calibrate_parser, add_reference_parser, add_train_parser

    add_train_parser(sub)
    add_calibrate_parser(sub)
    add_reference_parser(sub)
    from rcnf_gym.detectors.baseline_cli import add_train_baseline_parser

    add_train_baseline_parser(sub)
    p = sub.add_parser("combine", help=_combine.__doc__, description=_combine.__doc__)
    p.add_argument("--detectors", nargs="+", required=True, help="run directories (with model.pt) or files")
    p.add_argument("--out", type=Path, required=True, help="run directory (writes OUT/model.pt) or .pt file")
    p.set_defaults(func=_combine)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; errors propagate (the Python entry point, what tests call)."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


USER_ERRORS = (FileNotFoundError, ValueError, KeyError)
"""what bad input raises (a missing or corrupt file, a wrong value or shape, an unknown task)"""


def run(argv: Sequence[str] | None = None) -> int:
    """The ``rcnf-gym`` console command: :func:`main`, with bad input reported as one line
    ``rcnf-gym: error: ...`` and exit status 2 instead of a traceback (``RCNF_GYM_TRACEBACK=1``
    shows it). Bugs still raise.

    >>> run(["evaluate", "--benchmark", "no-such.h5", "--detectors", "no-such-run"])
    2
    """
    import os

    try:
        return main(argv)
    except USER_ERRORS as err:
        if os.environ.get("RCNF_GYM_TRACEBACK"):
            raise
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"rcnf-gym: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(run())

"""``rcnf-gym collect``, ``build-benchmark``, ``stats``, ``show-episode`` and ``rollout``: making
and looking at episode files. Heavy imports happen inside the commands.

>>> from rcnf_gym.cli import build_parser
>>> args = build_parser().parse_args(["collect", "--tasks", "5", "--episodes", "2"])
>>> args.tasks, args.episodes, args.workers, args.out  # out: the default file, set when it runs
('5', 2, 2, None)
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rcnf_gym.cli.common import (
    add_env_arguments,
    add_progress,
    add_workers,
    deprecated,
    expert_tasks_of,
    nonempty,
    output_file,
    positive_int,
    print_collect_report,
    refuse_unless,
    set_flags,
    tasks_of,
)
from rcnf_gym.errors import BadValueError, ConflictingOptionsError

DEFAULT_DEMOS = "data/libero10_demos.h5"
DEFAULT_BENCHMARK = "data/libero_anomaly10.h5"
DEFAULT_WRONG_TASK = "data/libero_wrong_task.h5"


# ----------------------------------------------------------------------------- collect
def run_collect(args: argparse.Namespace) -> int:
    """Roll out the scripted experts (--policy: a trained policy) and keep the successful episodes
    as demonstrations (HDF5)."""
    from rcnf_gym.data.collect import collect, demo_jobs
    from rcnf_gym.data.episodes import DEMONSTRATIONS, check_append_compatible

    if args.splits is not None:
        deprecated("collect --splits", "--split (the same values)")
        if args.split is not None:
            raise ConflictingOptionsError("--split and its deprecated alias --splits: give one")
        args.split = args.splits
    splits = demo_splits(args.split or "all")
    tasks = tasks_of(args.tasks) if args.policy is not None else expert_tasks_of(args.tasks)
    if args.out is None:
        args.out = DEFAULT_DEMOS if args.policy is None else DEFAULT_POLICY_DEMOS
    output_file(args.out)
    if args.policy is None:
        _refuse_policy_episodes(args.out)
    check_append_compatible(
        args.out, kind=DEMONSTRATIONS, num_points=args.num_points, point_source=args.point_source
    )
    jobs = demo_jobs(tasks, args.episodes, splits)
    env_kwargs = {"point_source": args.point_source, "num_points": args.num_points}
    if args.policy is not None:
        from rcnf_gym.data.policy_rollouts import collect_policy_demos

        report = collect_policy_demos(
            args.policy, args.out, jobs, args.workers, env_kwargs, not args.no_progress
        )
    else:
        report = collect(
            jobs, args.out, workers=args.workers, env_kwargs=env_kwargs, progress=not args.no_progress
        )
    print_collect_report(report, args.out)
    return 0


DEFAULT_POLICY_DEMOS = "data/policy_demos.h5"


def _refuse_policy_episodes(out: str) -> None:
    """The experts' demonstrations do not go into a file of a trained policy's episodes."""
    from rcnf_gym.data.episodes import file_attrs
    from rcnf_gym.errors import WrongFileKindError

    if Path(out).is_file() and "policy_sha256" in file_attrs(out):
        raise WrongFileKindError(out, "a trained policy's episodes", "the experts'; write to another --out")


def demo_splits(spec: str) -> list[str]:
    """The init-state splits of ``collect --split``: ``all`` or names, comma-separated.

    >>> demo_splits("calib1,calib2"), len(demo_splits("all"))
    (['calib1', 'calib2'], 5)
    """
    from rcnf_gym.data.collect import SPLITS

    if spec.strip() == "all":
        return list(SPLITS)
    names = [s.strip() for s in spec.split(",") if s.strip()]
    bad = [s for s in names if s not in SPLITS]
    if bad or not names:
        raise BadValueError("--split", spec, f"'all' or names from {', '.join(SPLITS)}, comma-separated")
    return names


def add_collect_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "collect",
        help="1. expert demonstrations (successful episodes) to HDF5",
        description=run_collect.__doc__ + " Resumable: a killed run keeps its finished episodes; run "
        "it again to go on. Adding to an existing --out checks it holds demonstrations of the same points.",
    )
    p.add_argument(
        "--tasks",
        type=nonempty,
        default="all",
        help="'all', 'all+variants', 'fetch', or indices/names, comma-separated",
    )
    p.add_argument("--episodes", type=positive_int, default=50, help="episodes per task (default: 50)")
    p.add_argument(
        "--split",
        default=None,
        help="init-state split(s) the episodes start from, cycled: 'all' (ids 0-49, the default) or "
        "names from train,val,calib1,calib2,test, comma-separated",
    )
    p.add_argument("--splits", default=None, help=argparse.SUPPRESS)  # deprecated alias of --split
    p.add_argument(
        "--policy",
        default=None,
        metavar="RUN",
        help="a trained policy (`rcnf-gym train-policy`) drives instead of the experts: its own successes "
        "as demonstrations, to train and calibrate detectors on (write them to their own --out)",
    )
    p.add_argument(
        "--out",
        default=None,
        help=f"demonstrations file (default: {DEFAULT_DEMOS}; --policy: {DEFAULT_POLICY_DEMOS})",
    )
    add_workers(p)
    add_env_arguments(p)
    add_progress(p)
    p.set_defaults(func=run_collect)
    return p


# ----------------------------------------------------------------------------- import-demos
DEFAULT_IMPORTED = "data/libero_human_demos.h5"


def run_import_demos(args: argparse.Namespace) -> int:
    """Import LIBERO's own demonstration files (one HDF5 a task, robomimic layout: data/demo_<k>/
    states, actions) as rcnf-gym demonstrations: every recorded state is set in the real scene and
    observed there (robot state, points, object poses), success is LIBERO's check after the last
    action, and splits come from a permutation seeded by --split-seed (train 30 : val 4 : calib1 3 :
    calib2 3). train, calibrate and evaluate then read --out as any demonstrations file."""
    from rcnf_gym.data.episodes import DEMONSTRATIONS, check_append_compatible
    from rcnf_gym.data.libero_import import import_libero_demos

    output_file(args.out)
    check_append_compatible(
        args.out, kind=DEMONSTRATIONS, num_points=args.num_points, point_source=args.point_source
    )
    env_kwargs = {"point_source": args.point_source, "num_points": args.num_points}
    report = import_libero_demos(args.files, args.out, env_kwargs, args.split_seed, not args.no_progress)
    print_collect_report(report, args.out)
    return 0


def add_import_demos_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "import-demos",
        help="1. LIBERO's demonstration files (robomimic HDF5) as demos",
        description=run_import_demos.__doc__ + " Resumable: a killed run keeps the demonstrations it "
        "finished; run it again to go on.",
    )
    p.add_argument(
        "files", nargs="+", metavar="FILE.hdf5", help="LIBERO demonstration files (<task>_demo.hdf5)"
    )
    p.add_argument(
        "--out", default=DEFAULT_IMPORTED, help=f"demonstrations file (default: {DEFAULT_IMPORTED})"
    )
    p.add_argument(
        "--split-seed",
        type=int,
        default=0,
        help="seed of the permutation the splits are cut from (default: 0)",
    )
    add_env_arguments(p)
    add_progress(p)
    p.set_defaults(func=run_import_demos)
    return p


# ----------------------------------------------------------------------------- build-benchmark
BENCHMARK_ONLY = ("suite", "anomalies")


def benchmark_jobs_of(args: argparse.Namespace) -> tuple[list, str, str]:
    """The jobs, kind and suite of ``--tasks --episodes --split --suite --anomalies --wrong-task``
    (what ``build-benchmark`` rolls out and ``evaluate --live`` rolls out live)."""
    if args.wrong_task:
        from rcnf_gym.data.wrong_task import WRONG_TASK_BENCHMARK, wrong_task_jobs

        refuse_unless(False, set_flags(args, BENCHMARK_ONLY), "without --wrong-task (it has its own jobs)")
        if args.tasks not in ("all", "5"):
            raise ConflictingOptionsError(
                f"--wrong-task runs on the book task (5) only; got --tasks {args.tasks!r} (leave --tasks out)"
            )
        return wrong_task_jobs(args.episodes, split=args.split), WRONG_TASK_BENCHMARK, "paper"
    from rcnf_gym.data.benchmark import LIBERO_ANOMALY_10, benchmark_jobs

    if args.anomalies and args.suite is not None:
        raise ConflictingOptionsError("--anomalies replaces --suite: give one of them")
    suite = args.suite or "paper"
    tasks = tasks_of(args.tasks) if getattr(args, "policy", None) else expert_tasks_of(args.tasks)
    jobs = benchmark_jobs(tasks, args.episodes, split=args.split, suite=suite, anomalies=args.anomalies)
    return jobs, LIBERO_ANOMALY_10, ",".join(args.anomalies) if args.anomalies else suite


def run_build_benchmark(args: argparse.Namespace) -> int:
    """Roll the experts under each anomaly on held-out init states: the LIBERO-Anomaly-10 file
    (--split val: the same anomalies on the validation init states, for tuning)."""
    from rcnf_gym.data.collect import collect
    from rcnf_gym.data.episodes import check_append_compatible

    if args.policy is not None:
        return run_policy_benchmark(args)
    if args.split == "calib":
        raise ConflictingOptionsError(
            "--split calib applies with --policy only (a policy's rollouts to calibrate on); use test or val"
        )
    jobs, kind, suite = benchmark_jobs_of(args)
    if args.out is None:
        if args.wrong_task:
            args.out = DEFAULT_WRONG_TASK
        elif args.anomalies:
            args.out = "data/libero_anomaly10_custom.h5"
        else:
            args.out = DEFAULT_BENCHMARK if suite == "paper" else f"data/libero_anomaly10_{suite}.h5"
    output_file(args.out)
    check_append_compatible(
        args.out,
        kind=kind,
        split=args.split,
        suite=suite,
        num_points=args.num_points,
        point_source=args.point_source,
    )
    env_kwargs = {"point_source": args.point_source, "num_points": args.num_points}
    report = collect(
        jobs,
        args.out,
        workers=args.workers,
        env_kwargs=env_kwargs,
        progress=not args.no_progress,
        file_attrs={"benchmark": kind, "benchmark_split": args.split, "benchmark_suite": suite},
        keep_unverified=args.keep_unverified,
    )
    print_collect_report(report, args.out)
    return 0


def run_policy_benchmark(args: argparse.Namespace) -> int:
    """``build-benchmark --policy RUN``: the learned policy's own rollouts, no anomaly injected,
    each labelled success or failure by LIBERO's predicate (:mod:`rcnf_gym.data.policy_rollouts`)."""
    from rcnf_gym.data.policy_rollouts import collect_policy_rollouts, success_table

    refuse_unless(
        False,
        set_flags(args, ["suite", "anomalies", "wrong_task", "keep_unverified"]),
        "without --policy (a policy benchmark injects no anomaly)",
    )
    if args.out is None:
        args.out = f"data/policy_rollouts_{args.split}.h5"
    output_file(args.out)
    env_kwargs = {"point_source": args.point_source, "num_points": args.num_points}
    report = collect_policy_rollouts(
        args.policy,
        args.out,
        tasks_of(args.tasks),
        args.episodes,
        args.split,
        args.workers,
        env_kwargs,
        progress=not args.no_progress,
    )
    print_collect_report(report, args.out)
    print(f"the policy's success by LIBERO's predicate ({args.split} init states):")
    print(success_table(args.out))
    return 0


def add_benchmark_choice_arguments(
    p: argparse.ArgumentParser | Any, defaults: bool = True, tasks: bool = True, policy: bool = False
) -> None:
    """``--tasks --episodes --split --suite --anomalies --wrong-task``: which benchmark episodes
    (``build-benchmark``'s, and ``evaluate --live``'s, where ``defaults=False`` leaves them ``None``
    so that flags given without ``--live`` can be refused; ``tasks=False``: no ``--tasks``, for a
    command that has its own)."""
    if tasks:
        p.add_argument(
            "--tasks",
            type=nonempty,
            default="all" if defaults else None,
            help="'all' (default), 'fetch', or indices/names, comma-separated",
        )
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=10 if defaults else None,
        help="episodes per task and anomaly (and compartment) (default: 10)",
    )
    p.add_argument(
        "--split",
        choices=("test", "val", "calib") if policy else ("test", "val"),
        default="test" if defaults else None,
        help="init-state split the episodes start from: test (ids 40-49, the benchmark; default) or val "
        "(30-33, for tuning; write it to its own --out)"
        + ("; with --policy also calib (34-39)" if policy else ""),
    )
    p.add_argument(
        "--suite",
        choices=("paper", "extended"),
        default=None,
        help="paper (default): the paper's three families; extended: plus freeze, push, relocate, "
        "fixture_change where they apply (default out: data/libero_anomaly10_extended.h5)",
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
        "--wrong-task",
        action="store_true",
        help="instead: the book task with the variant tasks' experts driving (to data/libero_wrong_task.h5)",
    )


def add_build_benchmark_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "build-benchmark",
        help="2. anomalous and normal rollouts: the benchmark file",
        description=run_build_benchmark.__doc__ + " Resumable, as collect.",
    )
    add_benchmark_choice_arguments(p, policy=True)
    p.add_argument(
        "--keep-unverified",
        action="store_true",
        help="keep anomalous episodes whose outcome check failed (flagged in anomaly_outcome)",
    )
    p.add_argument(
        "--policy",
        default=None,
        metavar="RUN",
        help="instead of the experts under anomalies: this trained policy's own rollouts (`rcnf-gym "
        "train-policy`), no anomaly, each labelled success or failure (default out: "
        "data/policy_rollouts_SPLIT.h5; --split calib: init states 34-39, to calibrate on)",
    )
    p.add_argument(
        "--out",
        default=None,
        help=f"benchmark file (default: {DEFAULT_BENCHMARK}; --suite extended: "
        f"data/libero_anomaly10_extended.h5; --wrong-task: {DEFAULT_WRONG_TASK})",
    )
    add_workers(p)
    add_env_arguments(p)
    add_progress(p)
    p.set_defaults(func=run_build_benchmark)
    return p


# ----------------------------------------------------------------------------- stats, show-episode
def run_stats(args: argparse.Namespace) -> int:
    """Expert success per task and, for a benchmark file, the anomaly statistics (markdown)."""
    from rcnf_gym.data.stats import file_report, plot_t_anomaly

    output_file(args.md, "--md")
    output_file(args.plot, "--plot")
    report = file_report(args.file, by_task=args.by_task)
    print(report)
    if args.md:
        Path(args.md).parent.mkdir(parents=True, exist_ok=True)
        Path(args.md).write_text(report)
        print(f"wrote {args.md}")
    if args.plot:
        print(f"plot: {plot_t_anomaly(args.file, args.plot)}")
    return 0


def add_stats_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "stats",
        help="tool: success and anomaly statistics of an episode file",
        description=run_stats.__doc__,
    )
    p.add_argument("file", help="a demonstrations or benchmark HDF5 file")
    p.add_argument("--by-task", action="store_true", help="also break the anomaly table down by task")
    p.add_argument("--md", default=None, help="also write the report to this markdown file")
    p.add_argument("--plot", default=None, help="save a t_anomaly histogram (PNG) here")
    p.set_defaults(func=run_stats)
    return p


def run_show_episode(args: argparse.Namespace) -> int:
    """Plot one episode (object heights, gripper, phase, label) and optionally save rendered frames."""
    from rcnf_gym.eval.episode_plot import (
        load_episode,
        plot_episode,
        render_frames,
        save_frame_strip,
        save_gif,
    )

    refuse_unless(bool(args.frames or args.gif), set_flags(args, ["every"]), "with --frames or --gif")
    for flag, path in (("--out", args.out), ("--frames", args.frames), ("--gif", args.gif)):
        output_file(path, flag)
    name, episode = load_episode(args.file, args.episode)
    out = args.out or f"runs/episodes/{name}.png"
    output_file(out)
    print(f"plot: {plot_episode(name, episode, out)}")
    if args.frames or args.gif:
        frames = render_frames(episode, every=args.every or 10)
        if args.frames:
            print(f"frames: {save_frame_strip(frames, args.frames)}")
        if args.gif:
            print(f"gif: {save_gif(frames, args.gif)}")
    return 0


def add_show_episode_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "show-episode", help="tool: plot one episode, render its frames", description=run_show_episode.__doc__
    )
    p.add_argument("file", help="a demonstrations or benchmark HDF5 file")
    p.add_argument("--episode", default="0", help="position in the file or group name (default: 0)")
    p.add_argument("--out", default=None, help="plot path (default: runs/episodes/<name>.png)")
    p.add_argument("--frames", default=None, help="save a frame strip PNG here (renders the scene)")
    p.add_argument("--gif", default=None, help="save an agentview GIF here (renders the scene)")
    p.add_argument(
        "--every",
        type=positive_int,
        default=None,
        help="with --frames/--gif: render every k-th frame (default: 10)",
    )
    p.set_defaults(func=run_show_episode)
    return p


# ----------------------------------------------------------------------------- rollout
def run_rollout(args: argparse.Namespace) -> int:
    """Roll out one task with zero or random actions and print what the env returns."""
    import numpy as np

    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=args.task, point_source=args.point_source)
    try:
        rng = np.random.default_rng(args.seed)
        obs, info = env.reset(seed=args.seed)
        print(f"task {info['task_index']}: {info['task_prompt']!r} (init state {info['init_state_id']})")
        print(f"obs: robot_state {obs['robot_state'].shape}, points {obs['points'].shape}")
        for step in range(args.steps):
            action = rng.uniform(-1, 1, 7) if args.actions == "random" else np.zeros(7)
            obs, reward, terminated, truncated, info = env.step(action)
            if step % max(1, args.steps // 5) == 0 or terminated or truncated:
                eef = obs["robot_state"][9:12]
                objects = {k: np.round(v[:3], 3).tolist() for k, v in info["object_poses"].items()}
                print(
                    f"step {step:4d} reward {reward} success {info['is_success']} eef {np.round(eef, 3).tolist()} objects {objects}"
                )
            if terminated or truncated:
                break
    finally:
        env.close()
    return 0


def add_rollout_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "rollout",
        help="tool: one task's env with zero or random actions",
        description=run_rollout.__doc__,
    )
    p.add_argument(
        "--task", default="5", help="index 0-9, LIBERO task name or prompt (default: 5, the book task)"
    )
    p.add_argument("--steps", type=positive_int, default=50, help="actions at most (default: 50)")
    p.add_argument("--actions", choices=("zero", "random"), default="random", help="(default: random)")
    p.add_argument(
        "--point-source", choices=("geometry", "segmentation"), default="geometry", help="(default: geometry)"
    )
    p.add_argument("--seed", type=int, default=0, help="(default: 0)")
    p.set_defaults(func=run_rollout)
    return p

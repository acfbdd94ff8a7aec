"""``rcnf-gym evaluate``: every detector on the same benchmark episodes, side by side; offline from
a benchmark file (``--benchmark``; ``--tasks``: only those tasks' episodes) or, with ``--live``, on
rollouts run now. The flags of the other mode are refused, not ignored.

>>> from rcnf_gym.cli import build_parser
>>> args = build_parser().parse_args(["evaluate", "--detectors", "runs/rcnf", "runs/knn"])
>>> args.benchmark, args.detectors, args.workers, args.live
(None, ['runs/rcnf', 'runs/knn'], 2, False)
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rcnf_gym.cli.common import (
    add_progress,
    add_workers,
    nonempty,
    output_dir,
    positive_int,
    refuse_unless,
    set_flags,
)
from rcnf_gym.cli.data import DEFAULT_BENCHMARK, add_benchmark_choice_arguments
from rcnf_gym.constants import HORIZON, NUM_POINTS

LIVE_ONLY = (
    "policy",
    "num_envs",
    "episodes",
    "split",
    "suite",
    "anomalies",
    "wrong_task",
    "max_steps",
    "point_source",
    "num_points",
)
OFFLINE_ONLY = ("benchmark", "chunk_size")
POLICY_ONLY = ("calibration", "alpha", "length_matched")
"""flags of a policy-rollout benchmark (failure prediction) only; ``--calibration`` and ``--alpha``
also with ``--live --policy``"""
LIVE_POLICY = ("calibration", "alpha")
"""flags of a live evaluation around a learned policy (``--live --policy``)"""
LIVE_DEFAULTS = {"num_envs": 2, "tasks": "all", "episodes": 10, "split": "test", "max_steps": HORIZON}
"""What the live-only flags default to under --live (``None`` before: given without it, refused)."""


def run_evaluate(args: argparse.Namespace) -> int:
    """Score a benchmark file (or, with --live, live rollouts) with each detector; print and write
    Table 1/2, per-episode stats, plots."""
    from rcnf_gym.eval.backends import make_backend
    from rcnf_gym.eval.evaluate import detector_names

    refuse_unless(args.live, set_flags(args, LIVE_ONLY), "with --live")
    refuse_unless(
        not args.live, set_flags(args, OFFLINE_ONLY), "without --live (offline, from a benchmark file)"
    )
    refuse_unless(args.backend == "ray", set_flags(args, ["ray_address"]), "with --backend ray")
    if args.live:
        refuse_unless(args.policy is not None, set_flags(args, LIVE_POLICY), "with --live --policy RUN")
        refuse_unless(False, set_flags(args, ["length_matched"]), "with a policy-rollout --benchmark")
    detector_names(args.detectors)  # two detectors of one name: refused before any work
    output_dir(args.out)
    if args.live:
        for key, value in LIVE_DEFAULTS.items():
            if getattr(args, key) is None:
                setattr(args, key, value)
        args.point_source = args.point_source or "geometry"
        args.num_points = args.num_points or NUM_POINTS
        jobs = _live_jobs(args)
    backend = make_backend(args.backend, workers=args.workers, address=args.ray_address)
    with backend:
        if args.live:
            from rcnf_gym.eval.live import evaluate_live

            evaluate_live(
                args.detectors,
                args.out,
                policy_factory=_policy_factory(args),
                jobs=jobs,
                tasks=_tasks(args.tasks),
                episodes=args.episodes,
                split=args.split,
                num_envs=args.num_envs,
                max_steps=args.max_steps,
                env_kwargs={"point_source": args.point_source, "num_points": args.num_points},
                backend=backend,
                unverified=args.include_unverified,
                progress=not args.no_progress,
                calibration=args.calibration,
                alpha=0.05 if args.alpha is None else args.alpha,
            )
        elif _is_policy_rollouts(args.benchmark):
            from rcnf_gym.eval.failure_prediction import evaluate_failure_prediction

            refuse_unless(
                False,
                set_flags(args, ["tasks", "include_unverified", "chunk_size"]),
                "with an anomaly benchmark, not a policy-rollout file",
            )
            evaluate_failure_prediction(
                args.detectors,
                args.benchmark,
                args.out,
                calibration=args.calibration,
                alpha=0.05 if args.alpha is None else args.alpha,
                progress=not args.no_progress,
                matched=bool(args.length_matched),
            )
        else:
            import importlib

            refuse_unless(False, set_flags(args, POLICY_ONLY), "with a policy-rollout --benchmark")

            # the module (``rcnf_gym.eval.evaluate`` as an attribute is the function it exports)
            evaluate_module = importlib.import_module("rcnf_gym.eval.evaluate")
            kwargs = {"progress": False} if args.no_progress else {}
            if args.tasks is not None:
                kwargs["tasks"] = _offline_tasks(args.tasks)
            evaluate_module.evaluate(
                args.benchmark or DEFAULT_BENCHMARK,
                args.detectors,
                args.out,
                backend=backend,
                chunk_size=args.chunk_size,
                unverified=args.include_unverified,
                **kwargs,
            )
    print((Path(args.out) / "results.md").read_text())
    print(f"plots and results.json in {args.out}")
    return 0


def _policy_factory(args: argparse.Namespace) -> Any:
    """``--policy RUN``'s factory, checked against the tasks and points before any rollout
    (``None``: the scripted experts)."""
    if args.policy is None:
        return None
    from rcnf_gym.errors import ConflictingOptionsError
    from rcnf_gym.policies import PolicyFactory

    if args.wrong_task:
        raise ConflictingOptionsError(
            "--wrong-task is driven by the variant tasks' experts; leave out --policy (or --wrong-task)"
        )
    factory = PolicyFactory(args.policy)
    factory.trained().check_fits(_tasks(args.tasks), args.num_points)
    return factory


def _is_policy_rollouts(path: str | None) -> bool:
    """Whether ``--benchmark`` is a learned policy's rollouts (``build-benchmark --policy``)."""
    if path is None or not Path(path).is_file():
        return False
    from rcnf_gym.data.benchmark import benchmark_kind
    from rcnf_gym.data.policy_rollouts import POLICY_BENCHMARK

    try:
        return benchmark_kind(path) == POLICY_BENCHMARK
    except OSError:
        return False  # not HDF5: the evaluation says what it is


def _tasks(spec: str) -> list[int]:
    from rcnf_gym.cli.common import tasks_of

    return tasks_of(spec)


def _offline_tasks(spec: str) -> list[int | str]:
    """An offline ``--tasks`` value: each comma-separated part as :func:`tasks_of` reads it (task
    indices), or, where no task of rcnf-gym has that name, the name itself: the benchmark file's
    episodes decide (a user's own task), and ``evaluate`` names what the file has if none does."""
    from rcnf_gym.cli.common import tasks_of

    out: list[int | str] = []
    for part in (p.strip() for p in spec.split(",")):
        if part:
            try:
                out += tasks_of(part)
            except ValueError:
                out.append(part)
    return out


def _live_jobs(args: argparse.Namespace) -> list | None:
    """The live jobs (``None``: evaluate_live's own, the paper suite's on ``--tasks``)."""
    if not (args.wrong_task or args.suite not in (None, "paper") or args.anomalies):
        return None
    from rcnf_gym.cli.data import benchmark_jobs_of

    return benchmark_jobs_of(args)[0]


def add_evaluate_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "evaluate",
        help="5. detectors side by side on a benchmark: tables, plots",
        description=run_evaluate.__doc__ + " Scores are cached in OUT/scores by each detector's weights.",
    )
    p.add_argument(
        "--detectors",
        nargs="+",
        required=True,
        help="trained detectors: run folders (with model.pt) or checkpoint files",
    )
    p.add_argument(
        "--benchmark", default=None, help=f"benchmark file (default: {DEFAULT_BENCHMARK}); not with --live"
    )
    p.add_argument("--out", default="runs/eval", help="output folder (default: runs/eval)")
    p.add_argument(
        "--include-unverified",
        action="store_true",
        help="also count anomalous episodes whose anomaly's outcome check failed (left out by default)",
    )
    p.add_argument(
        "--tasks",
        type=nonempty,
        default=None,
        help="only these tasks' episodes, normal and anomalous: 'all', 'fetch', or indices/names, "
        "comma-separated (default: every episode of --benchmark; with --live: all)",
    )
    add_progress(p)
    policy = p.add_argument_group(
        "failure prediction",
        "a --benchmark of a learned policy's own rollouts (`build-benchmark --policy`): each detector "
        "predicts the failed episodes (TPR, TNR, when it first alarms); --calibration and --alpha "
        "also with --live --policy RUN",
    )
    policy.add_argument(
        "--calibration",
        default=None,
        help="also recalibrate each detector on the policy's successful rollouts in this file "
        "(`build-benchmark --policy RUN --split calib`), a second row each",
    )
    policy.add_argument("--alpha", type=float, default=None, help="--calibration's alpha (default: 0.05)")
    policy.add_argument(
        "--length-matched",
        action="store_true",
        default=None,
        help="also a row each with every failed episode cut to its task's longest successful one "
        "(a failure runs the whole horizon, a success stops soon after it succeeds)",
    )
    dist = p.add_argument_group(
        "backend", "where scoring (offline) or the tasks' rollouts (--live) run; results are the same"
    )
    dist.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: worker processes here; ray: Ray tasks (pip install 'rcnf-gym[ray]') (default: local)",
    )
    add_workers(dist, "scoring or rollouts")
    dist.add_argument(
        "--ray-address",
        default=None,
        help="--backend ray: ray.init address: 'auto' (the cluster `ray start` runs), HOST:6379 or "
        "ray://HOST:10001; default: a running local cluster, else a new local instance",
    )
    dist.add_argument(
        "--chunk-size",
        type=positive_int,
        default=None,
        help="offline: episodes per unit (default: ~4 units a worker)",
    )
    live = p.add_argument_group(
        "live", "--live: roll the build-benchmark jobs out in a vector env instead of reading --benchmark"
    )
    live.add_argument("--live", action="store_true", help="evaluate on live rollouts (scripted experts)")
    live.add_argument(
        "--policy",
        default=None,
        metavar="RUN",
        help="a trained policy (`rcnf-gym train-policy`) drives the live rollouts instead of the experts; "
        "its normal episodes count where it succeeds",
    )
    live.add_argument(
        "--num-envs",
        type=positive_int,
        default=None,
        help="sub-envs per task (AsyncVectorEnv, spawned) (default: 2)",
    )
    add_benchmark_choice_arguments(live, defaults=False, tasks=False)
    live.add_argument(
        "--max-steps",
        type=positive_int,
        default=None,
        help=f"actions per episode at most (default: {HORIZON})",
    )
    live.add_argument(
        "--point-source",
        choices=("geometry", "segmentation"),
        default=None,
        help="as collect (default: geometry)",
    )
    live.add_argument(
        "--num-points", type=positive_int, default=None, help=f"as collect (default: {NUM_POINTS})"
    )
    p.set_defaults(func=run_evaluate)
    return p

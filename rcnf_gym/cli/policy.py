"""``rcnf-gym train-policy``: an imitation policy from the demonstrations, checked by its success on
the validation init states."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from rcnf_gym.cli.common import add_progress, add_workers, nonnegative_int, output_dir, positive_int, tasks_of

DEFAULT_POLICY_RUN = "runs/policy"


def run_train_policy(args: argparse.Namespace) -> int:
    """Train the policy on the train split (``OUT/policy.pt``; ``OUT/last.pt`` each epoch: resume
    with --resume), then roll it out on the validation init states (30-33) and report its success
    rate per task by LIBERO's own predicate (``OUT/val_rollouts.h5``, ``OUT/val_success.md``)."""
    from rcnf_gym.data.parts import write_text_atomic
    from rcnf_gym.data.policy_rollouts import collect_policy_rollouts, success_table
    from rcnf_gym.detectors.training import check_demonstrations
    from rcnf_gym.envs.tasks import find_task, task_by_index
    from rcnf_gym.errors import check_device
    from rcnf_gym.policies.config import PolicyConfig, PolicyTraining
    from rcnf_gym.policies.runtime import load_policy
    from rcnf_gym.policies.training import train_policy

    output_dir(args.out)
    data = check_demonstrations(args.data)
    names = None if args.tasks is None else [task_by_index(t).name for t in tasks_of(args.tasks)]
    config = PolicyConfig(
        head=args.head,
        chunk=args.chunk,
        execute=args.execute,
        frames=args.frames,
        gap=args.gap,
        hidden=args.hidden,
        depth=args.depth,
    )
    training = PolicyTraining(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        device=check_device(args.device),
    )
    out = Path(args.out)
    path = train_policy(data, out, config, training, names, resume=args.resume, progress=not args.no_progress)
    vocabulary = load_policy(path).vocabulary
    write_text_atomic(
        out / "train_config.json",
        json.dumps(
            {"data": str(data), "tasks": vocabulary, "config": asdict(config), "training": asdict(training)},
            indent=1,
        )
        + "\n",
    )
    unknown = [name for name in vocabulary if find_task(name) is None]
    if args.val_episodes and unknown:
        print(f"no validation rollouts: rcnf-gym has no env of tasks {unknown}")
    elif args.val_episodes:
        tasks = [find_task(name).index for name in vocabulary]
        rollouts = out / "val_rollouts.h5"
        discard_other_policy_rollouts(rollouts, path)
        report = collect_policy_rollouts(
            out, rollouts, tasks, args.val_episodes, "val", args.workers, progress=not args.no_progress
        )
        table = success_table(rollouts)
        write_text_atomic(out / "val_success.md", table + "\n")
        print(f"success on the validation init states ({report['kept']} episodes in {rollouts}):")
        print(table)
    return 0


def discard_other_policy_rollouts(rollouts: Path, policy: Path) -> None:
    """Remove validation rollouts (and an interrupted collection's parts) of an earlier policy in
    this run folder: retraining replaced it; the same policy's are kept, and resumed."""
    import shutil

    from rcnf_gym.data.parts import parts_dir_for
    from rcnf_gym.data.policy_rollouts import check_same_policy, policy_digest
    from rcnf_gym.errors import WrongFileKindError

    try:
        check_same_policy(rollouts, policy_digest(policy))
    except WrongFileKindError:
        rollouts.unlink(missing_ok=True)
        Path(str(rollouts) + ".failures.json").unlink(missing_ok=True)
        shutil.rmtree(parts_dir_for(rollouts), ignore_errors=True)


def add_train_policy_parser(sub: Any) -> argparse.ArgumentParser:
    from rcnf_gym.policies.config import HEADS, PolicyConfig, PolicyTraining

    cfg, opt = PolicyConfig(), PolicyTraining()
    p = sub.add_parser(
        "train-policy",
        help="an imitation policy to monitor (build-benchmark --policy)",
        description=run_train_policy.__doc__,
    )
    p.add_argument("--data", type=Path, required=True, help="demonstrations HDF5 file (`rcnf-gym collect`)")
    p.add_argument("--out", default=DEFAULT_POLICY_RUN, help=f"run folder (default: {DEFAULT_POLICY_RUN})")
    p.add_argument(
        "--tasks",
        default=None,
        help="tasks to train on, one policy shared over them: 'all' (LIBERO-10), or indices/names, "
        "comma-separated (default: every task in --data)",
    )
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt if it exists")
    p.add_argument(
        "--val-episodes",
        type=nonnegative_int,
        default=4,
        help="validation rollouts per task after training, on init states 30-33 (0: none; default: 4)",
    )
    add_workers(p, "validation rollouts")
    add_progress(p)
    net = p.add_argument_group("the policy")
    net.add_argument("--head", choices=HEADS, default=cfg.head, help=f"(default: {cfg.head})")
    net.add_argument(
        "--chunk",
        type=positive_int,
        default=cfg.chunk,
        help=f"actions predicted at once (default: {cfg.chunk})",
    )
    net.add_argument(
        "--execute",
        type=positive_int,
        default=cfg.execute,
        help=f"actions of each chunk acted on (default: {cfg.execute})",
    )
    net.add_argument(
        "--frames", type=positive_int, default=cfg.frames, help=f"frames seen (default: {cfg.frames})"
    )
    net.add_argument(
        "--gap", type=positive_int, default=cfg.gap, help=f"steps between those frames (default: {cfg.gap})"
    )
    net.add_argument("--hidden", type=positive_int, default=cfg.hidden, help=f"(default: {cfg.hidden})")
    net.add_argument("--depth", type=positive_int, default=cfg.depth, help=f"(default: {cfg.depth})")
    train = p.add_argument_group("optimisation")
    train.add_argument("--epochs", type=positive_int, default=opt.epochs, help=f"(default: {opt.epochs})")
    train.add_argument(
        "--batch-size", type=positive_int, default=opt.batch_size, help=f"(default: {opt.batch_size})"
    )
    train.add_argument("--lr", type=float, default=opt.lr, help=f"peak learning rate (default: {opt.lr})")
    train.add_argument("--seed", type=int, default=opt.seed, help=f"(default: {opt.seed})")
    train.add_argument("--device", default=opt.device, help="torch device: cpu (default), cuda, cuda:N, mps")
    p.set_defaults(func=run_train_policy)
    return p

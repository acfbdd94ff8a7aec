"""``rcnf-gym demo``: the whole pipeline, small, on the book task (:func:`rcnf_gym.demo.run_demo`).

>>> from rcnf_gym.cli import build_parser
>>> args = build_parser().parse_args(["demo", "--epochs", "2"])
>>> args.out, args.epochs, args.workers, args.suite
('runs/demo', 2, 2, 'paper')
"""

from __future__ import annotations

import argparse
from typing import Any

from rcnf_gym.cli.common import add_progress, add_workers, output_dir, positive_int


def run_demo_command(args: argparse.Namespace) -> int:
    """The whole pipeline, small: book-task demos, brief RC-NF training and the context monitor
    beside it, three anomalies, the table."""
    from rcnf_gym.demo import run_demo

    output_dir(args.out)
    run_demo(
        args.out, epochs=args.epochs, workers=args.workers, suite=args.suite, progress=not args.no_progress
    )
    return 0


def add_demo_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "demo",
        help="all of it, small, on the book task (minutes on 2 cores)",
        description=run_demo_command.__doc__ + " Resumable: run it again to go on where it stopped.",
    )
    p.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    p.add_argument("--epochs", type=positive_int, default=8, help="RC-NF training epochs (default: 8)")
    add_workers(p)
    p.add_argument(
        "--suite",
        choices=("paper", "extended"),
        default="paper",
        help="extended: also the extended families on the book task, and Mahalanobis and kNN beside RC-NF",
    )
    add_progress(p)
    p.set_defaults(func=run_demo_command)
    return p

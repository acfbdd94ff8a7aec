"""``rcnf-gym run experiments/NAME.toml``: run an experiment file
(:func:`rcnf_gym.experiments.runner.run_experiment`), skipping what is done. (The module is not
called ``run``: ``rcnf_gym.cli.run`` is the console entry point.)

>>> from rcnf_gym.cli import build_parser
>>> args = build_parser().parse_args(["run", "experiments/demo.toml", "--dry-run"])
>>> args.experiment, args.stage, args.dry_run, args.func.__name__
(PosixPath('experiments/demo.toml'), None, True, 'run_run')
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rcnf_gym.cli.common import add_progress


def run_run(args: argparse.Namespace) -> int:
    """Run the steps of an experiment file that are not done, in the order their inputs need."""
    from rcnf_gym.experiments.runner import run_experiment

    run_experiment(
        args.experiment, stage=args.stage, step=args.step, dry_run=args.dry_run, progress=not args.no_progress
    )
    return 0


def add_run_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``run``."""
    from rcnf_gym.experiments.schema import STAGES

    p = sub.add_parser(
        "run",
        help="an experiment file: every step of it that is not done (experiments/NAME.toml)",
        description=run_run.__doc__ + " Each step calls the library function of its command; a "
        "rerun skips the steps whose outputs are there with the same settings and inputs, and "
        "collection and training go on from what an interrupted run left. Writes the resolved "
        "configuration to EXPERIMENT_OUT/experiment.resolved.json and prints where the tables are.",
    )
    p.add_argument("experiment", type=Path, help="an experiment file (experiments/NAME.toml)")
    p.add_argument(
        "--stage",
        choices=STAGES,
        default=None,
        help="only the steps of this stage (what they need must be done)",
    )
    p.add_argument("--step", default=None, help="only this step, STAGE.NAME (what it needs must be done)")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="print the plan (each step, what it runs, whether it is done); run nothing",
    )
    add_progress(p)
    p.set_defaults(func=run_run)
    return p

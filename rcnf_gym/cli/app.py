"""The ``rcnf-gym`` parser, :func:`main` (raises) and :func:`run` (the console command: one line
per user error, exit status 2; Ctrl-C: one line, exit status 130)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from rcnf_gym.cli.common import PROG, Parser
from rcnf_gym.errors import UserError

OVERVIEW = """\
Anomaly detection for robot manipulation on LIBERO. The pipeline, each step reading what the one
before wrote:

  collect -> build-benchmark -> train -> calibrate / reference / combine -> evaluate
  (demos)    (benchmark file)   (runs/KIND/model.pt)                        (tables, plots)

`rcnf-gym demo` runs all of it, small; `rcnf-gym run FILE.toml` runs an experiment file; `export`
deploys a detector as one ONNX file. Bad input
ends with one line `rcnf-gym: error: ...` and exit status 2; Ctrl-C with status 130, keeping
finished work (run the command again to go on).
"""

USER_ERRORS = (UserError, FileNotFoundError, ValueError, KeyError)
"""What bad input raises: the typed :mod:`rcnf_gym.errors`, and the builtins library validation
raises (a missing or corrupt file, a wrong value or shape, an unknown task)."""

INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    """The ``rcnf-gym`` parser: the subcommands in pipeline order, then the tools."""
    from rcnf_gym.cli import data, demo, diagnose, evaluate, experiments, export, policy, train

    parser = Parser(prog=PROG, description=OVERVIEW, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    data.add_collect_parser(sub)
    data.add_import_demos_parser(sub)
    data.add_build_benchmark_parser(sub)
    train.add_train_parser(sub)
    train.add_calibrate_parser(sub)
    train.add_reference_parser(sub)
    train.add_combine_parser(sub)
    evaluate.add_evaluate_parser(sub)
    diagnose.add_diagnose_parser(sub)
    demo.add_demo_parser(sub)
    experiments.add_run_parser(sub)
    export.add_export_parser(sub)
    policy.add_train_policy_parser(sub)
    data.add_stats_parser(sub)
    data.add_show_episode_parser(sub)
    data.add_rollout_parser(sub)
    train.add_train_parser(sub, "train-baseline", kinds=("faildetect", "mahalanobis", "knn"))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; errors propagate (the Python entry point, what tests call)."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def run(argv: Sequence[str] | None = None) -> int:
    """The ``rcnf-gym`` console command: :func:`main`, with bad input reported as one line
    ``rcnf-gym: error: ...`` and exit status 2 instead of a traceback (``RCNF_GYM_TRACEBACK=1``
    shows it), and Ctrl-C as one line and exit status 130 (what was finished is kept: collect,
    build-benchmark, train --resume and evaluate go on from it when run again). Bugs still raise.

    >>> run(["evaluate", "--benchmark", "no-such.h5", "--detectors", "no-such-run"])
    2
    """
    try:
        return main(argv)
    except USER_ERRORS as err:
        if os.environ.get("RCNF_GYM_TRACEBACK"):
            raise
        message = (
            err.args[0] if isinstance(err, KeyError) and not isinstance(err, UserError) and err.args else err
        )
        print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if os.environ.get("RCNF_GYM_TRACEBACK"):
            raise
        print(
            f"{PROG}: interrupted; finished work is kept (run the same command again to go on)",
            file=sys.stderr,
        )
        return INTERRUPTED

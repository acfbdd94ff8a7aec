"""What every ``rcnf-gym`` subcommand shares: the parser class (one-line errors), the flags that
mean one thing everywhere (``--workers``, ``--no-progress``, ``--point-source``, ``--detector``),
argument types that refuse bad values at parse time, and the checks run before any work.

>>> positive_int("3"), nonempty("5,2")
(3, '5,2')
>>> positive_int("0")
Traceback (most recent call last):
...
argparse.ArgumentTypeError: got 0, expected an integer >= 1
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any, NoReturn

from rcnf_gym.errors import ConflictingOptionsError

PROG = "rcnf-gym"
DEFAULT_WORKERS = 2
"""``--workers``'s default for every command: two worker processes (or Ray tasks in flight)."""

POINT_SOURCES = ("geometry", "segmentation")


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line, ``rcnf-gym: error: COMMAND: ...``,
    with exit status 2 (argparse's own prints the usage first)."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.removeprefix(PROG).strip()
        where = f"{command}: " if command else ""
        hint = f" (see `{self.prog} --help`)"
        print(f"{PROG}: error: {where}{message}{hint}", file=sys.stderr)
        sys.exit(2)


def _int_at_least(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected an integer >= {minimum}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"got {value}, expected an integer >= {minimum}")
    return value


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    return _int_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    """An argparse type: an integer >= 0."""
    return _int_at_least(text, 0)


def nonempty(text: str) -> str:
    """An argparse type: a string with something in it (``--tasks ""`` would select nothing)."""
    if not text.strip(" ,"):
        raise argparse.ArgumentTypeError(f"got {text!r}, expected at least one name or index")
    return text


def add_workers(p: argparse.ArgumentParser | Any, what: str = "episodes") -> None:
    """``--workers N``: how many processes work at once (one default everywhere)."""
    p.add_argument(
        "--workers",
        type=positive_int,
        default=DEFAULT_WORKERS,
        help=f"worker processes for the {what} (1: this process; --backend ray: tasks in flight) "
        f"(default: {DEFAULT_WORKERS})",
    )


def add_progress(p: argparse.ArgumentParser) -> None:
    """``--no-progress``: no progress bars (logs, CI)."""
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def add_env_arguments(p: argparse.ArgumentParser | Any) -> None:
    """``--point-source`` and ``--num-points``: what the env puts in each frame's ``points``."""
    from rcnf_gym.constants import NUM_POINTS

    p.add_argument(
        "--point-source",
        choices=POINT_SOURCES,
        default="geometry",
        help="object points from the scene's geometry or its segmentation masks (default: geometry)",
    )
    p.add_argument(
        "--num-points",
        type=positive_int,
        default=NUM_POINTS,
        help=f"points per frame (default: {NUM_POINTS})",
    )


def deprecated(old: str, new: str) -> None:
    """One line on stderr saying ``old`` is deprecated and what to use instead."""
    print(f"{PROG}: warning: {old} is deprecated and will be removed; use {new}", file=sys.stderr)


def refuse_unless(condition: bool, given: Iterable[str], applies: str) -> None:
    """Refuse the flags ``given`` (the ones set) when ``condition`` does not hold: they would be
    ignored. ``applies`` says where they apply, e.g. ``"with --live"``."""
    given = [g for g in given if g]
    if given and not condition:
        flags = ", ".join(given)
        verb = "applies" if len(given) == 1 else "apply"
        raise ConflictingOptionsError(
            f"{flags} {verb} {applies} only; leave {'it' if len(given) == 1 else 'them'} out"
        )


def set_flags(args: argparse.Namespace, dests: Iterable[str]) -> list[str]:
    """The flags among ``dests`` that were given (their value is not ``None`` / ``False``)."""
    return [f"--{d.replace('_', '-')}" for d in dests if getattr(args, d, None) not in (None, False)]


def output_file(path: str | Path | None, what: str = "--out") -> None:
    """Check an output file path before any work (``None``: none asked for)."""
    from rcnf_gym.errors import check_output

    if path is not None:
        check_output(path, what=what)


def output_dir(path: str | Path | None, what: str = "--out") -> None:
    """Check an output folder before any work."""
    from rcnf_gym.errors import check_output

    if path is not None:
        check_output(path, directory=True, what=what)


def tasks_of(spec: str) -> list[int]:
    """The task indices of a ``--tasks`` value; one that selects nothing is refused."""
    from rcnf_gym.data.collect import parse_tasks
    from rcnf_gym.errors import BadValueError

    tasks = parse_tasks(spec)
    if not tasks:
        raise BadValueError("--tasks", spec, "at least one task: 'all', 'all+variants', or indices/names")
    return tasks


def expert_tasks_of(spec: str) -> list[int]:
    """:func:`tasks_of`, each task refused unless a scripted expert drives it
    (:func:`~rcnf_gym.experts.check_has_expert`), before any episode runs."""
    from rcnf_gym.experts import check_has_expert

    tasks = tasks_of(spec)
    for task in tasks:
        check_has_expert(task)
    return tasks


def print_collect_report(report: dict, out: Any) -> None:
    """What a ``collect`` / ``build-benchmark`` run kept, ran and lost."""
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

"""Render the ``rcnf-gym`` command line (``rcnf_gym.cli.build_parser()``) into ``docs/cli.md``.

    python docs/gen_cli_reference.py          # writes docs/cli.md
    python docs/gen_cli_reference.py --check  # exit status 1 if docs/cli.md is stale

``tests/docs/test_cli_reference.py`` fails when the page differs from what this script renders.
argparse lays help out a little differently from one Python version to the next: generate the page
with the project's Python (3.11, as ``.ci/run`` does).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().parent / "cli.md"
WIDTH = 100  # help text is wrapped at a fixed width, whatever the terminal

HEADER = """# CLI reference

Every `rcnf-gym` subcommand with its flags, as `rcnf-gym COMMAND --help` prints them. This page is
generated from the argparse parser (`rcnf_gym.cli.build_parser()`) by `python docs/gen_cli_reference.py`;
`tests/docs/test_cli_reference.py` fails when it is stale.

Bad input to any command ends with one line, `rcnf-gym: error: ...`, and exit status 2
(`RCNF_GYM_TRACEBACK=1` shows the traceback). In Python, `rcnf_gym.cli.main(argv)` runs a command and
raises instead.
"""


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _summaries(parser: argparse.ArgumentParser) -> dict[str, str]:
    """Each subcommand's one-line ``help``, as the top-level help lists it."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {a.dest: " ".join((a.help or "").split()) for a in action._choices_actions}
    return {}


def render() -> str:
    """The page's markdown, from the parser as it is now."""
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(WIDTH)
    try:
        from rcnf_gym.cli import build_parser

        parser = build_parser()
        parts = [HEADER, "## rcnf-gym\n", "```text\n" + parser.format_help().rstrip() + "\n```\n"]
        summaries = _summaries(parser)
        for name, sub in _subcommands(parser).items():
            parts.append(f"## {name}\n")
            if summaries.get(name):
                parts.append(summaries[name] + "\n")
            parts.append("```text\n" + sub.format_help().rstrip() + "\n```\n")
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only check that docs/cli.md is current")
    args = ap.parse_args(argv)
    text = render()
    if args.check:
        if not PAGE.exists() or PAGE.read_text() != text:
            print(f"{PAGE} is stale: run `python docs/gen_cli_reference.py`", file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(text)
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

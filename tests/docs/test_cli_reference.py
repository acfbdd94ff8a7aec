"""docs/cli.md is what docs/gen_cli_reference.py renders from the parser now."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _generator():
    spec = importlib.util.spec_from_file_location("gen_cli_reference", ROOT / "docs" / "gen_cli_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_cli_reference_is_current():
    gen = _generator()
    page = ROOT / "docs" / "cli.md"
    assert page.exists(), "docs/cli.md is missing: run `python docs/gen_cli_reference.py`"
    assert page.read_text() == gen.render(), (
        "docs/cli.md differs from the CLI's parser: run `python docs/gen_cli_reference.py`"
    )


def test_every_subcommand_is_on_the_page():
    gen = _generator()
    from rcnf_gym.cli import build_parser

    text = (ROOT / "docs" / "cli.md").read_text()
    for name in gen._subcommands(build_parser()):
        assert f"\n## {name}\n" in text, f"subcommand {name!r} missing from docs/cli.md"

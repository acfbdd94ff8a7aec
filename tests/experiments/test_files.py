"""Every experiment file in experiments/ loads, states every setting, and plans with --dry-run."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from rcnf_gym.cli import main
from rcnf_gym.experiments.plan import build_plan
from rcnf_gym.experiments.runner import run_experiment
from rcnf_gym.experiments.schema import EXPERIMENT_KEYS, SCHEMA, STAGES, load_experiment

EXPERIMENTS = Path(__file__).parents[2] / "experiments"
FILES = sorted(EXPERIMENTS.glob("*.toml"))


def test_the_full_runs_have_files():
    names = {f.stem for f in FILES}
    assert {"libero10_shared", "libero10_per_task", "extended_suite", "fetch", "demo"} <= names


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_dry_run_plans_every_step_and_runs_nothing(path, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # nothing of the experiment exists here: every step is to run
    lines: list[str] = []
    assert run_experiment(path, dry_run=True, log=lines.append) == []
    exp = load_experiment(path)
    plan = build_plan(exp)
    for step in exp.steps:
        assert any(f"] {step.label}  to run" in line for line in lines), step.label
    position = {label: i for i, label in enumerate(plan.order)}
    for planned in plan.steps:  # every step after what it needs
        assert all(position[d] < position[planned.label] for d in planned.needs)
    assert lines[-1] == "dry run: nothing was run"
    assert list(tmp_path.iterdir()) == []  # nothing written
    assert main(["run", str(path), "--dry-run"]) == 0
    assert f"experiment {exp.name}" in capsys.readouterr().out


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_every_setting_is_stated_in_the_file(path):
    """Each step states every key that has a default (in its table or its stage's [defaults])."""
    data = tomllib.loads(path.read_text())
    assert set(data["experiment"]) == set(EXPERIMENT_KEYS), path.name
    for stage in STAGES:
        shared = data.get("defaults", {}).get(stage, {})
        for name, table in data.get(stage, {}).items():
            implicit = [
                key
                for key, spec in SCHEMA[stage].items()
                if spec.default is not None and key not in table and key not in shared
            ]
            assert not implicit, f"{path.name} [{stage}.{name}] leaves {implicit} to their defaults"


def test_the_docs_name_every_file_and_every_key():
    page = (EXPERIMENTS.parent / "docs" / "experiments" / "index.md").read_text()
    for path in FILES:
        assert f"`experiments/{path.name}`" in page, path.name
    for stage, keys in SCHEMA.items():
        row = next(line for line in page.splitlines() if line.startswith(f"| `{stage}` |"))
        assert all(f"`{key}`" in row for key in keys), stage

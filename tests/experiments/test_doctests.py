"""The examples in the docstrings of rcnf_gym.experiments and ``rcnf-gym run`` run and give what they show."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "rcnf_gym.experiments",
    "rcnf_gym.experiments.schema",
    "rcnf_gym.experiments.plan",
    "rcnf_gym.experiments.runner",
    "rcnf_gym.experiments.selection",
    "rcnf_gym.cli.experiments",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the examples' relative paths exist nowhere here
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0

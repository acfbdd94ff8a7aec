"""Optional pieces without their extra say which ``pip install 'rcnf-gym[...]'`` to run; the extras
in ``pyproject.toml`` bring what the messages promise."""

from __future__ import annotations

import importlib
import sys
import tomllib
from pathlib import Path

import pytest

from rcnf_gym._optional import EXTRAS, MissingExtraError, install_hint, require
from rcnf_gym.errors import UserError

PYPROJECT = Path(__file__).parents[1] / "pyproject.toml"


def _hide(monkeypatch, top: str) -> None:
    """Make ``import top`` (and its submodules) fail as if it were not installed."""
    for name in [n for n in sys.modules if n == top or n.startswith(f"{top}.")]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, top, None)


def test_the_sb3_wrappers_without_stable_baselines3_name_the_extra(monkeypatch):
    _hide(monkeypatch, "stable_baselines3")
    monkeypatch.delitem(sys.modules, "rcnf_gym.wrappers.sb3", raising=False)
    with pytest.raises(MissingExtraError, match=r"pip install 'rcnf-gym\[sb3\]'") as caught:
        importlib.import_module("rcnf_gym.wrappers.sb3")
    err = caught.value
    assert isinstance(err, ImportError) and isinstance(err, UserError)
    assert err.extra == "sb3" and "stable-baselines3" in str(err) and "SB3RCNFMonitor" in str(err)
    import rcnf_gym.wrappers

    monkeypatch.delitem(sys.modules, "rcnf_gym.wrappers.sb3", raising=False)
    monkeypatch.delattr(rcnf_gym.wrappers, "sb3", raising=False)  # set by an earlier import
    with pytest.raises(ImportError, match=r"rcnf-gym\[sb3\]"):
        from rcnf_gym.wrappers import SB3RCNFMonitor  # noqa: F401 (the lazy package attribute)


def test_the_ray_backend_without_ray_names_the_extra_and_the_alternative(monkeypatch):
    from rcnf_gym.eval.backends import make_backend

    _hide(monkeypatch, "ray")
    with pytest.raises(MissingExtraError) as caught:
        make_backend("ray")
    message = str(caught.value)
    assert "pip install 'rcnf-gym[ray]'" in message and "--backend local" in message
    assert message.startswith("the ray backend needs Ray")


def test_a_broken_dependency_inside_an_installed_module_is_not_called_a_missing_extra(tmp_path, monkeypatch):
    (tmp_path / "half_installed.py").write_text("import no_such_inner_dependency_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModuleNotFoundError, match="no_such_inner_dependency_xyz") as caught:
        require("half_installed", extra="sb3")
    assert not isinstance(caught.value, MissingExtraError)


def test_an_unknown_extra_is_refused():
    with pytest.raises(ValueError, match="extra='gpu'"):
        install_hint("gpu")


def test_pyproject_has_the_extras_the_messages_name():
    extras = tomllib.loads(PYPROJECT.read_text())["project"]["optional-dependencies"]
    assert set(EXTRAS) <= set(extras)
    assert any(req.startswith("stable-baselines3") for req in extras["sb3"])
    assert any(req.startswith("ray") for req in extras["ray"])
    test = " ".join(extras["test"])
    assert "stable-baselines3" in test or "rcnf-gym[sb3" in test
    assert "ray" in test

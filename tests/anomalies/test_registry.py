"""Finding anomalies: registered names, spellings, module paths, classes, entry points, clear errors."""

import numpy as np
import pytest

import rcnf_gym.anomalies.registry as registry
from rcnf_gym.anomalies import (
    ANOMALIES,
    Anomaly,
    GripperOpen,
    Slippage,
    anomaly_class,
    anomaly_spec,
    available,
    build_anomaly,
    make_anomaly,
    register,
)


class Wobble(Anomaly):
    name = "wobble_for_tests"

    def triggered(self, env, obs, info, action):
        return True


def test_names_spellings_paths_and_classes_resolve_to_the_same_class():
    for spec in ("slippage", "Slippage", "rcnf_gym.anomalies.slippage:Slippage", Slippage):
        assert anomaly_class(spec) is Slippage
    for spec in ("gripper_open", "gripper-open", "GripperOpen"):
        assert anomaly_class(spec) is GripperOpen
    assert make_anomaly(Slippage, duration=3).duration == 3  # a class takes the kwargs
    instance = GripperOpen()
    assert make_anomaly(instance) is instance
    assert build_anomaly(None).name == "" and build_anomaly("").name == ""


def test_register_makes_a_user_class_a_name_and_refuses_clashes(monkeypatch):
    monkeypatch.setattr(registry, "ANOMALIES", dict(ANOMALIES))
    assert register(Wobble) is Wobble and anomaly_class("wobble_for_tests") is Wobble
    assert register(Wobble) is Wobble  # again: fine
    assert "wobble_for_tests" in available()

    class Other(Anomaly):
        name = "wobble_for_tests"

    with pytest.raises(ValueError, match="'wobble_for_tests' is taken by .*Wobble"):
        register(Other)

    class Nameless(Anomaly):
        pass

    with pytest.raises(ValueError, match="set a name of its own"):
        register(Nameless)
    with pytest.raises(TypeError, match="expected a subclass of rcnf_gym.anomalies.Anomaly"):
        register(dict)


def test_spec_names_what_worker_processes_can_import():
    assert anomaly_spec(Slippage) == "slippage" and anomaly_spec("GripperOpen") == "gripper_open"
    assert anomaly_spec(Wobble) == f"{__name__}:Wobble"  # not built in: its module path

    def local():
        class Inner(Anomaly):
            name = "inner"

        return Inner

    with pytest.raises(ValueError, match="inside a function, which worker processes cannot import"):
        anomaly_spec(local())


def test_an_installed_package_is_found_through_its_entry_point(tmp_path, monkeypatch):
    """A distribution on sys.path whose entry point names a class in the rcnf_gym.anomalies group."""
    (tmp_path / "wobble_pkg.py").write_text(
        "from rcnf_gym.anomalies import Anomaly\n"
        "class Wobble(Anomaly):\n"
        "    name = 'ep_wobble'\n"
        "    def triggered(self, env, obs, info, action):\n"
        "        return False\n"
    )
    dist = tmp_path / "wobble_pkg-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: wobble-pkg\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[rcnf_gym.anomalies]\nep_wobble = wobble_pkg:Wobble\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(registry, "ANOMALIES", dict(ANOMALIES))
    monkeypatch.setattr(registry, "_entry_points_loaded", False)
    cls = anomaly_class("ep_wobble")
    assert cls.__module__ == "wobble_pkg" and "ep_wobble" in available()
    assert anomaly_spec(cls) == "ep_wobble"  # an entry point's name resolves in every process
    assert make_anomaly("ep-wobble").triggered(None, {}, {}, np.zeros(7)) is False

"""The monitors check what the env gives when they are built (observation space) or at the first
reset (the info's ``task_name``), and what the detector gives (``window``), with one clear
``rcnf_gym.errors`` error naming what is missing and what is expected."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from monitor_standins import Jump, StepDetector

from rcnf_gym.errors import BadValueError, IncompatibleEnvError, UserError
from rcnf_gym.monitoring import MonitorCore, detector_window
from rcnf_gym.wrappers import RCNFMonitorWrapper, VectorRCNFMonitor

CARTPOLE = (
    r"CartPole-v1: its observation space is Box\(4,\), not a Dict \(no 'points', 'robot_state'\); "
    r"expected an env whose observations are a Dict holding 'points' \(N, 2\) and 'robot_state' \(16,\) "
    r"and whose reset info names its 'task_name'"
)


def test_the_monitor_around_cartpole_names_what_is_missing_when_it_is_built():
    with pytest.raises(IncompatibleEnvError, match=f"RCNFMonitorWrapper around {CARTPOLE}") as err:
        RCNFMonitorWrapper(gym.make("CartPole-v1"), StepDetector())
    assert isinstance(err.value, UserError) and not isinstance(err.value, KeyError)
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")] * 2)
    with pytest.raises(IncompatibleEnvError, match="VectorRCNFMonitor around .*not a Dict"):
        VectorRCNFMonitor(envs, StepDetector())


def test_the_sb3_monitor_around_cartpole_too():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rcnf_gym.wrappers import SB3RCNFMonitor

    with pytest.raises(IncompatibleEnvError, match="SB3RCNFMonitor around DummyVecEnv .*not a Dict"):
        SB3RCNFMonitor(DummyVecEnv([lambda: gym.make("CartPole-v1")]), StepDetector())


class NoState(Jump):
    observation_space = gym.spaces.Dict({"points": gym.spaces.Box(-1, 1, (4, 2), np.float32)})


class NoTask(Jump):
    def _info(self):
        return {"is_success": False}


def test_a_missing_observation_key_and_a_missing_task_name_are_named():
    with pytest.raises(
        IncompatibleEnvError, match=r"observations lack \['robot_state'\] \(they hold \['points'\]\)"
    ):
        RCNFMonitorWrapper(NoState(), StepDetector())
    env = RCNFMonitorWrapper(NoTask(), StepDetector())  # the info is only seen at reset
    with pytest.raises(
        IncompatibleEnvError, match=r"reset info has no 'task_name' \(it holds \['is_success'\]\)"
    ):
        env.reset(seed=0)
    vec = VectorRCNFMonitor(gym.vector.SyncVectorEnv([NoTask] * 2), StepDetector())
    with pytest.raises(IncompatibleEnvError, match="VectorRCNFMonitor around .*no 'task_name'"):
        vec.reset(seed=0)


def test_a_detector_without_a_window_is_a_clear_error_unless_the_monitor_is_given_one():
    class NoWindow:
        def score(self, batch):
            return np.zeros(len(batch["task"]))

        def threshold(self, task):
            return 1.0

    with pytest.raises(
        BadValueError, match=r"NoWindow.window: got None, expected the detector's window length T"
    ):
        detector_window(NoWindow())
    with pytest.raises(BadValueError, match="NoWindow.window"):
        RCNFMonitorWrapper(Jump(), NoWindow())
    assert RCNFMonitorWrapper(Jump(), NoWindow(), window=3).core.window == 3
    with pytest.raises(BadValueError, match="window length: got 0"):
        MonitorCore(StepDetector(), window=0)
    with pytest.raises(BadValueError, match="detector: got 'str', expected a Detector"):
        MonitorCore("model.pt")


def test_every_detector_kind_has_its_window(detectors):
    from rcnf_gym.detectors import Detector

    for kind, detector in detectors.items():
        assert isinstance(detector, Detector) and detector_window(detector) == 6, kind

"""State rollback on the second robot family, physically: a knocked cube is re-grasped and placed.

The detector is a stand-in (fine in a wrapper test): "the gripper closed on nothing", from the
robot state alone. The scene, the knock (a transient Slippage), the homing and the success check
are real Fetch.
"""

import numpy as np
import pytest

from rcnf_gym.anomalies import Slippage
from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv
from rcnf_gym.experts import make_expert
from rcnf_gym.wrappers import AnomalyInjectionWrapper, RCNFMonitorWrapper
from rcnf_gym.wrappers.recovery import StateRollbackWrapper


class ClosedOnNothing:
    """Score 10 while the two fingers are nearly shut (less than 1 cm apart: nothing between them)."""

    window = 1

    def score(self, batch):
        fingers = np.asarray(batch["robot_state"])[:, -1, 7:9].sum(axis=-1)
        return np.where(fingers < 0.01, 10.0, 0.0)

    def threshold(self, task):
        return 1.0


def knocked_episode(rollback: bool, init_state_id: int, seed: int, horizon: int = 150):
    env = AnomalyInjectionWrapper(
        FetchPickPlaceEnv(horizon=None, terminate_on_success=False), Slippage(delay=(0, 4), duration=10)
    )
    env = RCNFMonitorWrapper(env, ClosedOnNothing())
    if rollback:
        env = StateRollbackWrapper(env, cooldown=20, max_recoveries=3)
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    expert = make_expert(13, seed=seed)
    try:
        for _ in range(horizon):
            paused = info.get("recovery_active", False)
            action = np.zeros(4, np.float32) if paused else expert(obs, info)  # the policy waits while homing
            obs, _, _, _, info = env.step(action)
            if info.get("recovery_handback", False):
                expert.restart(obs, info)
            if expert.done and not info.get("recovery_active", False):
                break
        return info
    finally:
        env.close()


@pytest.mark.parametrize("init_state_id", [40, 43])
def test_rollback_after_a_knock_lets_the_expert_regrasp_and_succeed(init_state_id):
    seed = 5_139_000 + init_state_id - 40  # benchmarks/recovery.py's seeds; without rollback these fail
    blind = knocked_episode(False, init_state_id, seed)
    assert blind["t_anomaly"] >= 0 and blind["anomaly_detected"] and not blind["is_success"]
    recovered = knocked_episode(True, init_state_id, seed)
    assert recovered["t_anomaly"] >= 0 and recovered["recoveries"] >= 1
    assert recovered["is_success"]  # Fetch's own check: the cube is at the goal


def test_homing_target_may_be_a_pose_on_fetch():
    env = FetchPickPlaceEnv()
    obs, _ = env.reset(seed=0)
    eef = obs["robot_state"][9:12].astype(np.float64)
    pose = np.r_[eef + [0.05, 0.0, 0.0], 0.0, 0.0, 0.0, 1.0]
    np.testing.assert_array_equal(
        env.reach_action(obs, pose, close=False), env.reach_action(obs, pose[:3], False)
    )
    with pytest.raises(ValueError, match=r"target of shape \(2,\)"):
        env.reach_action(obs, np.zeros(2), close=False)
    env.close()

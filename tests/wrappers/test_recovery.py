"""Recovery bookkeeping on a stand-in point robot whose 'anomaly' is leaving x < 0.3."""

import gymnasium as gym
import numpy as np
import pytest

from rcnf_gym.wrappers import RCNFMonitorWrapper
from rcnf_gym.wrappers.recovery import ReplanWrapper, StateRollbackWrapper


class PointRobot(gym.Env):
    observation_space = gym.spaces.Dict(
        {
            "points": gym.spaces.Box(-1, 1, (2, 2), np.float32),
            "robot_state": gym.spaces.Box(-np.inf, np.inf, (16,), np.float32),
        }
    )
    action_space = gym.spaces.Box(-1, 1, (7,), np.float32)

    def _obs(self):
        state = np.zeros(16, np.float32)
        state[9:12] = self.pos
        state[15] = 1.0  # identity quaternion (xyzw)
        return {"points": np.zeros((2, 2), np.float32), "robot_state": state}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = np.zeros(3)
        self.sent = []
        return self._obs(), {"task_name": "T"}

    def step(self, action):
        self.sent.append(np.array(action))
        self.pos = self.pos + 0.05 * np.clip(action[:3], -1, 1)
        return self._obs(), 0.0, False, False, {"task_name": "T"}


class BeyondLine:
    """Anomalous (score 10) while the last frame's x is beyond 0.3, normal (0) otherwise."""

    window = 1

    def score(self, batch):
        return np.where(np.asarray(batch["robot_state"])[:, -1, 9] > 0.3, 10.0, 0.0)

    def threshold(self, task):
        return 1.0


def forward_policy(obs):
    return np.array([1, 0, 0, 0, 0, 0, 1], np.float32)


def test_rollback_takes_over_on_detection_and_hands_back_once_normal():
    robot = PointRobot()
    env = StateRollbackWrapper(
        RCNFMonitorWrapper(robot, BeyondLine()), target="last_normal", rise=0.0, min_steps=1
    )
    obs, info = env.reset(seed=0)
    trace = []
    for _ in range(20):
        obs, _, _, _, info = env.step(forward_policy(obs))
        trace.append(
            (round(float(obs["robot_state"][9]), 3), info["recovery_active"], info["recovery_handback"])
        )
    first_alarm = next(i for i, t in enumerate(trace) if t[1])
    assert trace[first_alarm][0] > 0.3  # the alarm came when the robot crossed the line
    handback = next(i for i, t in enumerate(trace) if t[2])
    assert handback > first_alarm and trace[handback][0] <= 0.3 and not trace[handback][1]
    # during recovery the policy's "forward, gripper closed" is replaced by homing with the gripper open
    homing = robot.sent[first_alarm + 1]
    assert homing[0] < 0 and homing[6] == -1.0
    assert info["recoveries"] >= 1


def test_rollback_to_home_goes_back_towards_the_reset_pose():
    robot = PointRobot()
    env = StateRollbackWrapper(RCNFMonitorWrapper(robot, BeyondLine()), target="home", rise=0.0, min_steps=5)
    obs, info = env.reset(seed=0)
    for _ in range(8):
        obs, _, _, _, info = env.step(forward_policy(obs))
    assert info["recovery_active"]
    for _ in range(5):
        obs, _, _, _, info = env.step(forward_policy(obs))
    assert obs["robot_state"][9] < 0.3


def test_replan_default_ends_the_episode_with_a_flag_and_the_callback_sees_the_context():
    env = ReplanWrapper(RCNFMonitorWrapper(PointRobot(), BeyondLine()))
    obs, info = env.reset(seed=0)
    assert info["replan_requested"] is False
    for t in range(1, 20):  # noqa: B007 (t is read after the loop)
        obs, _, terminated, truncated, info = env.step(forward_policy(obs))
        if truncated:
            break
    assert info["replan_requested"] and t == 7  # x = 0.35 > 0.3 at the 7th step
    seen = []
    env = ReplanWrapper(
        RCNFMonitorWrapper(PointRobot(), BeyondLine()), replan=lambda ctx: seen.append(ctx) or "continue"
    )
    obs, _ = env.reset(seed=0)
    for _ in range(8):
        obs, _, _, truncated, info = env.step(forward_policy(obs))
        assert not truncated
    assert [c["step"] for c in seen] == [7, 8] and seen[0]["scores"][-1] == 10.0 and seen[0]["task"] == "T"


def test_bad_arguments_raise_clear_errors():
    env = RCNFMonitorWrapper(PointRobot(), BeyondLine())
    with pytest.raises(ValueError, match="target='origin'"):
        StateRollbackWrapper(env, target="origin")
    bad = ReplanWrapper(env, replan=lambda ctx: "retry")
    obs, _ = bad.reset(seed=0)
    with pytest.raises(ValueError, match="returned 'retry'"):
        for _ in range(10):
            obs, *_ = bad.step(forward_policy(obs))

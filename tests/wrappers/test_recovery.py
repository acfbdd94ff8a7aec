"""Recovery bookkeeping on a stand-in point robot whose 'anomaly' is leaving x < 0.3."""

import gymnasium as gym
import numpy as np
import pytest
from monitor_standins import libero_like_observation_space

from rcnf_gym.wrappers import RCNFMonitorWrapper
from rcnf_gym.wrappers.recovery import ReplanWrapper, StateRollbackWrapper


class PointRobot(gym.Env):
    observation_space = libero_like_observation_space(2)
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

    # the part of the adapter interface (rcnf_gym.envs.adapter) the rollback uses; no scene behind it
    mj_model = mj_data = None

    def reach_action(self, obs, target, close, max_speed=1.0):
        from rcnf_gym.experts.primitives import pose_action

        state = np.asarray(obs["robot_state"], np.float64)
        return pose_action(
            state[9:12], state[12:16], target[:3], target[3:], 1.0 if close else -1.0, max_speed
        )

    def _no_scene(self, *args):
        raise NotImplementedError("the point robot has no scene")

    movable_objects = object_geoms = finger_geoms = gripper_closing = open_gripper = _no_scene
    get_sim_state = set_sim_state = camera_matrix = _no_scene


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
    with pytest.raises(ValueError, match="cooldown=-1"):
        StateRollbackWrapper(env, cooldown=-1)
    with pytest.raises(ValueError, match="max_recoveries=-2"):
        StateRollbackWrapper(env, max_recoveries=-2)
    bad = ReplanWrapper(env, replan=lambda ctx: "retry")
    obs, _ = bad.reset(seed=0)
    with pytest.raises(ValueError, match="returned 'retry'"):
        for _ in range(10):
            obs, *_ = bad.step(forward_policy(obs))


class Always:
    """Every full window is anomalous (a score that never comes back under the threshold)."""

    window = 1

    def score(self, batch):
        return np.full(len(batch["task"]), 10.0)

    def threshold(self, task):
        return 1.0


def homing_starts(env, steps, policy=forward_policy):
    obs, info = env.reset(seed=0)
    starts, handbacks, prev = [], [], False
    for t in range(1, steps + 1):
        obs, _, _, _, info = env.step(policy(obs))
        if info["recovery_active"] and not prev:
            starts.append(t)
        if info["recovery_handback"]:
            handbacks.append(t)
        prev = info["recovery_active"]
    return starts, handbacks, info


def test_cooldown_gives_the_policy_control_after_a_handback_before_a_new_homing():
    env = StateRollbackWrapper(
        RCNFMonitorWrapper(PointRobot(), Always()), min_steps=1, max_steps=5, cooldown=7
    )
    starts, handbacks, info = homing_starts(env, 40)
    assert starts[0] == 1 and handbacks[0] == 6  # a homing that never sees a normal score times out
    # the next homing starts only after `cooldown` steps of policy control
    assert [b - a for a, b in zip(handbacks, starts[1:], strict=False)] == [8] * (len(starts) - 1)
    assert env.timeouts == len(handbacks) and info["recoveries"] == len(starts)
    robot = env.unwrapped
    assert robot.sent[handbacks[0]][0] == 1.0  # the step after the handback is the policy's own action


def test_max_recoveries_leaves_later_alarms_to_the_policy():
    env = StateRollbackWrapper(
        RCNFMonitorWrapper(PointRobot(), Always()), min_steps=1, max_steps=3, cooldown=0, max_recoveries=2
    )
    starts, handbacks, info = homing_starts(env, 30)
    assert len(starts) == 2 and info["recoveries"] == 2 and not info["recovery_active"]
    obs, info = env.reset(seed=1)
    assert info["recoveries"] == 0 and env.timeouts == 0  # counted per episode


def test_without_cooldown_a_score_that_stays_high_restarts_the_homing_at_once():
    env = StateRollbackWrapper(
        RCNFMonitorWrapper(PointRobot(), Always()), min_steps=1, max_steps=3, cooldown=0
    )
    starts, handbacks, _ = homing_starts(env, 20)
    assert [s - h for h, s in zip(handbacks, starts[1:], strict=False)] == [1] * (len(starts) - 1)


def test_handback_then_restart_the_policy_resumes_from_the_homed_pose():
    """The benchmark's flow: pause the policy while homing, re-plan it on the handback step."""

    class Planner:
        def __init__(self):
            self.restarts = []

        def restart(self, obs, info):
            self.restarts.append(float(obs["robot_state"][9]))

        def __call__(self, obs, info):
            return forward_policy(obs)

    robot, planner = PointRobot(), Planner()
    env = StateRollbackWrapper(RCNFMonitorWrapper(robot, BeyondLine()), rise=0.0, min_steps=1, cooldown=5)
    obs, info = env.reset(seed=0)
    handbacks = 0
    for _ in range(30):
        action = np.zeros(7, np.float32) if info["recovery_active"] else planner(obs, info)
        obs, _, _, _, info = env.step(action)
        if info["recovery_handback"]:
            handbacks += 1
            planner.restart(obs, info)
    # re-planned once per handback, each time back on the normal side of the line
    assert handbacks >= 2 and len(planner.restarts) == handbacks
    assert all(x <= 0.3 + 1e-6 for x in planner.restarts)
    assert info["recoveries"] >= handbacks  # and the policy went on from there (and crossed again)

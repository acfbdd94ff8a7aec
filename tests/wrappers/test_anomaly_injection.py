"""Unit tests of the anomaly wrapper's bookkeeping on a tiny stand-in env (physics: test_anomaly_physics.py)."""

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

from rcnf_gym.wrappers import Anomaly, AnomalyInjectionWrapper, GripperOpen, make_anomaly


class ToyArm(gym.Env):
    """A gripper moving 1 cm a step towards an object 10 cm away; closes when the action says so."""

    observation_space = gym.spaces.Dict({"robot_state": gym.spaces.Box(-np.inf, np.inf, (16,), np.float32)})
    action_space = gym.spaces.Box(-1, 1, (7,), np.float32)

    def __init__(self):
        self.spec_task = SimpleNamespace(object_names=("cube", "table"), fixtures=("table",), name="toy")
        self.pose_bodies = {"cube": 0, "table": 1}
        self.actions = []

    def scene_probe(self):
        """Distances to the cube for the anomalies' triggers (a LiberoEnv measures its MuJoCo scene)."""
        arm = self

        class Probe:
            base, objects = arm, ["cube"]

            def nearest(self, point):
                return "cube", float(np.linalg.norm(point - np.array([0.1, 0, 0])))

            def pinched(self, name):
                return False

            def gripper_closing(self, action):
                return action[6] > 0

            def open_gripper(self, action):
                return np.array([*action[:6], -1.0], np.float32)

        return Probe()

    def _obs(self):
        state = np.zeros(16, np.float32)
        state[7], state[8] = 0.04, -0.04
        state[9:12] = [self.x, 0, 0]
        return {"robot_state": state}

    def _info(self):
        return {"object_poses": {"cube": np.array([0.1, 0, 0, 0, 0, 0, 1.0]), "table": np.zeros(7)}}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = 0.0
        return self._obs(), self._info()

    def step(self, action):
        self.actions.append(np.array(action))
        self.x += 0.01
        return self._obs(), 0.0, False, False, self._info()


def policy(obs):
    near = obs["robot_state"][9] > 0.065
    return np.array([1, 0, 0, 0, 0, 0, 1.0 if near else -1.0], np.float32)


def rollout(env, seed, steps=12, options=None):
    obs, info = env.reset(seed=seed, options=options)
    infos = [info]
    for _ in range(steps):
        obs, *_, info = env.step(policy(obs))
        infos.append(info)
    return infos


def test_labels_are_one_exactly_from_t_anomaly_on_and_types_are_stable():
    env = AnomalyInjectionWrapper(ToyArm(), "gripper_open")
    infos = rollout(env, seed=0)
    t_anomaly = infos[-1]["t_anomaly"]
    # the policy first commands "close" at frame 7 (x = 0.07, within 6 cm of the cube): the first
    # frame that action affects is 8
    assert t_anomaly == 8
    assert [i["anomaly_label"] for i in infos] == [int(t >= t_anomaly) for t in range(len(infos))]
    assert [i["t_anomaly"] for i in infos] == [-1] * t_anomaly + [t_anomaly] * (len(infos) - t_anomaly)
    for info in infos:
        assert type(info["anomaly_label"]) is int and type(info["t_anomaly"]) is int
        assert type(info["anomaly_active"]) is bool and info["anomaly_type"] == "gripper_open"


def test_gripper_open_forces_the_gripper_command_open():
    toy = ToyArm()
    env = AnomalyInjectionWrapper(toy, GripperOpen())
    rollout(env, seed=0)
    sent = np.array(toy.actions)
    assert sent[:, 6].max() == -1.0  # the policy asks to close from frame 7 on; the env only sees "open"
    assert policy({"robot_state": np.r_[np.zeros(9), 0.08, np.zeros(6)]})[6] == 1.0


def test_delay_is_drawn_per_seed_and_reproducible():
    env = AnomalyInjectionWrapper(ToyArm(), GripperOpen(delay=(0, 4)))
    first = {s: rollout(env, seed=s)[-1]["t_anomaly"] for s in range(6)}
    again = {s: rollout(env, seed=s)[-1]["t_anomaly"] for s in range(6)}
    assert first == again
    assert set(first.values()) <= set(range(8, 13)) and len(set(first.values())) > 1


class Recording(Anomaly):
    name = "recording"

    def __init__(self):
        super().__init__()
        self.log = []

    def triggered(self, env, obs, info, action):
        return obs["robot_state"][9] >= 0.03

    def start(self, env, obs, info):
        self.log.append("start")

    def undo(self, env):
        self.log.append("undo")


def test_every_reset_undoes_and_a_new_episode_starts_clean():
    anomaly = Recording()
    env = AnomalyInjectionWrapper(ToyArm(), anomaly)
    infos = rollout(env, seed=0, steps=6)
    assert infos[-1]["anomaly_active"] and anomaly.log == ["undo", "start"]
    obs, info = env.reset(seed=1)
    assert anomaly.log[-1] == "undo"
    assert (info["anomaly_label"], info["t_anomaly"], info["anomaly_active"]) == (0, -1, False)
    env.close()
    assert anomaly.log[-1] == "undo"


def test_unknown_anomaly_and_bad_delay_raise_clear_errors():
    with pytest.raises(ValueError, match="unknown anomaly 'earthquake'"):
        make_anomaly("earthquake")
    with pytest.raises(ValueError, match="delay=\\(5, 2\\)"):
        GripperOpen(delay=(5, 2))
    with pytest.raises(ValueError, match="compartment='back'"):
        make_anomaly("spatial_misalignment", compartment="back")


def test_a_class_is_accepted_like_its_name():
    by_class = rollout(AnomalyInjectionWrapper(ToyArm(), GripperOpen, delay=(2, 2)), seed=0)
    by_name = rollout(AnomalyInjectionWrapper(ToyArm(), "gripper_open", delay=(2, 2)), seed=0)
    assert by_class[-1]["t_anomaly"] == by_name[-1]["t_anomaly"] == 10


def test_names_are_accepted_in_several_spellings():
    for spelling in ("slippage", "Slippage", "gripper-open", "GripperOpen", "spatial_misalignment"):
        assert make_anomaly(spelling).name in ("slippage", "gripper_open", "spatial_misalignment")


def test_reset_option_switches_the_anomaly_per_episode_and_nothing_leaks():
    toy = ToyArm()
    env = AnomalyInjectionWrapper(toy, Recording())
    first = rollout(env, seed=0, steps=6)
    recording = env.anomaly
    assert first[-1]["anomaly_active"] and recording.log == ["undo", "start"]

    toy.actions.clear()
    normal = rollout(env, seed=0, options={"anomaly": None})
    assert recording.log[-1] == "undo"  # the previous anomaly's edits are undone before the switch
    assert {(i["anomaly_label"], i["anomaly_type"], i["t_anomaly"], i["anomaly_active"]) for i in normal} == {
        (0, "", -1, False)
    }
    assert max(a[6] for a in toy.actions) == 1.0  # the policy's "close" reaches the env unchanged
    assert env.anomaly_params() == {}
    # the same infos as a wrapper built without an anomaly
    labels = ("anomaly_label", "anomaly_type", "t_anomaly", "anomaly_active")
    fresh = rollout(AnomalyInjectionWrapper(ToyArm(), None), seed=0)
    assert [[i[k] for k in labels] for i in normal] == [[i[k] for k in labels] for i in fresh]

    delayed = {"anomaly": "gripper_open", "anomaly_kwargs": {"delay": (2, 2)}}
    assert rollout(env, seed=0, options=delayed)[-1]["t_anomaly"] == 10  # 8 without the delay
    assert env.anomaly_params() == {"delay": 2, "target": "cube"}
    assert rollout(env, seed=0)[-1]["t_anomaly"] == 10  # the switch holds for later episodes
    assert rollout(env, seed=0, options={"anomaly": "gripper_open"})[-1]["t_anomaly"] == 8


def test_bad_anomaly_reset_options_raise_clear_errors():
    env = AnomalyInjectionWrapper(ToyArm(), "gripper_open")
    with pytest.raises(ValueError, match="anomaly_kwargs=\\{'delay': \\(1, 2\\)\\} without 'anomaly'"):
        env.reset(options={"anomaly_kwargs": {"delay": (1, 2)}})
    with pytest.raises(ValueError, match="given for no anomaly"):
        env.reset(options={"anomaly": "", "anomaly_kwargs": {"delay": (1, 2)}})
    with pytest.raises(ValueError, match="unknown anomaly 'earthquake'"):
        env.reset(options={"anomaly": "earthquake"})

"""The SB3 ``VecEnvWrapper`` monitor, the anomaly penalty and the SB3 policy adapter: scores equal the
gymnasium monitor's on the same seeds and actions across SB3's auto-resets (stand-in env, real book
scene), one batched detector call per step, and an SB3 model driving rcnf-gym rollouts."""

import subprocess
import sys
from functools import partial

import gymnasium as gym
import numpy as np
import pytest
from monitor_standins import Jump, StepDetector, timed_jump
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

from rcnf_gym.data.collect import EpisodeJob
from rcnf_gym.eval.live import run_live
from rcnf_gym.wrappers import (
    AnomalyInjectionWrapper,
    RCNFMonitorWrapper,
    SB3AnomalyPenalty,
    SB3Policy,
    SB3RCNFMonitor,
    sb3_policy_factory,
)

MONITOR_KEYS = {"anomaly_score": float, "anomaly_threshold": float, "anomaly_detected": bool}
# two sub-envs that end at different steps, jump at different frames and have different thresholds
SPECS = [
    {"jump_at": 3, "max_episode_steps": 5, "task": "TASK_A"},  # threshold 1.0
    {"jump_at": 2, "max_episode_steps": 4, "task": "TASK_B"},  # threshold 2.0
]


def assert_monitor_info(info):
    for key, kind in MONITOR_KEYS.items():
        assert type(info[key]) is kind, (key, type(info[key]))


def gym_rollout(env, seed, actions):
    """The gymnasium monitor in the loop an SB3 VecEnv stands for: reset(seed), step, reset() at the
    end of each episode. Returns the first reset info, every step's info and the reset info after
    each step (None where the episode went on)."""
    _, first = env.reset(seed=seed)
    steps, resets = [], []
    for action in actions:
        _, _, terminated, truncated, info = env.step(action)
        steps.append(info)
        resets.append(env.reset()[1] if terminated or truncated else None)
    return first, steps, resets


def keys(info):
    return None if info is None else tuple(info[k] for k in MONITOR_KEYS)


@pytest.mark.parametrize("vec_cls", [DummyVecEnv, SubprocVecEnv])
def test_sb3_monitor_matches_the_gymnasium_monitor_across_auto_resets(vec_cls):
    fns = [partial(timed_jump, **spec) for spec in SPECS]
    if vec_cls is SubprocVecEnv:
        venv = SubprocVecEnv(fns, start_method="spawn")
    else:  # with an SB3 wrapper in between, whose own reset_infos stay empty
        venv = VecMonitor(DummyVecEnv(fns))
    detector = StepDetector()
    monitor = SB3RCNFMonitor(venv, detector)
    actions = np.random.default_rng(0).uniform(-1, 1, (13, 2, 7)).astype(np.float32)
    try:
        monitor.seed(10)
        obs = monitor.reset()
        assert obs["robot_state"][:, 0].tolist() == [0, 0]
        first = [dict(info) for info in monitor.reset_infos]
        steps, resets, dones_seen = [], [], []
        for step_actions in actions:
            obs, _, dones, infos = monitor.step(step_actions)
            assert len(infos) == 2
            for i, info in enumerate(infos):
                assert_monitor_info(info)
                assert dones[i] == ("terminal_observation" in info)
                if dones[i]:
                    assert_monitor_info(monitor.reset_infos[i])
                    assert obs["robot_state"][i, 0] == 0  # the returned obs is the next episode's frame 0
                    assert info["terminal_observation"]["robot_state"][0] == SPECS[i]["max_episode_steps"]
            steps.append(infos)
            resets.append([dict(monitor.reset_infos[i]) if dones[i] else None for i in range(2)])
            dones_seen.append(dones.copy())
    finally:
        monitor.close()

    # one batched call per step: every sub-env's window, plus frame 0 of each episode that just began
    assert [len(c["task"]) for c in detector.calls] == [2] + [2 + int(d.sum()) for d in dones_seen]
    assert detector.calls[0]["task"] == ["TASK_A", "TASK_B"]

    for i, spec in enumerate(SPECS):
        ref_first, ref_steps, ref_resets = gym_rollout(
            RCNFMonitorWrapper(timed_jump(**spec), StepDetector()), 10 + i, actions[:, i]
        )
        assert keys(first[i]) == keys(ref_first)
        assert [keys(s[i]) for s in steps] == [keys(x) for x in ref_steps]
        assert [keys(r[i]) for r in resets] == [keys(x) for x in ref_resets]
        length = spec["max_episode_steps"]
        assert [r[i] is not None for r in resets] == [(k + 1) % length == 0 for k in range(len(actions))]
    # the jump shows only once the window is full (T = 4 frames) and never carries over a reset
    assert [s[0]["anomaly_detected"] for s in steps] == ([False, False, True, True, True] * 3)[:13]
    assert [s[1]["anomaly_detected"] for s in steps] == ([False, False, True, True] * 4)[:13]
    assert {s[1]["anomaly_threshold"] for s in steps} == {2.0}
    assert steps[1][1]["anomaly_score"] == pytest.approx(5.0)  # frame 2 of sub-env 1: jumped, window not full


def test_sb3_monitor_on_the_real_book_scene(book_env):
    """Real LIBERO steps across one SB3 auto-reset: the same scores as the gymnasium monitor."""
    actions = np.random.default_rng(1).uniform(-0.5, 0.5, (8, 7)).astype(np.float32)
    env = gym.wrappers.TimeLimit(book_env, max_episode_steps=5)

    ref_first, ref_steps, ref_resets = gym_rollout(
        RCNFMonitorWrapper(env, StepDetector(key="robot_state"), threshold=0.5), 7, actions
    )
    detector = StepDetector(key="robot_state")
    monitor = SB3RCNFMonitor(DummyVecEnv([lambda: env]), detector, threshold=0.5)  # not closed: shared scene
    monitor.seed(7)
    obs = monitor.reset()
    assert obs["points"].shape == (1, 64, 2) and obs["robot_state"].shape == (1, 16)
    assert keys(monitor.reset_infos[0]) == keys(ref_first)
    assert monitor.reset_infos[0]["init_state_id"] == ref_first["init_state_id"]
    steps, resets = [], []
    for action in actions:
        obs, _, dones, infos = monitor.step(action[None])
        assert_monitor_info(infos[0])
        steps.append(keys(infos[0]))
        resets.append(keys(monitor.reset_infos[0]) if dones[0] else None)
    assert steps == [keys(x) for x in ref_steps] and resets == [keys(x) for x in ref_resets]
    assert [r is not None for r in resets] == [False] * 4 + [True] + [False] * 3
    assert all(s[0] > 0 for s in steps)  # the arm moves: every window shows a change
    assert len(detector.calls) == 1 + len(actions)


def test_penalty_subtracts_the_capped_excess_over_the_threshold():
    venv = DummyVecEnv([partial(timed_jump, **spec) for spec in SPECS])
    env = SB3AnomalyPenalty(SB3RCNFMonitor(venv, StepDetector()), coef=0.5, max_penalty=1.8)
    env.reset()
    seen = set()
    for _ in range(6):
        _, rewards, _, infos = env.step(np.zeros((2, 7), np.float32))
        seen |= {round(info["anomaly_penalty"], 5) for info in infos}
        for i, info in enumerate(infos):
            excess = max(info["anomaly_score"] - info["anomaly_threshold"], 0.0)
            assert info["anomaly_penalty"] == pytest.approx(min(0.5 * excess, 1.8))
            assert rewards[i] == pytest.approx(-info["anomaly_penalty"])  # Jump's own reward is 0
    # a jump (score 5) costs 0.5 * (5 - 1) = 2, capped at 1.8, on TASK_A; 0.5 * (5 - 2) = 1.5 on TASK_B
    assert seen <= {0.0, 1.5, 1.8} and {1.5, 1.8} <= seen


def test_penalty_and_monitor_errors_name_the_problem():
    with pytest.raises(KeyError, match="wrap the VecEnv in SB3RCNFMonitor"):
        env = SB3AnomalyPenalty(DummyVecEnv([timed_jump]))
        env.reset()
        env.step(np.zeros((1, 7), np.float32))
    with pytest.raises(ValueError, match="coef=-1"):
        SB3AnomalyPenalty(DummyVecEnv([timed_jump]), coef=-1)
    env = SB3AnomalyPenalty(SB3RCNFMonitor(DummyVecEnv([timed_jump]), StepDetector(), threshold=float("nan")))
    env.reset()
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.zeros((1, 7), np.float32))
    with pytest.raises(
        ValueError,
        match="its observation space is Box.*not a Dict.*expected an env whose observations are a Dict holding .points.",
    ):
        SB3RCNFMonitor(DummyVecEnv([lambda: gym.make("CartPole-v1")]), StepDetector())

    class NoTask(Jump):
        def _info(self):
            return {}

    with pytest.raises(ValueError, match="reset info has no 'task_name'"):
        SB3RCNFMonitor(DummyVecEnv([NoTask]), StepDetector()).reset()


# ----------------------------------------------------------------------------- the policy adapter
@pytest.fixture(scope="module")
def ppo():
    from stable_baselines3 import PPO

    return PPO("MultiInputPolicy", DummyVecEnv([timed_jump]), n_steps=16, batch_size=16, seed=0, device="cpu")


def test_sb3_policy_drives_a_monitored_rollout(ppo):
    env = RCNFMonitorWrapper(timed_jump(jump_at=3, max_episode_steps=20), StepDetector())
    policy = SB3Policy(ppo)
    obs, info = env.reset(seed=0)
    for _ in range(8):
        action = policy({**obs, "rgb": np.zeros((8, 8, 3), np.uint8)}, info)  # extra keys are dropped
        expected, _ = ppo.predict(obs, deterministic=True)
        assert action.shape == (7,) and action.dtype == np.float32
        np.testing.assert_array_equal(action, expected)
        obs, _, _, _, info = env.step(action)
        assert_monitor_info(info)
    with pytest.raises(KeyError, match=r"observation lacks \['points'\]"):
        policy({"robot_state": obs["robot_state"]}, info)
    with pytest.raises(TypeError, match="expected a stable-baselines3 model"):
        SB3Policy(object())


def test_sb3_policy_factory_loads_a_saved_model_and_plugs_into_run_live(ppo, tmp_path):
    ppo.save(tmp_path / "model.zip")
    factory = sb3_policy_factory(tmp_path / "model.zip", algo="PPO")
    obs, _ = timed_jump().reset(seed=0)
    np.testing.assert_array_equal(factory(5, 123)(obs, {}), ppo.predict(obs, deterministic=True)[0])
    with pytest.raises(ValueError, match="algo='Nope'"):
        sb3_policy_factory(tmp_path / "model.zip", algo="Nope")

    def jump_env(task, max_steps, env_kwargs):
        env = gym.wrappers.TimeLimit(Jump(jump_at=3, length=10**6, success_at=5), max_episode_steps=max_steps)
        return AnomalyInjectionWrapper(env, None)

    jobs = [EpisodeJob(0, 0, seed) for seed in (1, 2, 3)]
    scored, records = run_live(
        {"step": StepDetector()},
        jobs,
        num_envs=2,
        policy_factory=sb3_policy_factory(ppo),
        max_steps=12,
        env_factory=jump_env,
        vectorization="sync",
        progress=False,
    )
    # an SB3 policy has no `done`: each episode runs to max_steps and then counts as finished
    assert [r.length for r in records] == [12, 12, 12] and all(r.kept for r in records)
    assert [len(e.scores) for e in scored["step"]] == [12, 12, 12]


def test_sb3_policy_passes_the_recurrent_state_along():
    class Recurrent:
        def __init__(self):
            self.calls = []

        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            self.calls.append((state, bool(episode_start[0]), deterministic))
            return np.ones(7), len(self.calls)

    model = Recurrent()
    policy = SB3Policy(model, deterministic=False)
    for _ in range(3):
        policy(np.zeros(3), {})
    policy.reset()
    policy(np.zeros(3), {})
    assert model.calls == [(None, True, False), (1, False, False), (2, False, False), (None, True, False)]


def test_importing_the_wrappers_stays_light():
    code = (
        "import sys, rcnf_gym, rcnf_gym.wrappers\n"
        "print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))\n"
        "rcnf_gym.wrappers.SB3RCNFMonitor\n"
        "print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.split("\n")[:2] == ["[]", "['stable_baselines3', 'torch']"], out.stdout + out.stderr


def test_sb3_monitor_score_every_matches_the_gymnasium_monitor():
    fns = [partial(timed_jump, **spec) for spec in SPECS]
    detector = StepDetector()
    monitor = SB3RCNFMonitor(DummyVecEnv(fns), detector, score_every=3)
    actions = np.random.default_rng(1).uniform(-1, 1, (13, 2, 7)).astype(np.float32)
    monitor.seed(10)
    monitor.reset()
    first = [dict(info) for info in monitor.reset_infos]
    steps, resets = [], []
    for step_actions in actions:
        _, _, dones, infos = monitor.step(step_actions)
        steps.append(infos)
        resets.append([dict(monitor.reset_infos[i]) if dones[i] else None for i in range(2)])
        np.testing.assert_array_equal(monitor.last_scores, [info["anomaly_score"] for info in infos])
    monitor.close()
    assert sum(len(c["task"]) for c in detector.calls) < 2 * (
        len(actions) + 1
    )  # not every sub-env every step
    for i, spec in enumerate(SPECS):
        ref_first, ref_steps, ref_resets = gym_rollout(
            RCNFMonitorWrapper(timed_jump(**spec), StepDetector(), score_every=3), 10 + i, actions[:, i]
        )
        assert keys(first[i]) == keys(ref_first)
        assert [keys(s[i]) for s in steps] == [keys(x) for x in ref_steps]
        assert [keys(r[i]) for r in resets] == [keys(x) for x in ref_resets]
    with pytest.raises(ValueError, match="score_every: got 0"):
        SB3RCNFMonitor(DummyVecEnv(fns), detector, score_every=0)

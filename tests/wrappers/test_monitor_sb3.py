"""The gymnasium monitor inside stable-baselines3's VecEnvs (list of infos, auto-reset with
``terminal_observation`` and ``reset_infos``), on the stand-in env and on the real book scene."""

from functools import partial

import gymnasium as gym
import numpy as np
import pytest
from monitor_standins import StepDetector, monitored_jump
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from rcnf_gym.wrappers import RCNFMonitorWrapper

MONITOR_KEYS = {"anomaly_score": float, "anomaly_threshold": float, "anomaly_detected": bool}
EPISODE = 5  # the stand-in's TimeLimit: frames 0-5, the points jump between frames 2 and 3


def plain_rollout(env, seed, actions, keep):
    """The plain gymnasium loop SB3's VecEnvs stand for: reset(seed), step, reset() at episode end.

    Returns, per step, ``keep(info)`` of the step, and ``keep(reset_info)`` where an episode ended
    (None elsewhere), plus the frame-0 info of the first reset.
    """
    _, first = env.reset(seed=seed)
    steps, resets = [], []
    for action in actions:
        _, _, terminated, truncated, info = env.step(action)
        steps.append(keep(info))
        resets.append(keep(env.reset()[1]) if terminated or truncated else None)
    return keep(first), steps, resets


def assert_monitor_info(info):
    for key, kind in MONITOR_KEYS.items():
        assert type(info[key]) is kind, (key, type(info[key]))


@pytest.mark.parametrize("vec_cls", [DummyVecEnv, SubprocVecEnv])
def test_monitor_in_sb3_vec_envs_matches_the_plain_wrapper_across_auto_resets(vec_cls):
    kwargs = {"start_method": "spawn"} if vec_cls is SubprocVecEnv else {}
    venv = vec_cls([partial(monitored_jump, jump_at=3, max_episode_steps=EPISODE)] * 2, **kwargs)
    actions = np.random.default_rng(0).uniform(-1, 1, (2 * EPISODE + 3, 2, 7)).astype(np.float32)
    try:
        venv.seed(10)
        venv.reset()
        for info in venv.reset_infos:
            assert_monitor_info(info)
        first = [info["anomaly_score"] for info in venv.reset_infos]
        scores, detected, resets, terminal = [], [], [], []
        for step_actions in actions:
            _, _, dones, infos = venv.step(step_actions)
            assert len(infos) == 2
            for i, info in enumerate(infos):
                assert_monitor_info(info)
                assert dones[i] == ("terminal_observation" in info)
                if dones[i]:
                    assert_monitor_info(venv.reset_infos[i])
                    terminal.append(info["terminal_observation"]["robot_state"][0])
            scores.append([info["anomaly_score"] for info in infos])
            detected.append([info["anomaly_detected"] for info in infos])
            resets.append([venv.reset_infos[i]["anomaly_score"] if dones[i] else None for i in range(2)])
    finally:
        venv.close()

    # frames 1-5 of each episode; the jump (frames 2-3) shows in the full windows ending at 3, 4, 5,
    # and the window restarts with the new episode (no jump carried over the auto-reset)
    per_episode = [False, False, True, True, True]
    assert [d[0] for d in detected] == (per_episode * 3)[: len(actions)]
    assert terminal == [EPISODE] * 4  # the terminal observation is the episode's last frame (frame 5)

    for i in range(2):  # the same scores as the plain gymnasium wrapper on the same seeds and actions
        ref_first, ref_steps, ref_resets = plain_rollout(
            monitored_jump(jump_at=3, max_episode_steps=EPISODE), 10 + i, actions[:, i], lambda x: x
        )
        assert first[i] == ref_first["anomaly_score"]
        assert [s[i] for s in scores] == [x["anomaly_score"] for x in ref_steps]
        assert [r[i] for r in resets] == [None if x is None else x["anomaly_score"] for x in ref_resets]
        assert [r[i] is not None for r in resets] == [(k + 1) % EPISODE == 0 for k in range(len(actions))]


def test_monitor_on_the_real_book_scene_in_dummy_vec_env(book_env):
    """A few real steps across one SB3 auto-reset: the same scores as the plain wrapper."""
    actions = np.random.default_rng(1).uniform(-0.5, 0.5, (8, 7)).astype(np.float32)

    def make():
        env = gym.wrappers.TimeLimit(book_env, max_episode_steps=5)
        return RCNFMonitorWrapper(env, StepDetector(key="robot_state"), threshold=0.5)

    def keep(info):
        return info["anomaly_score"], info["anomaly_detected"], info["init_state_id"]

    ref_first, ref_steps, ref_resets = plain_rollout(make(), 7, actions, keep)

    venv = DummyVecEnv([make])  # not closed: the scene is the session's shared one
    venv.seed(7)
    obs = venv.reset()
    assert obs["points"].shape == (1, 64, 2) and obs["robot_state"].shape == (1, 16)
    assert keep(venv.reset_infos[0]) == ref_first
    steps, resets = [], []
    for action in actions:
        obs, _, dones, infos = venv.step(action[None])
        assert_monitor_info(infos[0])
        assert infos[0]["task_name"] == book_env.spec_task.name
        steps.append(keep(infos[0]))
        resets.append(keep(venv.reset_infos[0]) if dones[0] else None)
        if dones[0]:
            assert infos[0]["terminal_observation"]["points"].shape == (64, 2)
    assert steps == ref_steps and resets == ref_resets
    assert [r is not None for r in resets] == [False] * 4 + [True] + [False] * 3
    assert all(s[0] > 0 for s in steps)  # the arm moves: every window shows a change

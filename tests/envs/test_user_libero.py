"""``from_libero``: a LIBERO ``OffScreenRenderEnv`` the user built, with its own observation keys
kept and the project's added, observing exactly as ``LiberoEnv`` does on the same scene."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rcnf_gym.envs.suites import suite_task


def _raw_env(suite="libero_spatial", k=2, **kwargs):
    from libero.libero import get_libero_path
    from libero.libero.envs import OffScreenRenderEnv

    spec = suite_task(suite, k)
    bddl = f"{get_libero_path('bddl_files')}/{spec.suite}/{spec.name}.bddl"
    return OffScreenRenderEnv(bddl_file_name=bddl, camera_heights=96, camera_widths=96, **kwargs), spec


@pytest.fixture(scope="module")
def user_env():
    from rcnf_gym.envs import from_libero

    raw, spec = _raw_env(hard_reset=False)
    env = from_libero(raw, settle_steps=2)  # each step renders both cameras: ~0.1 s without a GPU
    yield env, raw, spec
    env.close()
    raw.close()


def test_keeps_the_user_s_observation_keys_and_adds_the_project_s(user_env):
    env, raw, spec = user_env
    obs, info = env.reset(seed=0, options={"init_state_id": 1})
    assert {"agentview_image", "robot0_eye_in_hand_image", "robot0_eef_pos", "robot_state", "points"} <= set(
        obs
    )
    assert obs["agentview_image"].shape == (96, 96, 3) and obs["points"].shape == (64, 2)
    assert info["task_name"] == spec.name and env.unwrapped.horizon == 220
    # LIBERO's own keys are as LIBERO gives them: its eef position is one 2 ms substep old
    np.testing.assert_allclose(obs["robot0_eef_pos"], obs["robot_state"][9:12], atol=0.01)
    check_env(env)


def test_observes_exactly_as_libero_env_on_the_same_seed_and_actions(user_env):
    from rcnf_gym.envs.libero_env import LiberoEnv

    env, raw, spec = user_env
    ref = LiberoEnv(task=spec.name, settle_steps=2)
    try:
        actions = np.random.default_rng(0).uniform(-1, 1, (15, 7))
        pairs = [
            (
                env.reset(seed=3, options={"init_state_id": 4})[0],
                ref.reset(seed=3, options={"init_state_id": 4})[0],
            )
        ]
        pairs += [(env.step(a)[0], ref.step(a)[0]) for a in actions]
        for mine, theirs in pairs:
            assert np.array_equal(mine["robot_state"], theirs["robot_state"])
            assert np.array_equal(mine["points"], theirs["points"])
    finally:
        ref.close()


def test_a_hard_resetting_env_is_followed_to_its_new_scene():
    from rcnf_gym.envs import from_libero

    raw, _ = _raw_env("libero_object", 0)  # LIBERO's default: a new MuJoCo scene at every reset
    env = from_libero(raw)
    try:
        env.reset(seed=0)
        first_sim = env.unwrapped.sim
        obs, info = env.reset(seed=1)
        assert env.unwrapped.sim is raw.sim and raw.sim is not first_sim
        obs, *_ = env.step(np.zeros(7))
        assert env.observation_space.contains(obs) and info["object_poses"]["basket_1"].shape == (7,)
    finally:
        env.close()
        raw.close()


def test_the_task_is_checked_against_the_env_s_bddl(user_env):
    from rcnf_gym.envs import from_libero

    env, raw, spec = user_env
    with pytest.raises(ValueError, match="but the LIBERO env runs"):
        from_libero(raw, task=5)
    with pytest.raises(TypeError, match="is not a LIBERO env"):
        from_libero(object())

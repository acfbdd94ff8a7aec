import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rcnf_gym  # noqa: F401  (registers the ids)
from rcnf_gym.envs.libero_env import ROBOT_STATE_DIM
from rcnf_gym.envs.tasks import LIBERO10_TASKS


def _rollout(env, seed, init_state_id, actions):
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    frames = [obs]
    for a in actions:
        frames.append(env.step(a)[0])
    return frames, info


def test_observation_layout(book_env):
    obs, info = book_env.reset(seed=0)
    assert obs["robot_state"].shape == (ROBOT_STATE_DIM,) and obs["robot_state"].dtype == np.float32
    assert obs["points"].shape == (64, 2) and obs["points"].dtype == np.float32
    assert np.all(np.abs(obs["points"]) <= 1.0)
    assert book_env.observation_space.contains(obs)
    assert "rgb" not in obs
    assert info["task_index"] == 5 and info["task_prompt"].startswith("pick up the book")
    assert 0 <= info["init_state_id"] < 50
    assert set(info["object_poses"]) >= {"black_book_1", "desk_caddy_1"}
    assert info["object_poses"]["black_book_1"].shape == (7,)
    assert info["is_success"] is False


def test_check_env_passes_on_the_book_task(book_env):
    check_env(book_env, skip_render_check=False)


@pytest.mark.slow
@pytest.mark.parametrize("task", [t.index for t in LIBERO10_TASKS if t.index != 5])
def test_check_env_passes_on_every_task(task):
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=task)
    try:
        check_env(env)
        obs, info = env.reset(seed=0)
        # living-room objects can stand partly outside the agentview image: clipped, counted, a minority
        assert env.observation_space.contains(obs) and info["points_clipped"] <= env.num_points // 4
    finally:
        env.close()


def test_same_seed_and_actions_give_identical_observations(book_env):
    actions = np.random.default_rng(0).uniform(-1, 1, (12, 7)).astype(np.float32)
    first, _ = _rollout(book_env, 7, 4, actions)
    book_env.reset(seed=99)  # something in between
    second, _ = _rollout(book_env, 7, 4, actions)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a["robot_state"], b["robot_state"])
        np.testing.assert_array_equal(a["points"], b["points"])


def test_init_state_is_drawn_from_np_random(book_env):
    ids = {book_env.reset(seed=s)[1]["init_state_id"] for s in range(8)}
    assert len(ids) > 3
    assert book_env.reset(seed=3)[1]["init_state_id"] == book_env.reset(seed=3)[1]["init_state_id"]


def test_objects_are_settled_before_the_first_observation(book_env):
    book_env.reset(seed=0, options={"init_state_id": 0})
    book_z = book_env.object_poses()["black_book_1"][2]
    for _ in range(5):
        book_env.step(np.array([0, 0, 0, 0, 0, 0, -1], np.float32))
    assert abs(book_env.object_poses()["black_book_1"][2] - book_z) < 2e-3


def test_consecutive_episodes_do_not_leak_state(book_env):
    reference, _ = _rollout(book_env, 0, 3, np.zeros((3, 7), np.float32))
    # an episode that closes the gripper, moves the arm and edits the model
    book_env.reset(seed=5, options={"init_state_id": 9})
    book_env.model.geom_friction[:] = 0.0
    book_env.model.geom_priority[:] = 1
    for _ in range(20):
        book_env.step(np.array([0.5, -0.5, -0.5, 0.1, 0, 0, 1], np.float32))
    again, _ = _rollout(book_env, 0, 3, np.zeros((3, 7), np.float32))
    assert book_env.snapshot.changed_fields() == []
    for a, b in zip(reference, again, strict=True):
        np.testing.assert_array_equal(a["robot_state"], b["robot_state"])
        np.testing.assert_array_equal(a["points"], b["points"])


def test_reset_is_fast(book_env):
    import time

    book_env.reset(seed=0)
    start = time.perf_counter()
    for s in range(3):
        book_env.reset(seed=s)
    # a hard reset (rebuilding the simulation) takes 1-4 s; a fast one a small fraction of that
    assert (time.perf_counter() - start) / 3 < 1.0


def test_render_and_rgb_observation(book_env):
    book_env.reset(seed=0)
    frame = book_env.render()
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # a real picture, not a blank buffer


def test_truncates_at_the_horizon_and_terminates_on_success(book_env):
    book_env.reset(seed=0)
    saved = book_env.horizon
    book_env.horizon = 3
    try:
        flags = [book_env.step(np.zeros(7, np.float32))[3] for _ in range(3)]
    finally:
        book_env.horizon = saved
    assert flags == [False, False, True]


@pytest.mark.parametrize(
    "options, match",
    [
        ({"init_state_id": 50}, "init_state_id=50"),
        ({"init_state_id": -1}, "init_state_id=-1"),
        ({"init_state_id": "3"}, "init_state_id='3'"),
        ({"init_state": 3}, "unknown reset options \\['init_state'\\]"),
    ],
)
def test_bad_reset_options_raise_clear_errors(book_env, options, match):
    with pytest.raises(ValueError, match=match):
        book_env.reset(seed=0, options=options)


@pytest.mark.parametrize(
    "action, match",
    [(np.zeros(6), "shape \\(6,\\)"), (np.full(7, np.nan), "NaN")],
)
def test_bad_actions_raise_clear_errors(book_env, action, match):
    book_env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        book_env.step(action)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"task": "open the fridge"}, "unknown task 'open the fridge'"),
        ({"task": 5, "point_source": "sam2"}, "point_source='sam2'"),
        ({"task": 5, "num_points": 1}, "num_points=1"),
        ({"task": 5, "render_mode": "human"}, "render_mode='human'"),
    ],
)
def test_bad_constructor_arguments_raise_before_building_a_scene(kwargs, match):
    from rcnf_gym.envs.libero_env import LiberoEnv

    with pytest.raises(ValueError, match=match):
        LiberoEnv(**kwargs)


def test_gym_make_in_a_fresh_process():
    import subprocess
    import sys

    code = (
        "import gymnasium as gym, sys\n"
        "env = gym.make('rcnf_gym:Libero10-v0', task=5)\n"
        "obs, info = env.reset(seed=0)\n"
        "assert env.spec.max_episode_steps == 520 and obs['points'].shape == (64, 2)\n"
        "env.close(); env.close()\n"
        "print('ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("ok")


def test_import_stays_light():
    import subprocess
    import sys

    code = "import sys, rcnf_gym, rcnf_gym.envs; print(sorted(m for m in ('torch', 'mujoco', 'robosuite') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_async_vector_env_steps_and_stacks_observations():
    # spawn, not fork: a forked child inherits the parent's EGL context and MuJoCo threads and can hang
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("rcnf_gym:Libero10-v0", task=5)] * 2, context="spawn")
    try:
        obs, infos = envs.reset(seed=[0, 1])
        assert obs["points"].shape == (2, 64, 2) and obs["robot_state"].shape == (2, 16)
        obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
        assert obs["points"].shape == (2, 64, 2) and rewards.shape == (2,)
        assert infos["task_index"].tolist() == [5, 5]
        assert not np.array_equal(obs["points"][0], obs["points"][1])
    finally:
        envs.close()


def test_close_is_safe_twice():
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=2)
    env.close()
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.reset(seed=0)


def test_renders_its_own_picture_after_another_renderer_in_the_process(book_env):
    import mujoco

    book_env.reset(seed=0)
    expected = book_env.render()
    # another GL context made current, then freed, leaves none current: robosuite alone would
    # render into nothing
    other = mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>"), 16, 16)
    other.render()
    other.close()
    np.testing.assert_array_equal(book_env.render(), expected)

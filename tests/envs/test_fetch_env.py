"""FetchPickPlaceEnv: the shared observation layout, fixed layouts per init state, projection, errors."""

import gymnasium as gym
import numpy as np
import pytest

import rcnf_gym  # noqa: F401  (registers the ids)
from rcnf_gym.envs.adapter import ROBOT_STATE_LAYOUT, RobotSceneAdapter, adapter_for
from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv
from rcnf_gym.envs.points import subtree_geoms


@pytest.fixture(scope="module")
def fetch():
    env = FetchPickPlaceEnv(terminate_on_success=False)
    yield env
    env.close()


def test_observations_are_in_the_space_with_the_shared_robot_state_layout(fetch):
    obs, info = fetch.reset(seed=0, options={"init_state_id": 3})
    assert fetch.observation_space.contains(obs)
    assert obs["points"].shape == (64, 2) and obs["robot_state"].shape == (16,)
    state = obs["robot_state"].astype(np.float64)
    grip = fetch.data.site_xpos[fetch._grip_site]
    np.testing.assert_allclose(state[ROBOT_STATE_LAYOUT["eef_pos"]], grip, atol=1e-6)
    assert abs(np.linalg.norm(state[ROBOT_STATE_LAYOUT["eef_quat"]]) - 1.0) < 1e-5
    assert info["points_clipped"] == 0
    assert set(info["object_poses"]) == {"object0", "target"}
    assert info["task_name"] == "FetchPickAndPlace" and info["init_state_id"] == 3
    assert isinstance(fetch, RobotSceneAdapter)
    made = gym.make("FetchPickPlace-v0")
    try:
        assert adapter_for(made) is made.unwrapped  # through gym.make's wrappers
    finally:
        made.close()
    from rcnf_gym.envs.camera import pixels_to_normalised, project_to_pixels

    cube = info["object_poses"]["object0"][:3]
    centre = pixels_to_normalised(project_to_pixels(cube[None], fetch.camera_matrix()), 128, 128)[0]
    np.testing.assert_allclose(centre, obs["points"][:32].mean(0), atol=0.05)  # the points sit on the cube


def test_an_init_state_is_one_fixed_layout_whatever_the_seed(fetch):
    a, info_a = fetch.reset(seed=1, options={"init_state_id": 7})
    b, info_b = fetch.reset(seed=2, options={"init_state_id": 7})
    c, info_c = fetch.reset(seed=1, options={"init_state_id": 8})
    np.testing.assert_array_equal(a["points"], b["points"])
    np.testing.assert_array_equal(info_a["object_poses"]["target"], info_b["object_poses"]["target"])
    assert not np.allclose(info_a["object_poses"]["object0"][:2], info_c["object_poses"]["object0"][:2])


def test_cube_points_land_on_the_cube_in_the_rendered_image():
    env = FetchPickPlaceEnv(camera_height=96, camera_width=96)
    try:
        obs, _ = env.reset(seed=0, options={"init_state_id": 0})
        import mujoco

        renderer = mujoco.Renderer(env.model, 96, 96)
        renderer.enable_segmentation_rendering()
        renderer.update_scene(env.data, camera=env.camera_name)
        seg = renderer.render()
        renderer.close()
        cube_geoms = subtree_geoms(env.model, env._body("object0"), collision_only=False)
        mask = np.isin(seg[..., 0], cube_geoms) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)
        cube = obs["points"][: env.layout.counts[0]]
        cols = np.clip(((cube[:, 0] + 1) / 2 * 96).astype(int), 0, 95)
        rows = np.clip(((cube[:, 1] + 1) / 2 * 96).astype(int), 0, 95)
        near = [
            mask[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2].any() for r, c in zip(rows, cols, strict=True)
        ]
        assert mask.sum() > 4 and np.mean(near) > 0.9, (mask.sum(), np.mean(near))
    finally:
        env.close()


def test_sim_state_round_trip_restores_the_scene_and_goal(fetch):
    obs, info = fetch.reset(seed=0, options={"init_state_id": 5})
    state = fetch.get_sim_state()
    for _ in range(5):
        fetch.step(np.array([1, 0, -1, -1], np.float32))
    fetch.reset(seed=0, options={"init_state_id": 6})
    fetch.set_sim_state(state)
    np.testing.assert_allclose(fetch.robot_state(), obs["robot_state"], atol=1e-6)
    np.testing.assert_allclose(fetch.goal, info["object_poses"]["target"][:3])
    with pytest.raises(ValueError, match="expected"):
        fetch.set_sim_state(state[:-1])


def test_bad_input_gets_a_clear_error(fetch):
    fetch.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(7,\).*expected \(4,\)"):
        fetch.step(np.zeros(7))
    with pytest.raises(ValueError, match="NaN"):
        fetch.step(np.array([np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="init_state_id=50"):
        fetch.reset(options={"init_state_id": 50})
    with pytest.raises(ValueError, match="unknown reset options"):
        fetch.reset(options={"init_state": 1})
    with pytest.raises(ValueError, match="libero task"):
        FetchPickPlaceEnv(task=5)
    with pytest.raises(ValueError, match="point_source='segmentation'"):
        FetchPickPlaceEnv(point_source="segmentation")


def test_registered_ids_build_fetch_behind_a_time_limit():
    env = gym.make("FetchAnomaly-Slippage-v0")
    try:
        assert env.spec.max_episode_steps == 100
        assert env.unwrapped.spec_task.family == "fetch"
        _, info = env.reset(seed=0)
        assert info["anomaly_type"] == "slippage" and info["t_anomaly"] == -1
    finally:
        env.close()

import numpy as np
import pytest

from rcnf_gym.envs.camera import pixels_to_normalised
from rcnf_gym.envs.points import evenly_spaced, split_points


def test_split_points_is_even_and_complete():
    for n, k in [(64, 2), (64, 3), (64, 4), (10, 3)]:
        counts = split_points(n, k)
        assert sum(counts) == n and max(counts) - min(counts) <= 1


def test_split_points_rejects_too_few_points():
    with pytest.raises(ValueError, match="num_points=2"):
        split_points(2, 3)


def test_evenly_spaced_covers_the_range_deterministically():
    idx = evenly_spaced(5, 125)
    assert idx.tolist() == [0, 25, 50, 75, 100]
    assert evenly_spaced(4, 2).tolist() == [0, 0, 1, 1]


def test_normalised_coordinates_span_minus_one_to_one():
    px = np.array([[0.0, 0.0], [128.0, 128.0], [64.0, 32.0]])
    assert pixels_to_normalised(px, 128, 128).tolist() == [[-1, -1], [1, 1], [0, -0.5]]


def _object_pixels(env, points):
    """Points of each object in pixel (row, col) of the upright image."""
    cols = ((points[:, 0] + 1) / 2 * env.camera_width).astype(int).clip(0, env.camera_width - 1)
    rows = ((points[:, 1] + 1) / 2 * env.camera_height).astype(int).clip(0, env.camera_height - 1)
    return rows, cols


def test_projected_object_centroid_falls_inside_its_segmentation_mask(book_seg_env):
    env = book_seg_env
    env.reset(seed=0, options={"init_state_id": 0})
    labels = env.point_source.render_segmentation(env.sim)
    geometry, _ = env.point_source.fallback(env.sim)
    for k, name in enumerate(env.layout.names):
        mine = geometry[env.layout.object_index == k]
        rows, cols = _object_pixels(env, mine.mean(axis=0, keepdims=True))
        assert labels[rows[0], cols[0]] == k, f"centroid of {name} is not inside its mask"
        # the other objects' masks do not contain it
        assert (labels == k).sum() > 20


def test_segmentation_renders_in_its_own_gl_context_after_another_renderer(book_seg_env):
    import mujoco

    env = book_seg_env
    env.reset(seed=0, options={"init_state_id": 0})
    expected = env.point_source.render_segmentation(env.sim)
    other = mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>"), 16, 16)
    other.render()
    other.close()  # no GL context is current now
    np.testing.assert_array_equal(env.point_source.render_segmentation(env.sim), expected)


def test_both_point_sources_agree_on_mean_position_per_object(book_seg_env):
    env = book_seg_env
    for init_state_id in (0, 7):
        obs, info = env.reset(seed=0, options={"init_state_id": init_state_id})
        assert info["points_visible"].all()
        geometry, _ = env.point_source.fallback(env.sim)
        for k, name in enumerate(env.layout.names):
            sel = env.layout.object_index == k
            diff_px = np.abs(geometry[sel].mean(0) - obs["points"][sel].mean(0)) * env.camera_width / 2
            assert diff_px.max() < 4.0, f"{name}: sources differ by {diff_px} px"


def test_segmentation_keeps_last_points_of_a_hidden_object(book_seg_env):
    env = book_seg_env
    obs, _ = env.reset(seed=1, options={"init_state_id": 2})
    source = env.point_source
    saved = source.render_segmentation
    try:
        source.render_segmentation = lambda sim: np.full((env.camera_height, env.camera_width), -1)
        points, info = source(env.sim)
    finally:
        source.render_segmentation = saved
    assert not info["points_visible"].any()
    np.testing.assert_array_equal(points, obs["points"])


def test_plain_mujoco_camera_matrix_is_robosuites(book_env):
    """Both robot families project through one function; on LIBERO it gives robosuite's own matrix."""
    from robosuite.utils.camera_utils import get_camera_transform_matrix

    from rcnf_gym.envs.camera import mujoco_camera_transform

    book_env.reset(seed=0, options={"init_state_id": 0})
    ours = mujoco_camera_transform(book_env.mj_model, book_env.mj_data, "agentview", 96, 128)
    theirs = get_camera_transform_matrix(book_env.sim, "agentview", 96, 128)
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="camera_name='nope'"):
        mujoco_camera_transform(book_env.mj_model, book_env.mj_data, "nope", 96, 128)


def test_libero_env_implements_the_adapter_interface(book_env):
    from rcnf_gym.envs.adapter import RobotSceneAdapter, adapter_for

    assert isinstance(book_env, RobotSceneAdapter) and adapter_for(book_env) is book_env
    assert book_env.movable_objects() == ["black_book_1"]
    fingers, sides = book_env.finger_geoms()
    assert len(fingers) == 4 and sorted(set(sides.tolist())) == [1, 2]
    assert book_env.gripper_closing(np.array([0, 0, 0, 0, 0, 0, 1.0]))
    assert book_env.open_gripper(np.ones(7))[6] == -1.0
    np.testing.assert_array_equal(book_env.camera_matrix(), book_env.point_source.transform)
    with pytest.raises(TypeError, match="does not implement RobotSceneAdapter"):
        adapter_for(object())

"""The registered LiberoAnomaly-* ids: gymnasium's checker, vector envs, info types."""

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

import rcnf_gym  # noqa: F401
from rcnf_gym.envs.registration import ANOMALY_IDS, DEFAULT_TASKS
from rcnf_gym.wrappers import AnomalyInjectionWrapper

LABEL_KEYS = ("anomaly_label", "anomaly_type", "t_anomaly", "anomaly_active")


def test_every_anomaly_id_is_registered_with_the_libero_kwargs():
    for env_id, anomaly in ANOMALY_IDS.items():
        spec = gym.spec(env_id)
        assert spec.kwargs["anomaly"] == anomaly and spec.max_episode_steps == 520
    assert "anomaly" not in gym.spec("LiberoAnomaly-v0").kwargs


@pytest.mark.parametrize("anomaly", sorted(set(ANOMALY_IDS.values())))
def test_check_env_passes_with_each_anomaly(book_env, microwave_env, anomaly):
    scene = microwave_env if DEFAULT_TASKS.get(anomaly) == 9 else book_env
    env = AnomalyInjectionWrapper(scene, anomaly)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert all(key in info for key in LABEL_KEYS) and info["anomaly_type"] == anomaly


def test_gym_make_builds_each_id():
    env = gym.make("LiberoAnomaly-v0", task=5, anomaly="gripper_open")
    try:
        obs, info = env.reset(seed=0)
        assert info["anomaly_type"] == "gripper_open" and env.observation_space.contains(obs)
    finally:
        env.close()


def test_anomaly_wrappers_work_inside_async_vector_env():
    envs = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("rcnf_gym:LiberoAnomaly-Slippage-v0", task=5)] * 2, context="spawn"
    )
    try:
        obs, infos = envs.reset(seed=[0, 1])
        assert infos["anomaly_label"].tolist() == [0, 0] and infos["t_anomaly"].tolist() == [-1, -1]
        for _ in range(3):
            obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
        assert obs["points"].shape == (2, 64, 2)
        assert infos["anomaly_label"].dtype.kind == "i" and infos["anomaly_active"].dtype == bool
        assert list(infos["anomaly_type"]) == ["slippage", "slippage"]
    finally:
        envs.close()


def test_spatial_misalignment_needs_the_book_task():
    from rcnf_gym.envs.tasks import resolve_task
    from rcnf_gym.wrappers import make_anomaly
    from rcnf_gym.wrappers.anomaly_injection import check_applies

    anomaly = make_anomaly("spatial_misalignment")

    class NotBook:
        unwrapped = type("U", (), {"spec_task": resolve_task(4)})()

    with pytest.raises(
        ValueError, match=r"'spatial_misalignment' does not apply to task 4 .*indices \[5, 10, 11, 12\]"
    ):
        check_applies(anomaly, NotBook())

"""stable-baselines3's own ``check_env`` on every registered env id.

SB3's checker passes on all of them; its one advisory warning is that ``points`` is ``(N, 2)``
rather than a 1-D vector. That is the paper's point-set layout, which the detectors read, and
``MultiInputPolicy`` flattens it, so the shape stays; the tests pin that it is the only warning.
The Fetch ids (gymnasium-robotics) each build their own scene.
The fast LIBERO test builds each id through ``gym.make`` (its own wrappers and kwargs) around the
session's book scene; the slow one builds every id's own scene.
"""

import warnings

import gymnasium as gym
import pytest
from stable_baselines3.common.env_checker import check_env

import rcnf_gym  # noqa: F401  (registers the ids)
import rcnf_gym.envs.libero_env as libero_env
from rcnf_gym.envs.registration import ANOMALY_IDS, DEFAULT_TASKS, FETCH_ANOMALY_IDS

ENV_IDS = ["Libero10-v0", "LiberoAnomaly-v0", *ANOMALY_IDS]
TASK_OF = {env_id: DEFAULT_TASKS.get(ANOMALY_IDS.get(env_id), 5) for env_id in ENV_IDS}
"""the book task, but the microwave task (9) for an anomaly that needs its door"""
POINTS_SHAPE_WARNING = "Your observation points has an unconventional shape"


def sb3_warnings(env) -> list[str]:
    """Run SB3's ``check_env`` (which raises on a failure) and return SB3's own warnings."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    return [str(w.message) for w in caught if "stable_baselines3" in w.filename]


def assert_only_the_points_shape_warning(messages):
    assert len(messages) == 1 and messages[0].startswith(POINTS_SHAPE_WARNING), messages


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env_passes_on_every_id(env_id, book_env, microwave_env, monkeypatch):
    task = TASK_OF[env_id]
    scene = microwave_env if task == 9 else book_env

    def shared_scene(**kwargs):
        assert kwargs == {"task": task, "horizon": None}, kwargs
        return scene

    monkeypatch.setattr(libero_env, "LiberoEnv", shared_scene)
    monkeypatch.setattr(scene, "spec", scene.spec)  # gym.make sets the shared scene's spec: undo it
    env = gym.make(env_id, task=task)  # not closed: the scene is the session's shared one
    assert env.unwrapped is scene
    assert_only_the_points_shape_warning(sb3_warnings(env))


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env_passes_on_every_id_with_its_own_scene(env_id):
    env = gym.make(env_id, task=TASK_OF[env_id])
    try:
        assert_only_the_points_shape_warning(sb3_warnings(env))
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ["FetchPickPlace-v0", "FetchAnomaly-v0", *FETCH_ANOMALY_IDS])
def test_sb3_check_env_passes_on_every_fetch_id(env_id):
    env = gym.make(env_id)  # a Fetch scene builds in well under a second: each id gets its own
    try:
        assert_only_the_points_shape_warning(sb3_warnings(env))
    finally:
        env.close()

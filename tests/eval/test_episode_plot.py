import numpy as np
import pytest

from rcnf_gym.data.episodes import EpisodeFileError, write_episode_file
from rcnf_gym.eval.episode_plot import load_episode, plot_episode, render_frames, save_frame_strip, save_gif


def recorded_episode(env, steps=6):
    """A short real episode of the book scene with its MuJoCo states."""
    obs, info = env.reset(seed=3, options={"init_state_id": 2})
    rec = {
        k: []
        for k in (
            "actions",
            "robot_state",
            "points",
            "object_poses",
            "phase",
            "is_success",
            "states",
            "anomaly_label",
        )
    }
    for t in range(steps):
        action = np.array([0, 0, -1, 0, 0, 0, -1], np.float32)
        rec["actions"].append(action)
        rec["robot_state"].append(obs["robot_state"])
        rec["points"].append(obs["points"])
        rec["object_poses"].append(
            [info["object_poses"]["black_book_1"], info["object_poses"]["desk_caddy_1"]]
        )
        rec["phase"].append("approach")
        rec["is_success"].append(False)
        rec["states"].append(env.libero.get_sim_state())
        rec["anomaly_label"].append(int(t >= 4))
        obs, _, _, _, info = env.step(action)
    episode = {k: np.asarray(v) for k, v in rec.items()}
    episode["anomaly_label"] = episode["anomaly_label"].astype(np.int8)
    episode["object_names"] = ["black_book_1", "desk_caddy_1"]
    episode["attrs"] = {
        "task_index": 5,
        "seed": 3,
        "init_state_id": 2,
        "prompt": "book",
        "t_anomaly": 4,
        "anomaly_type": "slippage",
    }
    return episode


def test_plot_and_replayed_frames(book_env, tmp_path):
    path = tmp_path / "eps.h5"
    write_episode_file(path, [("ep_a", recorded_episode(book_env))], {})
    name, episode = load_episode(path, 0)
    assert name == "ep_a" and load_episode(path, "ep_a")[0] == "ep_a"
    png = plot_episode(name, episode, tmp_path / "plot.png")
    assert png.stat().st_size > 10_000
    frames = render_frames(episode, every=5, size=64)
    assert len(frames) == 2 and frames[0].shape == (64, 64, 3)
    assert not np.array_equal(frames[0], frames[1])  # the arm moved down between them
    assert save_frame_strip(frames, tmp_path / "strip.png").is_file()
    assert save_gif(frames, tmp_path / "ep.gif").is_file()


def test_missing_episode_is_a_clear_error(book_env, tmp_path):
    path = tmp_path / "eps.h5"
    write_episode_file(path, [("ep_a", recorded_episode(book_env, steps=2))], {})
    with pytest.raises(EpisodeFileError, match="episode 3 out of range"):
        load_episode(path, 3)
    with pytest.raises(EpisodeFileError, match="no episode 'nope'"):
        load_episode(path, "nope")

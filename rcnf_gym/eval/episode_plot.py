"""Looking at one recorded episode: a time plot, and frames rendered on demand from its states.

``rcnf-gym show-episode FILE --episode K`` plots the height of each object of interest, the gripper
opening, the expert phase and (for benchmark rollouts) the anomaly label over time, with
``t_anomaly`` marked; ``--frames`` / ``--gif`` replay the recorded MuJoCo states in the real scene
and save a frame strip or a short agentview animation.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rcnf_gym.data.episodes import EpisodeFileError, open_episode_file, read_episode


def load_episode(path: str | Path, episode: int | str) -> tuple[str, dict[str, Any]]:
    """An episode by position (``int``) or group name."""
    with open_episode_file(path) as f:
        names = sorted(f["episodes"])
        if isinstance(episode, str) and not episode.isdigit():
            if episode not in names:
                raise EpisodeFileError(
                    f"no episode {episode!r} in {str(path)!r}; it has {len(names)} episodes"
                )
            name = episode
        else:
            k = int(episode)
            if not 0 <= k < len(names):
                raise EpisodeFileError(
                    f"episode {k} out of range: {str(path)!r} has {len(names)} episodes (0-{len(names) - 1})"
                )
            name = names[k]
        return name, read_episode(f["episodes"][name])


def plot_episode(name: str, episode: dict[str, Any], out: str | Path) -> Path:
    """Object heights, gripper opening, phases and anomaly label over time, saved as a PNG."""
    from rcnf_gym.plotting import pyplot, save_figure

    plt = pyplot()

    attrs = episode["attrs"]
    t = np.arange(len(episode["actions"]))
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True, height_ratios=[3, 2, 1])
    for k, obj in enumerate(episode.get("object_names", [])):
        axes[0].plot(t, episode["object_poses"][:, k, 2], label=obj)
    axes[0].set_ylabel("object height z (m)")
    axes[0].legend(fontsize=8, loc="upper left")
    state = episode["robot_state"]
    # the two finger joints' travel (LIBERO's move in opposite signs, Fetch's in the same)
    gap = np.abs(state[:, 7]) + np.abs(state[:, 8])
    axes[1].plot(t, gap, color="tab:gray", label="finger travel (m)")
    axes[1].plot(
        t,
        (episode["actions"][:, -1] + 1) * 0.02,
        color="tab:purple",
        alpha=0.6,
        label="gripper command (last action entry, scaled)",
    )
    axes[1].set_ylabel("gripper")
    axes[1].legend(fontsize=8, loc="upper left")
    phases = list(dict.fromkeys(episode["phase"]))
    axes[2].plot(t, [phases.index(p) for p in episode["phase"]], drawstyle="steps-post", color="tab:green")
    axes[2].set_yticks(range(len(phases)), phases, fontsize=7)
    if "anomaly_label" in episode:
        ax = axes[2].twinx()
        ax.fill_between(t, episode["anomaly_label"], step="post", color="tab:red", alpha=0.25)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("anomaly label", color="tab:red")
    t_anomaly = int(attrs.get("t_anomaly", -1))
    if t_anomaly >= 0:
        for ax in axes:
            ax.axvline(t_anomaly, color="tab:red", linestyle="--", linewidth=1)
        axes[0].text(t_anomaly, axes[0].get_ylim()[1], " t_anomaly", color="tab:red", va="top", fontsize=8)
    axes[2].set_xlabel("frame")
    kind = attrs.get("anomaly_type") or "normal"
    fig.suptitle(f"{name}: {attrs.get('prompt', '')}\n{kind}, success={attrs.get('success')}", fontsize=9)
    return save_figure(fig, out)


def render_frames(episode: dict[str, Any], every: int = 10, size: int = 256) -> list[np.ndarray]:
    """Camera frames of an episode, replayed from its recorded states in the real scene (any family)."""
    from rcnf_gym.data.collect import make_task_env

    if "states" not in episode:
        raise EpisodeFileError("this episode has no recorded 'states'; it was collected without them")
    attrs = episode["attrs"]
    env = make_task_env(
        int(attrs["task_index"]), render_mode="rgb_array", camera_height=size, camera_width=size
    )
    try:
        # the seed re-creates the fixture placement (not part of the MuJoCo state)
        env.reset(seed=int(attrs["seed"]), options={"init_state_id": int(attrs["init_state_id"])})
        frames = []
        for k in range(0, len(episode["states"]), every):
            env.set_sim_state(episode["states"][k])
            frames.append(env.render())
        return frames
    finally:
        env.close()


def save_frame_strip(frames: list[np.ndarray], out: str | Path, columns: int = 8) -> Path:
    """Frames tiled into one PNG, row by row."""
    from PIL import Image

    h, w, _ = frames[0].shape
    rows = -(-len(frames) // columns)
    sheet = np.full((rows * h, min(columns, len(frames)) * w, 3), 255, np.uint8)
    for k, frame in enumerate(frames):
        r, c = divmod(k, columns)
        sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = frame
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(sheet).save(out)
    return out


def save_gif(frames: list[np.ndarray], out: str | Path, fps: int = 10) -> Path:
    """Frames as an animated GIF."""
    from PIL import Image

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(out, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return out

"""LIBERO demonstration files (the robomimic layout LIBERO's datasets use) written from scripted-expert
rollouts in the real scene: what the import tests read, since LIBERO's own files cannot be downloaded."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rcnf_gym.data.jobs import EpisodeJob
from rcnf_gym.data.rollout import make_task_env, run_expert_episode
from rcnf_gym.envs.tasks import task_by_index
from rcnf_gym.experts import make_expert


def expert_rollouts(task: int, init_states=(0,), seed: int = 11) -> list[dict]:
    """Expert episodes of ``task`` (states before each action, actions, the env's observations, and
    ``model_file``: the scene's MJCF with its bodies where this episode's reset put them)."""
    env = make_task_env(task)
    try:
        episodes = []
        for i in init_states:
            episode = run_expert_episode(env, make_expert(task), EpisodeJob(task, i, seed + i))
            episodes.append(episode | {"model_file": model_xml(env)})
        return episodes
    finally:
        env.close()


def model_xml(env) -> str:
    """The scene's MJCF as LIBERO records it (``sim.model.get_xml()``), body poses written in full
    precision so that a replay can be compared bit for bit."""
    import xml.etree.ElementTree as ET

    import mujoco

    root = ET.fromstring(env.sim.model.get_xml())
    for body in root.iter("body"):
        index = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, body.get("name") or "")
        if index > 0:
            body.set("pos", " ".join(repr(float(v)) for v in env.model.body_pos[index]))
            body.set("quat", " ".join(repr(float(v)) for v in env.model.body_quat[index]))
    return ET.tostring(root, encoding="unicode")


def write_libero_file(path, task: int, episodes: list[dict], bddl_text: str | None = None, **attrs) -> Path:
    """``episodes`` (each with ``states`` and ``actions``) as LIBERO's ``<task>_demo.hdf5``."""
    import h5py

    from rcnf_gym.envs.libero_scene import libero_paths

    spec = task_by_index(task)
    bddl = libero_paths(spec)[0]
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_name"] = "Libero_Tabletop_Manipulation"
        data.attrs["problem_info"] = json.dumps(
            {
                "problem_name": "libero_tabletop_manipulation",
                "domain_name": "robosuite",
                "language_instruction": spec.prompt,
            }
        )
        data.attrs["bddl_file_name"] = f"chiliocosm/bddl_files/{spec.suite}/{spec.name}.bddl"
        data.attrs["bddl_file_content"] = bddl.read_text() if bddl_text is None else bddl_text
        env_kwargs = {"controller_configs": {"type": "OSC_POSE"}, "control_freq": 20}
        data.attrs["env_args"] = json.dumps({"type": 1, "env_name": "Libero", "env_kwargs": env_kwargs})
        for key, value in attrs.items():
            data.attrs[key] = value
        total = 0
        for k, episode in enumerate(episodes):
            demo = data.create_group(f"demo_{k}")
            states, actions = np.asarray(episode["states"]), np.asarray(episode["actions"], dtype=np.float64)
            demo.create_dataset("states", data=states)
            demo.create_dataset("actions", data=actions)
            obs = demo.create_group("obs")
            robot = np.asarray(episode["robot_state"])
            obs.create_dataset("joint_states", data=robot[:, :7])
            obs.create_dataset("gripper_states", data=robot[:, 7:9])
            obs.create_dataset("ee_pos", data=robot[:, 9:12])
            rewards = np.zeros(len(actions), dtype=np.uint8)
            rewards[-1] = 1
            demo.create_dataset("rewards", data=rewards)
            demo.create_dataset("dones", data=rewards)
            demo.attrs["num_samples"] = len(actions)
            demo.attrs["model_file"] = episode["model_file"]
            demo.attrs["init_state"] = states[0]
            total += len(actions)
        data.attrs["num_demos"] = len(episodes)
        data.attrs["total"] = total
    return Path(path)

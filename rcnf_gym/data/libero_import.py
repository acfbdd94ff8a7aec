"""LIBERO's own demonstration files (the robomimic layout) as rcnf-gym demonstrations.

LIBERO ships one HDF5 file per task (``<task>_demo.hdf5``, 50 human demonstrations each)::

    /data                  attrs: problem_info (JSON: problem_name, language_instruction),
                                  bddl_file_name, [bddl_file_content, env_args (JSON)]
    /data/demo_<k>/states  (T, S)  flattened MuJoCo state before action t (time, qpos, qvel)
    /data/demo_<k>/actions (T, 7)  OSC_POSE deltas and gripper
    /data/demo_<k>         attrs: model_file (the MJCF of the demonstration's scene)
    /data/demo_<k>/obs/... (LIBERO's images and proprioception; not read)

:func:`import_libero_demos` finds each file's task (its BDDL's ``<suite>/<task>`` path, else its
language instruction), places the scene's bodies as the demonstration's ``model_file`` has them
(LIBERO places fixtures at random, in the model), sets every recorded state and observes it, so the
robot state, the point sets (of either source) and the object poses are the ones
:class:`~rcnf_gym.envs.libero_env.LiberoEnv` gives at that state. Success is LIBERO's own check, after
the last recorded action; a demonstration it refuses is reported and left out.

Splits: the demonstrations of a file, ordered by ``k``, are shuffled by a generator seeded with
``split_seed`` (default 0) and cut in the shares of the expert demonstrations' splits
(:data:`IMPORT_SPLIT_SHARES`: train 30, val 4, calib1 3, calib2 3 of 40); 50 demonstrations give 37,
5, 4 and 4. The same file and seed always give the same splits. An episode's ``init_state_id`` is
its ``k``.

The import is resumable and atomic as ``collect`` is: each demonstration is written to a part file
as it is done, and the parts are merged into ``out`` (temp file, then rename).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rcnf_gym.data.episodes import EpisodeFileError, episode_index, episode_name, write_episode_file
from rcnf_gym.data.parts import done_jobs, merge, parts_dir_for, write_text_atomic
from rcnf_gym.envs.tasks import TaskSpec

IMPORT_SPLIT_SHARES = {"train": 30, "val": 4, "calib1": 3, "calib2": 3}
IMPORT_PHASE = "demonstration"
SOURCE_ATTR = "libero_source"


class LiberoFileError(EpisodeFileError):
    """A file that is not a LIBERO demonstration file, or a demonstration that does not fit its task."""


def demo_key(name: str) -> int:
    """``k`` of ``demo_<k>`` (LIBERO's demonstration groups).

    >>> demo_key("demo_12")
    12
    """
    match = re.fullmatch(r"demo_(\d+)", name)
    if match is None:
        raise LiberoFileError(f"group {name!r}: expected demo_<k>")
    return int(match.group(1))


def import_splits(keys: Sequence[int], split_seed: int = 0) -> dict[int, str]:
    """The split of each demonstration ``k`` (see the module docstring).

    >>> splits = import_splits(range(50))
    >>> sorted(__import__("collections").Counter(splits.values()).items())
    [('calib1', 4), ('calib2', 4), ('train', 37), ('val', 5)]
    """
    keys = sorted(int(k) for k in keys)
    order = np.random.default_rng(split_seed).permutation(len(keys))
    total = sum(IMPORT_SPLIT_SHARES.values())
    bounds = np.cumsum([0, *IMPORT_SPLIT_SHARES.values()]) / total * len(keys)
    edges = np.floor(bounds + 1e-9).astype(int)
    out = {}
    for position, index in enumerate(order):
        split = next(s for s, hi in zip(IMPORT_SPLIT_SHARES, edges[1:], strict=True) if position < hi)
        out[keys[index]] = split
    return out


def read_libero_header(path: str | Path) -> tuple[TaskSpec, list[str], dict[str, Any]]:
    """``(task, demo names in k order, data attrs)`` of a LIBERO demonstration file, or a
    :class:`LiberoFileError` naming what is missing."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such LIBERO demonstration file")
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise LiberoFileError(f"{path}: not an HDF5 file ({err})") from None
    with f:
        if "data" not in f or not isinstance(f["data"], h5py.Group):
            raise LiberoFileError(
                f"{path}: no 'data' group; expected LIBERO's layout (data/demo_<k>/states, actions)"
                + (" -- this is an rcnf-gym episode file already" if "episodes" in f else "")
            )
        data = f["data"]
        attrs = {k: _text(v) for k, v in data.attrs.items()}
        demos = sorted((n for n in data if n.startswith("demo_")), key=demo_key)
        if not demos:
            raise LiberoFileError(f"{path}: data/ holds no demo_<k> groups")
        for name in demos:
            group = data[name]
            for key in ("states", "actions"):
                if key not in group:
                    raise LiberoFileError(f"{path}: data/{name} has no {key!r} dataset")
            states, actions = group["states"], group["actions"]
            if states.ndim != 2 or actions.shape != (states.shape[0], 7):
                raise LiberoFileError(
                    f"{path}: data/{name}: states {states.shape} and actions {actions.shape}; expected "
                    "(T, S) and (T, 7) (OSC_POSE deltas and gripper, one per state)"
                )
    _check_controller(path, attrs)
    return task_of_libero_file(path, attrs), demos, attrs


def task_of_libero_file(path: Path, attrs: dict[str, Any]) -> TaskSpec:
    """The task a LIBERO file records: its ``bddl_file_name`` (``.../<suite>/<task>.bddl``), else
    its problem's language instruction."""
    from rcnf_gym.envs.suites import SUITES, suite_task
    from rcnf_gym.envs.tasks import resolve_task

    bddl = Path(str(attrs.get("bddl_file_name", "")))
    problem = json.loads(attrs["problem_info"]) if "problem_info" in attrs else {}
    instruction = str(problem.get("language_instruction", "")).strip().lower()
    tries: list[Callable[[], TaskSpec]] = []
    if bddl.name and bddl.parent.name in SUITES:
        tries.append(lambda: suite_task(bddl.parent.name, bddl.stem))
    if bddl.name:
        tries.append(lambda: resolve_task(bddl.stem))
    if instruction:
        tries.append(lambda: resolve_task(instruction))
    for attempt in tries:
        try:
            return attempt()
        except ValueError:
            continue
    raise LiberoFileError(
        f"{path}: its task (bddl_file_name={str(bddl) or None!r}, language instruction "
        f"{instruction or None!r}) is no task of LIBERO's suites; expected a file of LIBERO's datasets"
    )


def _check_controller(path: Path, attrs: dict[str, Any]) -> None:
    if "env_args" not in attrs:
        return
    kwargs = json.loads(attrs["env_args"]).get("env_kwargs", {})
    controller = (kwargs.get("controller_configs") or {}).get("type", "OSC_POSE")
    if controller != "OSC_POSE":
        raise LiberoFileError(f"{path}: its actions are for controller {controller!r}; expected OSC_POSE")


def _check_scene(path: Path, attrs: dict[str, Any], task: TaskSpec) -> None:
    """The file's BDDL (when it records its text) declares the objects of the task's own scene."""
    if "bddl_file_content" not in attrs:
        return
    from rcnf_gym.envs.libero_scene import libero_paths
    from rcnf_gym.envs.suites import bddl_declared

    ours = set(bddl_declared(libero_paths(task)[0].read_text()))
    theirs = set(bddl_declared(attrs["bddl_file_content"]))
    if ours != theirs:
        raise LiberoFileError(
            f"{path}: its BDDL declares objects {sorted(theirs ^ ours)} that the scene of "
            f"{task.name} does not have or lacks; expected a file of that task"
        )


def place_bodies(env, model_xml: str, where: str) -> None:
    """Put every body of ``env``'s scene where the demonstration's ``model_file`` has it.

    LIBERO places fixtures (a caddy, a basket, a stove) at random at each reset, in the model rather
    than the state, so a recorded state alone does not say where they stood; LIBERO keeps each
    demonstration's model for that. A model whose bodies are not the scene's is refused.
    """
    import xml.etree.ElementTree as ET

    import mujoco

    model = env.model
    try:
        root = ET.fromstring(model_xml)
    except ET.ParseError as err:
        raise LiberoFileError(f"{where}: its model_file is not MJCF XML ({err})") from None
    theirs = {b.get("name"): b for b in root.iter("body") if b.get("name")}
    ours = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, model.nbody)}
    if set(theirs) != ours:
        differ = sorted(set(theirs) ^ ours)
        raise LiberoFileError(
            f"{where}: its model has bodies {differ[:8]}{' ...' if len(differ) > 8 else ''} that the "
            f"{env.spec_task.name} scene does not have or lacks: the demonstration is not of this task's scene"
        )
    for name, body in theirs.items():
        index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        for key, field in (("pos", model.body_pos), ("quat", model.body_quat)):
            if body.get(key):
                field[index] = np.array(body.get(key).split(), dtype=np.float64)


def replay_demo(env, states: np.ndarray, actions: np.ndarray, where: str) -> dict[str, Any]:
    """Observe a demonstration's recorded states in ``env`` (a :class:`LiberoEnv` of its task, its
    bodies placed by :func:`place_bodies`); success is LIBERO's check after the last action.
    Returns the episode dict (no attrs)."""
    expected = env.get_sim_state().shape[0]
    if states.shape[1] != expected:
        raise LiberoFileError(
            f"{where}: its states have {states.shape[1]} entries a step; the {env.spec_task.name} scene's "
            f"sim state has {expected} (time, qpos, qvel): the demonstration is not of this task's scene"
        )
    names = list(env.spec_task.object_names)
    rec: dict[str, list] = {k: [] for k in ("robot_state", "points", "object_poses", "is_success")}
    for state in states:
        obs, info = env.observe_state(state)
        rec["robot_state"].append(obs["robot_state"])
        rec["points"].append(obs["points"])
        rec["object_poses"].append([info["object_poses"][n] for n in names])
        rec["is_success"].append(bool(info["is_success"]))
    _, _, _, _, info = env.step(actions[-1])  # from the last recorded state
    episode = {k: np.asarray(v) for k, v in rec.items()}
    episode["actions"] = np.asarray(actions, dtype=np.float32)
    episode["phase"] = np.array([IMPORT_PHASE] * len(states))
    episode["states"] = np.asarray(states, dtype=np.float64)
    episode["object_names"] = names
    episode["success"] = bool(info["is_success"])
    return episode


def import_libero_demos(
    files: Sequence[str | Path],
    out: str | Path,
    env_kwargs: dict | None = None,
    split_seed: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    """Import LIBERO demonstration files into the episode file ``out`` (see the module docstring);
    returns a report as ``collect``'s (``jobs``, ``ran``, ``kept``, ``failures``)."""
    from tqdm import tqdm

    from rcnf_gym.data.collect import _check_appendable
    from rcnf_gym.data.parts import output_attrs
    from rcnf_gym.data.rollout import make_task_env

    out = Path(out)
    env_kwargs = dict(env_kwargs or {})
    headers = [(Path(f), *read_libero_header(f)) for f in files]  # every file checked before any work
    extra = {"splits": IMPORT_SPLIT_SHARES, SOURCE_ATTR: json.dumps(sorted(p.name for p, *_ in headers))}
    _check_appendable(out, output_attrs(env_kwargs, extra))
    parts = parts_dir_for(out)
    parts.mkdir(parents=True, exist_ok=True)
    finished, failures = done_jobs(out)
    total = sum(len(demos) for _, _, demos, _ in headers)
    bar = tqdm(total=total, unit="demo", desc="import-demos", disable=not progress)
    ran = 0
    for path, task, demos, attrs in headers:
        _check_scene(path, attrs, task)
        splits = import_splits([demo_key(d) for d in demos], split_seed)
        env = None
        try:
            for demo in demos:
                k = demo_key(demo)
                name = episode_name(task.index, k, split_seed)
                bar.update(1)
                if name in finished:
                    continue
                env = env or make_task_env(task.index, **env_kwargs)
                episode = _read_and_replay(env, path, demo)
                episode["attrs"] = {
                    "task_index": task.index,
                    "task_name": task.name,
                    "prompt": task.prompt,
                    "init_state_id": k,
                    "seed": split_seed,
                    "split": splits[k],
                    "success": episode.pop("success"),
                    "reason": "",
                    "expert_params": {"source": "libero", "file": path.name, "demo": demo},
                }
                ran += 1
                if episode["attrs"]["success"]:
                    write_episode_file(parts / f"{name}.h5", [(name, episode)], {"part": True})
                else:
                    record = {
                        "name": name,
                        "task_index": task.index,
                        "init_state_id": k,
                        "seed": split_seed,
                        "success": False,
                        "reason": f"{path.name} {demo}: LIBERO's success check is false after its last action",
                        "length": len(episode["actions"]),
                    }
                    failures.append(record)
                    write_text_atomic(parts / f"{name}.failed.json", json.dumps(record))
        finally:
            if env is not None:
                env.close()
    bar.close()
    merge(out, [], failures, env_kwargs, extra)
    return {"jobs": total, "ran": ran, "kept": len(episode_index(out)), "failures": failures}


def _read_and_replay(env, path: Path, demo: str) -> dict[str, Any]:
    import h5py

    where = f"{path}: data/{demo}"
    with h5py.File(path, "r") as f:
        group = f["data"][demo]
        states = np.asarray(group["states"], dtype=np.float64)
        actions = np.asarray(group["actions"], dtype=np.float64)
        model_xml = _text(group.attrs.get("model_file", ""))
    if not model_xml:
        raise LiberoFileError(
            f"{where} has no model_file attribute (LIBERO records each demonstration's MuJoCo model: "
            "where the fixtures stood); expected LIBERO's layout"
        )
    if not (np.all(np.isfinite(states)) and np.all(np.isfinite(actions))):
        raise LiberoFileError(f"{where} has NaN or inf in its states or actions")
    place_bodies(env, model_xml, where)
    return replay_demo(env, states, actions, where)


def _text(value: Any) -> Any:
    return value.decode() if isinstance(value, bytes) else value

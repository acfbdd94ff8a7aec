"""Episode files: one HDF5 group per episode, per-step arrays, attributes for provenance.

Layout (``SCHEMA_VERSION`` 1; demonstrations and benchmark rollouts share it)::

    /                      attrs: kind="rcnf-gym-episodes", schema_version, num_points, point_source,
                                  splits (JSON: split name -> init-state ids), created_with
    /episodes/<name>       one group per episode, e.g. "t05_i012_s000123"
        actions            (L, 7)     float32  OSC_POSE action taken at frame t
        robot_state        (L, 16)    float32  joints 7, gripper 2, eef pos 3, eef quat xyzw 4
        points             (L, N, 2)  float32  object points in [-1, 1]
        object_poses       (L, K, 7)  float64  pose of each object of interest (attr names)
        phase              (L,)       bytes    expert phase at frame t
        is_success         (L,)       bool     LIBERO's predicate at frame t
        [anomaly_label]    (L,)       int8     benchmark rollouts: 0 before t_anomaly, 1 from it on
        [anomaly_active]   (L,)       bool     benchmark rollouts: the anomaly in effect at frame t
                                               (a freeze or a push ends; the label stays 1)
        [states]           (L, S)     float64  flattened MuJoCo state (time, qpos, qvel), for replay and rendering
        attrs: task_index, task_name, prompt, init_state_id, seed, split, success, length,
               expert_params (JSON) [, anomaly_type, t_anomaly, anomaly_params (JSON),
               anomaly_outcome (JSON: {"verified": true | false | null, <measured quantity>})]

Files are written to a temporary name and renamed, so a reader never sees half a file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

FILE_KIND = "rcnf-gym-episodes"
SCHEMA_VERSION = 1
STEP_KEYS = ("actions", "robot_state", "points", "object_poses", "phase", "is_success")
OPTIONAL_STEP_KEYS = ("anomaly_label", "anomaly_active", "states")
JSON_ATTRS = ("expert_params", "anomaly_params", "anomaly_outcome")


class EpisodeFileError(ValueError):
    """A file that is not a readable rcnf-gym episode file (missing, truncated, foreign, newer)."""


def episode_name(task_index: int, init_state_id: int, seed: int, tag: str = "") -> str:
    """Stable group name of an episode, e.g. ``t05_i012_s000123``.

    >>> episode_name(5, 12, 123)
    't05_i012_s000123'
    """
    return f"t{task_index:02d}_i{init_state_id:03d}_s{seed:06d}{tag}"


def write_episode(group, episode: Mapping[str, Any]) -> None:
    """Write one episode dict (per-step arrays and ``attrs``) into an open HDF5 group."""
    length = len(episode["actions"])
    for key in (*STEP_KEYS, *OPTIONAL_STEP_KEYS):
        if key not in episode:
            if key in OPTIONAL_STEP_KEYS:
                continue
            raise ValueError(f"episode is missing per-step array {key!r}; expected keys {STEP_KEYS}")
        value = episode[key]
        if key == "phase":
            value = np.asarray([str(p).encode() for p in value], dtype="S16")
        value = np.asarray(value)
        if len(value) != length:
            raise ValueError(f"episode array {key!r} has {len(value)} steps; actions have {length}")
        group.create_dataset(key, data=value, compression="gzip" if value.nbytes > 4096 else None)
    if "object_names" in episode:
        group["object_poses"].attrs["names"] = json.dumps(list(episode["object_names"]))
    for key, value in episode.get("attrs", {}).items():
        group.attrs[key] = json.dumps(value, default=json_default) if key in JSON_ATTRS else value
    group.attrs["length"] = length


def read_episode(group, keys: Iterable[str] | None = None) -> dict[str, Any]:
    """One episode as a dict of arrays plus ``attrs`` (``keys`` limits which arrays are read)."""
    wanted = list(keys) if keys is not None else [k for k in (*STEP_KEYS, *OPTIONAL_STEP_KEYS) if k in group]
    out: dict[str, Any] = {}
    for key in wanted:
        if key not in group:
            raise EpisodeFileError(f"episode {group.name} has no dataset {key!r}")
        value = group[key][()]
        out[key] = np.char.decode(value) if key == "phase" else value
    if "object_poses" in wanted and "names" in group["object_poses"].attrs:
        out["object_names"] = json.loads(group["object_poses"].attrs["names"])
    out["attrs"] = {k: (json.loads(v) if k in JSON_ATTRS else _plain(v)) for k, v in group.attrs.items()}
    return out


def json_default(value: Any) -> Any:
    """``json.dumps(default=...)`` for numpy scalars and arrays (an anomaly's measured outcome)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} {value!r} is not JSON serialisable")


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.decode()
    return value


def open_episode_file(path: str | Path):
    """Open an episode file read-only, checking it is one (clear errors otherwise)."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise EpisodeFileError(f"no episode file at {str(path)!r}")
    try:
        handle = h5py.File(path, "r")
    except OSError as err:
        raise EpisodeFileError(
            f"{str(path)!r} is not a readable HDF5 file (truncated or corrupt?): {err}"
        ) from err
    kind = _plain(handle.attrs.get("kind", ""))
    version = _plain(handle.attrs.get("schema_version", -1))
    if kind != FILE_KIND or "episodes" not in handle:
        handle.close()
        raise EpisodeFileError(
            f"{str(path)!r} is an HDF5 file but not an rcnf-gym episode file (kind={kind!r})"
        )
    if int(version) > SCHEMA_VERSION:
        handle.close()
        raise EpisodeFileError(
            f"{str(path)!r} has schema version {version}; this rcnf-gym reads up to {SCHEMA_VERSION} (upgrade it)"
        )
    return handle


def file_attrs(path: str | Path) -> dict[str, Any]:
    """The file-level attributes (``splits`` and ``anomaly_verification`` decoded from JSON)."""
    with open_episode_file(path) as f:
        attrs = {k: _plain(v) for k, v in f.attrs.items()}
    for key in ("splits", "anomaly_verification"):
        if key in attrs:
            attrs[key] = json.loads(attrs[key])
    return attrs


def iter_episodes(
    path: str | Path, keys: Iterable[str] | None = None
) -> Iterator[tuple[str, dict[str, Any]]]:
    """``(name, episode)`` for every episode in a file, in name order."""
    with open_episode_file(path) as f:
        for name in sorted(f["episodes"]):
            yield name, read_episode(f["episodes"][name], keys)


def episode_index(path: str | Path) -> dict[str, dict[str, Any]]:
    """Attributes of every episode, by name, without reading the arrays."""
    with open_episode_file(path) as f:
        return {
            name: {
                k: (json.loads(v) if k in JSON_ATTRS else _plain(v))
                for k, v in f["episodes"][name].attrs.items()
            }
            for name in sorted(f["episodes"])
        }


def write_episode_file(
    path: str | Path,
    episodes: Iterable[tuple[str, Mapping[str, Any]]],
    attrs: Mapping[str, Any],
    copy_from: Iterable[str | Path] = (),
) -> int:
    """Write a whole episode file atomically (temp file, then rename); returns the episode count.

    ``copy_from`` lists part files whose episodes are copied in as they are (no decoding).
    """
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    count = 0
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["kind"] = FILE_KIND
            f.attrs["schema_version"] = SCHEMA_VERSION
            for key, value in attrs.items():
                f.attrs[key] = json.dumps(value) if key == "splits" else value
            group = f.create_group("episodes")
            for name, episode in episodes:
                write_episode(group.create_group(name), episode)
                count += 1
            for source in copy_from:
                with open_episode_file(source) as src:
                    for name in src["episodes"]:
                        if name not in group:
                            src.copy(src["episodes"][name], group, name=name)
                            count += 1
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return count


DEMONSTRATIONS = "demonstrations"
"""The ``kind`` of :func:`check_append_compatible` for a file of expert demonstrations (no
``benchmark`` attribute); a benchmark file's kind is its ``benchmark`` attribute."""


def check_append_compatible(
    path: str | Path,
    *,
    kind: str = DEMONSTRATIONS,
    split: str | None = None,
    suite: str | None = None,
    num_points: int | None = None,
    point_source: str | None = None,
) -> None:
    """Refuse, before any work, to add episodes to an existing file that holds another kind of
    episode: demonstrations vs. a benchmark (or another benchmark), another benchmark split, another
    suite (a ``paper`` file may grow into ``extended``: its episodes are a subset), another number of
    points a frame or another point source. Nothing to check where ``path`` does not exist yet;
    ``None`` leaves an attribute unchecked. Raises :class:`~rcnf_gym.errors.WrongFileKindError`.

    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "demos.h5"
    >>> _ = write_episode_file(path, [], {"num_points": 64, "point_source": "geometry"})
    >>> check_append_compatible(path, num_points=64, point_source="geometry")  # fine
    >>> check_append_compatible(path, num_points=32)
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.WrongFileKindError: ...demos.h5: it holds episodes of 64 points a frame, expected 32...
    >>> check_append_compatible(path, kind="LIBERO-Anomaly-10")
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.WrongFileKindError: ...demos.h5: it holds demonstrations, expected 'LIBERO-Anomaly-10' episodes...
    """
    import h5py

    from rcnf_gym.errors import CorruptFileError, WrongFileKindError

    path = Path(path)
    if not path.exists():
        return
    if not path.is_file():
        return  # an output that is a folder is refused by the output check, with its own message
    try:
        with h5py.File(path, "r") as f:
            attrs = {k: _plain(v) for k, v in f.attrs.items()}
    except OSError as err:
        raise CorruptFileError(
            path,
            f"not a readable HDF5 file (truncated or corrupt?), so episodes cannot be added to it: {err}",
        ) from err
    other = "; write to another file (--out)"
    if attrs.get("kind", FILE_KIND) != FILE_KIND:
        raise WrongFileKindError(
            path, f"an HDF5 file of kind {attrs['kind']!r}", f"an rcnf-gym episode file{other}"
        )
    found_kind = str(attrs.get("benchmark", DEMONSTRATIONS))
    if found_kind != kind:
        found = DEMONSTRATIONS if found_kind == DEMONSTRATIONS else f"{found_kind!r} episodes"
        wanted = DEMONSTRATIONS if kind == DEMONSTRATIONS else f"{kind!r} episodes"
        raise WrongFileKindError(path, f"it holds {found}", f"{wanted}{other}")
    if split is not None and found_kind != DEMONSTRATIONS:
        found_split = str(attrs.get("benchmark_split", "test"))  # older files: test
        if found_split != split:
            raise WrongFileKindError(
                path, f"it holds the {found_split!r} split's episodes", f"the {split!r} split's{other}"
            )
    if suite is not None and found_kind != DEMONSTRATIONS:
        found_suite = str(attrs.get("benchmark_suite", "paper"))
        if found_suite != suite and not (found_suite == "paper" and suite == "extended"):
            raise WrongFileKindError(
                path, f"it holds the {found_suite!r} suite's episodes", f"the {suite!r} suite's{other}"
            )
    if num_points is not None and "num_points" in attrs and int(attrs["num_points"]) != int(num_points):
        raise WrongFileKindError(
            path, f"it holds episodes of {attrs['num_points']} points a frame", f"{num_points}{other}"
        )
    if point_source is not None and "point_source" in attrs and str(attrs["point_source"]) != point_source:
        raise WrongFileKindError(
            path, f"it holds points from {attrs['point_source']!r}", f"points from {point_source!r}{other}"
        )

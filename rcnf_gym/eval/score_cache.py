"""The per-frame score cache of ``rcnf-gym evaluate``: what a detector's scores depend on, and which
scores the cache already holds for a detector, its own or put together from other entries.

One file per detector and benchmark, ``NAME-FINGERPRINT.npz`` (episode name -> scores), where the
fingerprint hashes the detector's weights and settings and the benchmark file. Two kinds of
detector are made of others, and their scores come from those others' entries:

- a referenced model (``rcnf-gym reference``): its base detector's scores minus the reference
  level, which needs only the episodes' robot states (seconds, where the base takes minutes);
- a per-task combination (``rcnf-gym combine``): each episode's score is its task's member's, so a
  combination that shares members with one already evaluated scores only the other members'
  episodes (each member's scores are kept as ``member-FINGERPRINT.npz``, its tasks' episodes).
"""

from __future__ import annotations

import hashlib
import os
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from rcnf_gym.eval.metrics import EpisodeScores


def scoring_fingerprint(detector, benchmark: str | Path) -> str:
    """What a detector's per-frame scores of a benchmark depend on: its weights and settings (not its
    thresholds or calibration) and the benchmark file (path, size, modification time).

    >>> class Stub:
    ...     def checkpoint(self):
    ...         return {"config": {"window": 12}, "state_dict": {"w": [1.0]}}
    >>> len(scoring_fingerprint(Stub(), "bench.h5"))
    16
    """
    skip = ("thresholds", "calibration", "history")
    ckpt = {k: v for k, v in detector.checkpoint().items() if k not in skip}
    path = Path(benchmark)
    stat = (path.stat().st_size, path.stat().st_mtime_ns) if path.exists() else (0, 0)
    digest = hashlib.sha1(type(detector).__name__.encode())
    _feed(digest, ckpt)
    digest.update(repr((str(path.resolve()), stat)).encode())
    return digest.hexdigest()[:16]


def _feed(digest, value) -> None:
    """Hash a checkpoint's content the same way before and after a save/load round trip."""
    if isinstance(value, Mapping):
        for key in sorted(value, key=str):
            digest.update(repr(key).encode())
            _feed(digest, value[key])
    elif isinstance(value, list | tuple):
        for item in value:
            _feed(digest, item)
    elif hasattr(value, "detach") or isinstance(value, np.ndarray | np.generic | float | int):
        array = np.asarray(value.detach().cpu().numpy() if hasattr(value, "detach") else value)
        digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    else:
        digest.update(repr(value).encode())


def load_entry(cache: Path | None, name: str, fingerprint: str) -> dict[str, np.ndarray] | None:
    """The scores cached as ``NAME-FINGERPRINT.npz`` (``name="*"``: under any name), or ``None``."""
    if cache is None or not cache.is_dir():
        return None
    wanted = f"{name}-{fingerprint}.npz"
    found = sorted(cache.glob(wanted)) if name == "*" else [cache / wanted]
    if not found or not found[0].is_file():
        return None
    try:
        with np.load(found[0]) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:  # a write cut short by hand
        from rcnf_gym.errors import CorruptFileError

        raise CorruptFileError(
            found[0],
            f"a truncated or corrupt score cache entry ({type(err).__name__}); delete it to score again",
        ) from err


def save_entry(cache: Path, name: str, fingerprint: str, scores: Mapping[str, np.ndarray]) -> None:
    """Write one entry atomically (temp file, then rename)."""
    cache.mkdir(parents=True, exist_ok=True)
    tmp = cache / f".{name}-{fingerprint}.tmp.npz"
    np.savez(tmp, **{episode: np.asarray(s) for episode, s in scores.items()})
    os.replace(tmp, cache / f"{name}-{fingerprint}.npz")


def known_scores(
    detector, benchmark: str | Path, cache: Path | None, fingerprint: str | None = None
) -> dict[str, np.ndarray]:
    """The per-frame scores of ``detector`` on ``benchmark`` that ``cache`` already holds, by
    episode: an entry of the same weights under any run name, else what its parts' entries give
    (see the module's docstring). It may cover only some of the episodes, or none.
    ``fingerprint``: the detector's, if the caller has it already (hashing a checkpoint takes time)."""
    own = load_entry(cache, "*", fingerprint or scoring_fingerprint(detector, benchmark))
    if own is not None:
        return own
    base, members = getattr(detector, "base", None), getattr(detector, "members", None)
    if base is not None and hasattr(detector, "referenced"):
        base_scores = known_scores(base, benchmark, cache)
        return _referenced(detector, benchmark, base_scores) if base_scores else {}
    if isinstance(members, Mapping):
        out: dict[str, np.ndarray] = {}
        for member in members.values():
            out.update(load_entry(cache, "member", scoring_fingerprint(member, benchmark)) or {})
        return out
    return {}


def _referenced(detector, benchmark: str | Path, base_scores: Mapping[str, np.ndarray]) -> dict:
    from rcnf_gym.data.episodes import open_episode_file, read_episode
    from rcnf_gym.eval.offline import referenced_episode

    with open_episode_file(benchmark) as f:
        return {
            name: referenced_episode(detector, read_episode(f["episodes"][name], ("robot_state",)), scores)
            for name, scores in base_scores.items()
            if name in f["episodes"]
        }


def save_member_entries(
    cache: Path, detector, benchmark: str | Path, episodes: Sequence[EpisodeScores]
) -> None:
    """A per-task combination's scores, also kept per member (its tasks' episodes), for the next
    combination that shares members; nothing for other detectors."""
    members = getattr(detector, "members", None)
    if not isinstance(members, Mapping) or not hasattr(detector, "member"):
        return
    by_member: dict[int, tuple[object, dict]] = {}
    for episode in episodes:
        member = detector.member(episode.task)
        by_member.setdefault(id(member), (member, {}))[1][episode.name] = episode.scores
    for member, scores in by_member.values():
        fingerprint = scoring_fingerprint(member, benchmark)
        kept = load_entry(cache, "member", fingerprint) or {}  # an evaluation of some tasks: some episodes
        if any(name not in kept for name in scores):
            save_entry(cache, "member", fingerprint, {**kept, **scores})

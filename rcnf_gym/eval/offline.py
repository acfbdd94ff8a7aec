"""Scoring a benchmark file with a detector: one score per frame, from the window ending there.

The windows, their start padding (frames before ``T - 1`` repeat the episode's first frame),
the batched scoring and the threshold at each frame are the monitoring core's
(:mod:`rcnf_gym.monitoring`), which every monitor uses online, so offline and live evaluations see
the same windows and give the same scores, thresholds and verdicts.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator, Mapping
from pathlib import Path

import numpy as np

from rcnf_gym.data.episodes import episode_index, iter_episodes, open_episode_file, read_episode
from rcnf_gym.eval.metrics import EpisodeScores
from rcnf_gym.monitoring import detector_window, padded_windows, score_batch, threshold_at


def episode_batches(
    episode: dict, window: int, batch_size: int = 256, fields: tuple[str, ...] = ("points", "robot_state")
) -> Iterator[tuple[slice, dict]]:
    """An episode's padded windows as detector batches (``fields`` and ``task``), with the frames each covers.

    >>> ep = {"robot_state": np.zeros((5, 16)), "attrs": {"task_name": "t"}}
    >>> [(s.start, b["robot_state"].shape) for s, b in episode_batches(ep, 3, 4, ("robot_state",))]
    [(0, (4, 3, 16)), (4, (1, 3, 16))]
    """
    padded = {f: padded_windows(np.asarray(episode[f], np.float32), window) for f in fields}
    length = len(padded[fields[0]])
    task = episode["attrs"]["task_name"]
    for start in range(0, length, batch_size):
        frames = slice(start, min(start + batch_size, length))
        yield frames, {**{f: a[frames] for f, a in padded.items()}, "task": [task] * (frames.stop - start)}


def score_episode(detector, episode: dict, window: int, batch_size: int = 256) -> np.ndarray:
    """Per-frame scores of one episode (:func:`~rcnf_gym.monitoring.score_batch` of its padded
    windows, ``batch_size`` at a time)."""
    out = [score_batch(detector, batch) for _, batch in episode_batches(episode, window, batch_size)]
    return np.concatenate(out)


def referenced_episode(detector, episode: dict, base_scores: np.ndarray, batch_size: int = 256) -> np.ndarray:
    """Per-frame scores of a detector that adjusts its base detector's score
    (:meth:`~rcnf_gym.detectors.state_reference.StateReferencedDetector.referenced`), from the
    base's per-frame scores of the episode: only its robot states are read, the base is not run."""
    base_scores = np.asarray(base_scores, np.float64)
    if len(base_scores) != len(episode["robot_state"]):
        raise ValueError(
            f"base scores have {len(base_scores)} frames; the episode has {len(episode['robot_state'])}"
        )
    window = detector_window(detector)
    out = [
        detector.referenced(base_scores[frames], batch)
        for frames, batch in episode_batches(episode, window, batch_size, ("robot_state",))
    ]
    return np.concatenate(out)


def score_benchmark(
    detector,
    path: str | Path,
    threshold: float | dict | None = None,
    cached: Mapping[str, np.ndarray] | None = None,
    names: Collection[str] | None = None,
) -> Iterator[EpisodeScores]:
    """Every episode of a benchmark file (``names``: only these), scored frame by frame (``cached``:
    scores by episode name, from an earlier run of the same detector weights on the same file, the
    episodes not in it scored here; thresholds are always fresh)."""
    window = detector_window(detector)
    for name, episode in _episodes(path, names):
        attrs = episode["attrs"]
        length = len(episode["actions"])
        labels = episode.get("anomaly_label", np.zeros(length, np.int8)).astype(np.int64)
        yield EpisodeScores(
            name=name,
            task=attrs["task_name"],
            anomaly=str(attrs.get("anomaly_type", "")),
            scores=np.asarray(cached[name])
            if cached is not None and name in cached
            else score_episode(detector, episode, window),
            labels=labels,
            threshold=threshold_at(detector, attrs["task_name"], np.arange(length), threshold),
            t_anomaly=int(attrs.get("t_anomaly", -1)),
            params=dict(attrs.get("anomaly_params") or {}),
            verified=(attrs.get("anomaly_outcome") or {}).get("verified"),
        )


def _episodes(path: str | Path, names: Collection[str] | None) -> Iterator[tuple[str, dict]]:
    if names is None:
        yield from iter_episodes(path)
        return
    wanted = set(names)
    with open_episode_file(path) as f:
        for name in sorted(n for n in f["episodes"] if n in wanted):
            yield name, read_episode(f["episodes"][name])


def score_chunk(shared: Mapping, item: tuple[str, list[str]]) -> list[np.ndarray]:
    """A backend's unit of offline work: the per-frame scores of some episodes of a benchmark file
    (``item``: the file's path and the episodes' names) by the shipped detector, in that order."""
    from rcnf_gym.eval.backends import worker_detectors

    (detector,) = worker_detectors(shared).values()
    window = detector_window(detector)
    path, names = item
    with open_episode_file(path) as f:
        return [
            score_episode(detector, read_episode(f["episodes"][n], ("points", "robot_state")), window)
            for n in names
        ]


def distributed_scores(
    detector,
    path: str | Path,
    backend,
    chunk_size: int | None = None,
    on_episodes=None,
    names: list[str] | None = None,
) -> dict[str, np.ndarray]:
    """Every episode's per-frame scores, by name, scored on ``backend``'s workers in chunks of
    consecutive episodes (the detector shipped as its checkpoint; the file read by each worker, so
    its path must be valid there: an absolute path on a file system every node mounts).
    ``score_benchmark(detector, path, cached=...)`` turns them into the same episodes as scoring
    here. ``on_episodes(n)``: called as each chunk of ``n`` episodes arrives; ``names``: only these
    episodes (default: all)."""
    from rcnf_gym.eval.backends import ship_detectors

    names = list(episode_index(path)) if names is None else list(names)
    where = str(Path(path).resolve())
    chunks = [[names[i] for i in r] for r in backend.chunks(len(names), chunk_size)]
    shipped = ship_detectors({"detector": detector})
    done = None if on_episodes is None else (lambda i, result: on_episodes(len(result)))
    results = backend.map(score_chunk, [(where, c) for c in chunks], shared=shipped, on_result=done)
    return {
        n: s
        for chunk, scores in zip(chunks, results, strict=True)
        for n, s in zip(chunk, scores, strict=True)
    }

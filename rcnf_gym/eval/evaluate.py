"""``rcnf-gym evaluate``: every detector on the same benchmark frames, side by side.

>>> checkpoint_path("runs/rcnf").as_posix(), checkpoint_path("runs/x/model.pt").as_posix()
('runs/rcnf/model.pt', 'runs/x/model.pt')
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rcnf_gym.eval.metrics import EpisodeScores, summarize
from rcnf_gym.eval.offline import score_benchmark
from rcnf_gym.eval.report import plot_roc_pr, plot_score_curves, write_report
from rcnf_gym.wrappers.monitor import detector_window

if TYPE_CHECKING:
    from rcnf_gym.eval.backends import Backend

BOOK_TASK_NAME = "STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy"


def checkpoint_path(path: str | Path) -> Path:
    """A run directory means its ``model.pt``; a file is taken as it is."""
    path = Path(path)
    return path / "model.pt" if path.suffix != ".pt" else path


def detector_name(path: str | Path) -> str:
    """The name a detector goes by in the tables: its run directory, or the checkpoint's stem."""
    ckpt = checkpoint_path(path)
    return ckpt.parent.name if ckpt.name == "model.pt" else ckpt.stem


def is_rcnf(detector) -> bool:
    """Whether a detector is an RC-NF variant (they make up the Table 2 ablation layout)."""
    return (
        getattr(getattr(detector, "config", None), "kind", None) == "rcnf"
        or type(detector).__name__ == "RCNFDetector"
    )


def write_evaluation(
    scored: Mapping[str, Sequence[EpisodeScores]],
    warmups: Mapping[str, int],
    out_dir: str | Path,
    ablations: Sequence[str] = (),
    split: str = "test",
    benchmark: str | None = None,
) -> dict:
    """Metrics, tables, JSON and plots of scored episodes, per detector; the offline and the live
    evaluation both end here, so their output files have one layout.

    ``warmups``: the frames before each detector's window is full (T - 1), left out of alarms.
    ``split``: the split the episodes are from; the tables' title names any but ``test``.
    ``benchmark``: its name in the title (default: LIBERO-Anomaly-10, or FetchAnomaly for Fetch).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for name, episodes in scored.items():
        warmup = warmups[name]
        results[name] = summarize(episodes, warmup)
        # the paper's Fig. 4 is the book task; a benchmark without it plots its first task
        tasks_seen = list(dict.fromkeys(e.task for e in episodes))
        shown = BOOK_TASK_NAME if BOOK_TASK_NAME in tasks_seen else (tasks_seen[0] if tasks_seen else "")
        of_task = [e for e in episodes if e.task == shown]
        kinds = ["", *dict.fromkeys(e.anomaly for e in of_task if e.anomaly)]
        picks = [e for kind in kinds for e in [x for x in of_task if x.anomaly == kind][:3]]
        if picks:
            label = "book task" if shown == BOOK_TASK_NAME else shown
            plot_score_curves(picks, out / f"score_curves_{name}.png", f"{name}: {label}", warmup)
    if any(e.anomaly for eps in scored.values() for e in eps):
        plot_roc_pr(scored, out / "roc_pr.png")
    from rcnf_gym.envs.tasks import find_task

    families = {getattr(find_task(e.task), "family", "") for eps in scored.values() for e in eps}
    benchmark = benchmark or ("FetchAnomaly" if families == {"fetch"} else "LIBERO-Anomaly-10")
    if split != "test":
        from rcnf_gym.data.collect import SPLITS

        ids = SPLITS.get(split)
        benchmark += f", {split} split (init states {ids[0]}-{ids[-1]})" if ids else f", {split} splits"
    write_report(results, out, ablations=ablations if len(ablations) > 1 else (), benchmark=benchmark)
    return results


def scoring_fingerprint(detector, benchmark: str | Path) -> str:
    """What a detector's per-frame scores of a benchmark depend on: its weights and settings (not its
    thresholds or calibration) and the benchmark file (path, size, modification time).

    >>> class Stub:
    ...     def checkpoint(self):
    ...         return {"config": {"window": 12}, "state_dict": {"w": [1.0]}}
    >>> len(scoring_fingerprint(Stub(), "bench.h5"))
    16
    """
    import hashlib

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


def cached_scores(run: str | Path, benchmark: str | Path, out_dir: str | Path = "runs/eval") -> dict:
    """The per-frame scores (episode name -> array) that ``evaluate(benchmark, [run], out_dir)``
    cached for this run's current weights; a clear error if it has not scored them yet."""
    from rcnf_gym.detectors import load

    detector = load(checkpoint_path(run))
    fingerprint = scoring_fingerprint(detector, benchmark)
    scores = _cached_scores(Path(out_dir) / "scores", detector_name(run), fingerprint)
    if scores is None:
        raise FileNotFoundError(
            f"no cached scores of {str(run)!r} on {str(benchmark)!r} in {str(out_dir)!r}/scores; "
            f"run `rcnf-gym evaluate --benchmark {benchmark} --detectors {run} --out {out_dir}` first"
        )
    return scores


def _cached_scores(cache: Path | None, name: str, fingerprint: str) -> dict | None:
    file = None if cache is None else cache / f"{name}-{fingerprint}.npz"
    if file is None or not file.is_file():
        return None
    with np.load(file) as data:
        return {k: data[k] for k in data.files}


def _referenced_from_cache(detector, benchmark: str | Path, cache: Path | None) -> dict | None:
    """A referenced detector's per-frame scores from its base detector's cached scores of the same
    benchmark (any run name, the same weights), or ``None`` if it is no such detector or they are
    not cached: the base detector's scoring, most of the time, is not done twice."""
    base = getattr(detector, "base", None)
    if cache is None or base is None or not hasattr(detector, "referenced") or not cache.is_dir():
        return None
    fingerprint = scoring_fingerprint(base, benchmark)
    found = sorted(cache.glob(f"*-{fingerprint}.npz"))
    if not found:
        return None
    with np.load(found[0]) as data:
        base_scores = {k: data[k] for k in data.files}
    from rcnf_gym.data.episodes import open_episode_file, read_episode
    from rcnf_gym.eval.offline import referenced_episode

    with open_episode_file(benchmark) as f:
        if set(f["episodes"]) != set(base_scores):
            return None
        return {
            name: referenced_episode(detector, read_episode(f["episodes"][name], ("robot_state",)), scores)
            for name, scores in base_scores.items()
        }


def _save_scores(cache: Path, name: str, fingerprint: str, episodes: Sequence[EpisodeScores]) -> None:
    cache.mkdir(parents=True, exist_ok=True)
    tmp = cache / f".{name}-{fingerprint}.tmp.npz"
    np.savez(tmp, **{e.name: e.scores for e in episodes})
    os.replace(tmp, cache / f"{name}-{fingerprint}.npz")


def evaluate(
    benchmark: str | Path,
    detectors: Sequence[str | Path],
    out_dir: str | Path,
    progress: bool = True,
    cache: str | Path | None = "default",
    backend: Backend | None = None,
    chunk_size: int | None = None,
) -> dict:
    """Score the benchmark with each detector; write tables, JSON and plots to ``out_dir``.

    Per-frame scores are cached in ``cache`` (default ``out_dir/scores``; ``None``: no cache) under
    the detector's :func:`scoring_fingerprint`, so re-evaluating after a re-calibration, or with one
    more detector, scores only what changed. ``backend`` (:func:`~rcnf_gym.eval.backends.make_backend`;
    default: this process) scores the episodes on its workers, ``chunk_size`` episodes a unit (default
    about four units per worker); the scores, and so every output file, are the same as here.
    """
    from tqdm import tqdm

    from rcnf_gym.detectors import load
    from rcnf_gym.eval.offline import distributed_scores

    cache_dir = Path(out_dir) / "scores" if cache == "default" else (None if cache is None else Path(cache))
    scored, warmups, ablations = {}, {}, []
    for path in detectors:  # one detector in memory at a time
        name = detector_name(path)
        detector = load(checkpoint_path(path))
        fingerprint = scoring_fingerprint(detector, benchmark)
        cached = _cached_scores(cache_dir, name, fingerprint)
        fresh = cached is None
        if fresh:
            cached = _referenced_from_cache(detector, benchmark, cache_dir)
        if cached is None and backend is not None and not backend.in_process:
            with tqdm(desc=f"score {name} ({backend})", unit="ep", disable=not progress) as bar:
                cached = distributed_scores(detector, benchmark, backend, chunk_size, on_episodes=bar.update)
        desc = f"{'score' if fresh else 'cached'} {name}"
        scored[name] = list(
            tqdm(
                score_benchmark(detector, benchmark, cached=cached),
                desc=desc,
                unit="ep",
                disable=not progress or cached is not None,
            )
        )
        if fresh and cache_dir is not None:
            _save_scores(cache_dir, name, fingerprint, scored[name])
        warmups[name] = detector_window(detector) - 1
        if is_rcnf(detector):
            ablations.append(name)
    from rcnf_gym.data.benchmark import LIBERO_ANOMALY_10, benchmark_kind, benchmark_split

    kind = benchmark_kind(benchmark)
    return write_evaluation(
        scored,
        warmups,
        out_dir,
        ablations,
        split=benchmark_split(benchmark),
        benchmark=None if kind == LIBERO_ANOMALY_10 else kind,
    )

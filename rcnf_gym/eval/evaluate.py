"""``rcnf-gym evaluate``: every detector on the same benchmark frames, side by side.

>>> checkpoint_path("runs/rcnf").as_posix(), checkpoint_path("runs/x/model.pt").as_posix()
('runs/rcnf/model.pt', 'runs/x/model.pt')
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from rcnf_gym.eval.metrics import EpisodeScores, summarize
from rcnf_gym.eval.offline import score_benchmark
from rcnf_gym.eval.report import plot_roc_pr, plot_score_curves, write_report
from rcnf_gym.eval.score_cache import (
    known_scores,
    load_entry,
    save_entry,
    save_member_entries,
    scoring_fingerprint,
)
from rcnf_gym.monitoring import detector_warmup

if TYPE_CHECKING:
    from rcnf_gym.eval.backends import Backend

BOOK_TASK_NAME = "STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy"


def checkpoint_path(path: str | Path) -> Path:
    """A run directory means its ``model.pt``; a file (``.pt``, or an exported ``.onnx``) is taken as it is."""
    path = Path(path)
    return path / "model.pt" if path.suffix not in (".pt", ".onnx") else path


def detector_name(path: str | Path) -> str:
    """The name a detector goes by in the tables: its run directory, or the checkpoint's stem."""
    ckpt = checkpoint_path(path)
    return ckpt.parent.name if ckpt.name == "model.pt" else ckpt.stem


def detector_names(paths: Sequence[str | Path]) -> list[str]:
    """The table name of each detector (:func:`detector_name`), refusing two detectors that would go
    by one name: the second's rows, plots and cached scores would replace the first's.

    >>> detector_names(["runs/rcnf", "runs/maha/model.pt", "other/knn.pt"])
    ['rcnf', 'maha', 'knn']
    >>> detector_names(["runs/maha", "other/maha"])
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.ConflictingOptionsError: --detectors: 'runs/maha' and 'other/maha' would both be named 'maha' in the tables...
    """
    from rcnf_gym.errors import ConflictingOptionsError

    seen: dict[str, str | Path] = {}
    names = []
    for path in paths:
        name = detector_name(path)
        if name in seen:
            first = seen[name]
            if checkpoint_path(first).resolve() == checkpoint_path(path).resolve():
                raise ConflictingOptionsError(
                    f"--detectors: {str(path)!r} is given twice; expected each once"
                )
            raise ConflictingOptionsError(
                f"--detectors: {str(first)!r} and {str(path)!r} would both be named {name!r} in the tables "
                f"and the score cache; expected distinct names: rename one run folder, or pass a checkpoint "
                f"file of its own name (e.g. copy {checkpoint_path(path).as_posix()} to "
                f"{checkpoint_path(path).parent.parent.as_posix()}/{name}_2.pt)"
            )
        seen[name] = path
        names.append(name)
    return names


def check_benchmark(path: str | Path) -> dict[str, dict]:
    """The episode index of a benchmark file, refusing a file with no anomalous episode (a
    demonstrations file, or normals only): its tables would hold nothing but dashes."""
    from rcnf_gym.data.episodes import episode_index, file_attrs
    from rcnf_gym.errors import WrongFileKindError

    index = episode_index(path)
    if not any(attrs.get("anomaly_type") for attrs in index.values()):
        what = "a demonstrations file" if "benchmark" not in file_attrs(path) else "a benchmark file"
        raise WrongFileKindError(
            path,
            f"{what} with no anomalous episode among its {len(index)}",
            "a benchmark with anomalous episodes (`rcnf-gym build-benchmark`) for --benchmark",
        )
    return index


def benchmark_tasks(
    index: Mapping[str, Mapping], tasks: Sequence[str | int], path: str | Path = ""
) -> list[str]:
    """The task names (as the benchmark's episodes record them) of ``tasks``: names in the file,
    task indices (:func:`~rcnf_gym.envs.tasks.task_by_index`), or what
    :func:`~rcnf_gym.envs.tasks.resolve_task` knows (a LIBERO name, a prompt).
    ``index``: the file's :func:`~rcnf_gym.data.episodes.episode_index`. A task that no episode of
    the file has, or no task knows, is refused with the tasks the file has.

    >>> index = {"ep0": {"task_name": "A"}, "ep1": {"task_name": "B"}}
    >>> benchmark_tasks(index, ["B"])
    ['B']
    >>> benchmark_tasks(index, ["C"], "bench.h5")
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.UnknownNameError: --tasks: unknown name 'C'; expected one of: A, B (the tasks of bench.h5's episodes)
    """
    from rcnf_gym.envs.tasks import find_task, resolve_task, task_by_index
    from rcnf_gym.errors import BadValueError, UnknownNameError

    has = list(dict.fromkeys(str(a.get("task_name", "")) for a in index.values()))
    where = f"{Path(path).name}'s episodes" if str(path) else "the file's episodes"
    known = [*has[:-1], f"{has[-1]} (the tasks of {where})"] if has else ["(none: the file has no episodes)"]

    def label(name: str) -> str:
        spec = find_task(name)
        return name if spec is None else f"{spec.index} ({name})"

    if isinstance(tasks, str | int):
        tasks = [tasks]
    names = []
    for task in tasks:
        if isinstance(task, str) and task in has:
            names.append(task)
            continue
        try:
            is_index = isinstance(task, int) and not isinstance(task, bool)
            spec = task_by_index(task) if is_index else resolve_task(task)
        except ValueError:
            raise UnknownNameError("--tasks", task, known) from None
        if spec.name not in has:
            raise BadValueError(
                "--tasks",
                task,
                f"a task with episodes in {path or 'the benchmark'}; task {spec.index} ({spec.name}) has "
                f"none there, only {', '.join(map(label, has)) or 'no task'}",
            )
        names.append(spec.name)
    if not names:
        raise BadValueError("--tasks", list(tasks), "at least one task")
    return list(dict.fromkeys(names))


def check_detectors(paths: Sequence[str | Path], calibrated: bool = True) -> list[str]:
    """Check before any scoring that each detector exists, is a readable checkpoint and (with
    ``calibrated``) has thresholds, and that their names are distinct; returns the names."""
    from rcnf_gym.detectors.base import stored_thresholds
    from rcnf_gym.errors import MissingFileError, NotCalibratedError

    names = detector_names(paths)
    for path in paths:
        ckpt = checkpoint_path(path)
        if not ckpt.is_file():
            raise MissingFileError(
                ckpt, "a trained detector: a run folder with model.pt, a .pt file or an exported .onnx"
            )
        if calibrated and not stored_thresholds(ckpt):
            raise NotCalibratedError(ckpt, f"run `rcnf-gym calibrate --detector {path} --data DEMOS.h5`")
    return names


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
    tasks: Sequence[str] | None = None,
) -> dict:
    """Metrics, tables, JSON and plots of scored episodes, per detector; the offline and the live
    evaluation both end here, so their output files have one layout.

    ``warmups``: the frames before each detector's window is full (T - 1), left out of alarms.
    ``split``: the split the episodes are from; the tables' title names any but ``test``.
    ``benchmark``: its name in the title (default: LIBERO-Anomaly-10, or FetchAnomaly for Fetch).
    ``tasks``: the tasks scored, where they are only some of the benchmark's (``evaluate(tasks=...)``):
    named in the title and under ``"scored_tasks"`` in ``results.json`` (beside the detectors).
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
    if tasks is not None:
        benchmark += ", tasks " + ", ".join(_task_label(t) for t in tasks) + " only"
    write_report(results, out, ablations=ablations if len(ablations) > 1 else (), benchmark=benchmark)
    if tasks is not None:
        import json

        path = out / "results.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), SCORED_TASKS: list(tasks)}, indent=2))
    return results


SCORED_TASKS = "scored_tasks"
"""The key of ``results.json`` that lists the tasks scored, when an evaluation scored only some of
the benchmark's (every other key is a detector's name)."""


def _task_label(task: str) -> str:
    from rcnf_gym.envs.tasks import find_task

    spec = find_task(task)
    return str(task) if spec is None else str(spec.index)


def cached_scores(run: str | Path, benchmark: str | Path, out_dir: str | Path = "runs/eval") -> dict:
    """The per-frame scores (episode name -> array) that ``evaluate(benchmark, [run], out_dir)``
    cached for this run's current weights; a clear error if it has not scored them yet."""
    from rcnf_gym.detectors import load

    detector = load(checkpoint_path(run))
    fingerprint = scoring_fingerprint(detector, benchmark)
    scores = load_entry(Path(out_dir) / "scores", detector_name(run), fingerprint)
    if scores is None:
        raise FileNotFoundError(
            f"no cached scores of {str(run)!r} on {str(benchmark)!r} in {str(out_dir)!r}/scores; "
            f"run `rcnf-gym evaluate --benchmark {benchmark} --detectors {run} --out {out_dir}` first"
        )
    return scores


def evaluate(
    benchmark: str | Path,
    detectors: Sequence[str | Path],
    out_dir: str | Path,
    progress: bool = True,
    cache: str | Path | None = "default",
    backend: Backend | None = None,
    chunk_size: int | None = None,
    unverified: bool = False,
    tasks: Sequence[str | int] | None = None,
) -> dict:
    """Score the benchmark with each detector; write tables, JSON and plots to ``out_dir``.

    Per-frame scores are cached in ``cache`` (default ``out_dir/scores``; ``None``: no cache) under
    the detector's :func:`scoring_fingerprint`, so re-evaluating after a re-calibration, or with one
    more detector, scores only what changed. ``backend`` (:func:`~rcnf_gym.eval.backends.make_backend`;
    default: this process) scores the episodes on its workers, ``chunk_size`` episodes a unit (default
    about four units per worker); the scores, and so every output file, are the same as here.
    Episodes whose anomaly's outcome check failed (kept by ``build-benchmark --keep-unverified``)
    are scored but left out of the tables unless ``unverified`` is set. ``tasks`` (names, indices or
    prompts; :func:`benchmark_tasks`): score only these tasks' episodes, normal and anomalous (for
    detectors that know only some tasks); the cache keeps what it had and adds what is scored, so
    a later run on other tasks scores only their episodes.
    """
    from tqdm import tqdm

    from rcnf_gym.detectors import load
    from rcnf_gym.errors import check_output
    from rcnf_gym.eval.offline import distributed_scores

    names = check_detectors(detectors)  # before any work: each is there, calibrated, named once
    index = check_benchmark(benchmark)
    chosen = None if tasks is None else benchmark_tasks(index, tasks, benchmark)
    wanted = [n for n, a in index.items() if chosen is None or a.get("task_name") in chosen]
    file_tasks = {a.get("task_name") for a in index.values()}
    if chosen is not None and not any(index[n].get("anomaly_type") for n in wanted):
        from rcnf_gym.errors import BadValueError

        raise BadValueError(
            "--tasks",
            list(tasks),
            f"tasks with anomalous episodes in {benchmark}; {chosen} have normal ones only",
        )
    check_output(out_dir, directory=True)
    cache_dir = Path(out_dir) / "scores" if cache == "default" else (None if cache is None else Path(cache))
    scored, warmups, ablations = {}, {}, []
    for path, name in zip(detectors, names, strict=True):  # one detector in memory at a time
        detector = load(checkpoint_path(path))
        fingerprint = scoring_fingerprint(detector, benchmark)
        own = load_entry(cache_dir, name, fingerprint) or {}  # may cover only some tasks' episodes
        cached = dict(own)
        if any(n not in cached for n in wanted):  # what the cache holds of it elsewhere (a base's, members')
            cached = {**known_scores(detector, benchmark, cache_dir, fingerprint), **cached}
        todo = [n for n in wanted if n not in cached]
        if todo and backend is not None and not backend.in_process:
            with tqdm(desc=f"score {name} ({backend})", unit="ep", disable=not progress) as bar:
                cached.update(
                    distributed_scores(detector, benchmark, backend, chunk_size, bar.update, names=todo)
                )
        left = [n for n in todo if n not in cached]  # scored here, the rest taken as cached
        scored[name] = list(
            tqdm(
                score_benchmark(detector, benchmark, cached=cached, names=wanted),
                desc=f"{'score' if todo else 'cached'} {name}",
                unit="ep",
                total=len(wanted),
                disable=not progress or not left,
            )
        )
        if cache_dir is not None and any(e.name not in own for e in scored[name]):
            save_entry(cache_dir, name, fingerprint, {**own, **{e.name: e.scores for e in scored[name]}})
            save_member_entries(cache_dir, detector, benchmark, scored[name])
        if not unverified:
            scored[name] = [e for e in scored[name] if e.verified is not False]
        warmups[name] = detector_warmup(detector)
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
        tasks=chosen if chosen is not None and len(chosen) < len(file_tasks) else None,
    )

"""``rcnf-gym evaluate``: every detector on the same benchmark frames, side by side.

>>> checkpoint_path("runs/rcnf").as_posix(), checkpoint_path("runs/x/model.pt").as_posix()
('runs/rcnf/model.pt', 'runs/x/model.pt')
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from rcnf_gym.eval.metrics import EpisodeScores, summarize
from rcnf_gym.eval.offline import score_benchmark
from rcnf_gym.eval.report import plot_roc_pr, plot_score_curves, write_report
from rcnf_gym.wrappers.monitor import detector_window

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
) -> dict:
    """Metrics, tables, JSON and plots of scored episodes, per detector; the offline and the live
    evaluation both end here, so their output files have one layout.

    ``warmups``: the frames before each detector's window is full (T - 1), left out of alarms.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for name, episodes in scored.items():
        warmup = warmups[name]
        results[name] = summarize(episodes, warmup)
        book = [e for e in episodes if e.task == BOOK_TASK_NAME]
        picks = [
            e
            for kind in ("", "gripper_open", "slippage", "spatial_misalignment")
            for e in [x for x in book if x.anomaly == kind][:3]
        ]
        if picks:
            plot_score_curves(picks, out / f"score_curves_{name}.png", f"{name}: book task", warmup)
    if any(e.anomaly for eps in scored.values() for e in eps):
        plot_roc_pr(scored, out / "roc_pr.png")
    write_report(results, out, ablations=ablations if len(ablations) > 1 else ())
    return results


def evaluate(
    benchmark: str | Path, detectors: Sequence[str | Path], out_dir: str | Path, progress: bool = True
) -> dict:
    """Score the benchmark with each detector; write tables, JSON and plots to ``out_dir``."""
    from tqdm import tqdm

    from rcnf_gym.detectors import load

    scored, warmups, ablations = {}, {}, []
    for path in detectors:  # one detector in memory at a time
        name = detector_name(path)
        detector = load(checkpoint_path(path))
        scored[name] = list(
            tqdm(score_benchmark(detector, benchmark), desc=f"score {name}", unit="ep", disable=not progress)
        )
        warmups[name] = detector_window(detector) - 1
        if is_rcnf(detector):
            ablations.append(name)
    return write_evaluation(scored, warmups, out_dir, ablations)

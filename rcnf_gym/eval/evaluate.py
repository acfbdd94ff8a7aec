"""``rcnf-gym evaluate``: every detector on the same benchmark frames, side by side.

>>> checkpoint_path("runs/rcnf").as_posix(), checkpoint_path("runs/x/model.pt").as_posix()
('runs/rcnf/model.pt', 'runs/x/model.pt')
"""

from __future__ import annotations

from collections.abc import Sequence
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


def evaluate(
    benchmark: str | Path, detectors: Sequence[str | Path], out_dir: str | Path, progress: bool = True
) -> dict:
    """Score the benchmark with each detector; write tables, JSON and plots to ``out_dir``."""
    from tqdm import tqdm

    from rcnf_gym.detectors import load

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results, scored, ablations = {}, {}, []
    for path in detectors:
        ckpt = checkpoint_path(path)
        name = ckpt.parent.name if ckpt.name == "model.pt" else ckpt.stem
        detector = load(ckpt)
        episodes: list[EpisodeScores] = list(
            tqdm(score_benchmark(detector, benchmark), desc=f"score {name}", unit="ep", disable=not progress)
        )
        warmup = detector_window(detector) - 1
        results[name] = summarize(episodes, warmup)
        scored[name] = episodes
        if (
            getattr(getattr(detector, "config", None), "kind", None) == "rcnf"
            or type(detector).__name__ == "RCNFDetector"
        ):
            ablations.append(name)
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

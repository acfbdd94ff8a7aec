"""``rcnf-gym demo``: the whole pipeline, small, on the book task, in a few minutes on 2 cores.

1. collect a few expert demonstrations of the book task (train / val / calib1 / calib2 init states);
2. train RC-NF briefly and the context monitor (:mod:`rcnf_gym.detectors.context`) beside it, and
   calibrate their thresholds;
3. roll the expert out under Gripper Open, Slippage and Spatial Misalignment (plus as many normal
   episodes) on held-out init states;
4. evaluate: print the AUC / AP table and save the score-curve plot.

Every step goes through the same library functions as the full commands (``collect``,
:func:`~rcnf_gym.detectors.training.train_detector`, ``build-benchmark``, ``evaluate``); only the sizes are small.
"""

from __future__ import annotations

import time
from pathlib import Path

from rcnf_gym.anomalies import COMPARTMENTS
from rcnf_gym.data.collect import SEED_BASE, SPLITS, EpisodeJob, collect
from rcnf_gym.envs.tasks import BOOK_TASK_INDEX

DEMO_EPISODES = {"train": 8, "val": 2, "calib1": 3, "calib2": 3}


def demo_jobs(episodes: dict[str, int] = DEMO_EPISODES) -> list[EpisodeJob]:
    """Book-task demonstrations spread over the demo splits."""
    jobs, k = [], 0
    for split, n in episodes.items():
        for i in range(n):
            seed = SEED_BASE["demo"] + BOOK_TASK_INDEX * 10_000 + k
            jobs.append(EpisodeJob(BOOK_TASK_INDEX, SPLITS[split][i % len(SPLITS[split])], seed))
            k += 1
    return jobs


def benchmark_jobs(per_anomaly: int = 2, suite: str = "paper") -> list[EpisodeJob]:
    """A small LIBERO-Anomaly-10 slice on the book task: each anomaly, each compartment, normals
    (``suite="extended"``: also each extended family that applies to the book task).

    >>> sorted({j.anomaly for j in benchmark_jobs()}), len(benchmark_jobs())
    (['', 'gripper_open', 'slippage', 'spatial_misalignment'], 14)
    """
    from rcnf_gym.data.benchmark import EXTENDED_ANOMALIES, SUITES, anomaly_applies

    if suite not in SUITES:
        raise ValueError(f"suite={suite!r}; expected one of {list(SUITES)}")
    variants = [("gripper_open", ())] * per_anomaly + [("slippage", ())] * per_anomaly
    variants += [("spatial_misalignment", (("compartment", c),)) for c in COMPARTMENTS]
    if suite == "extended":
        extra = [a for a in EXTENDED_ANOMALIES if anomaly_applies(a, BOOK_TASK_INDEX)]
        variants += [(a, ()) for a in extra for _ in range(per_anomaly)]
    variants += [("", ())] * len(variants)
    test = SPLITS["test"]
    return [
        EpisodeJob(
            BOOK_TASK_INDEX, test[k % len(test)], SEED_BASE["benchmark"] + BOOK_TASK_INDEX * 10_000 + k, a, kw
        )
        for k, (a, kw) in enumerate(variants)
    ]


def run_demo(
    out: str | Path = "runs/demo",
    epochs: int = 8,
    workers: int = 2,
    suite: str = "paper",
    progress: bool = True,
) -> dict:
    """Run the four steps into ``out``; returns the evaluation results.

    RC-NF (``out/rcnf``) and the context monitor (``out/context``) are evaluated on the same
    episodes. ``suite="extended"`` rolls the extended families out too (into
    ``benchmark_extended.h5``) and evaluates the Mahalanobis and kNN baselines beside them (trained
    on the same demonstrations).
    Every argument is checked before the first episode is collected; a run stopped part-way goes on
    from what it finished when run again.
    """
    from rcnf_gym.detectors.training import TrainOptions, train_detector
    from rcnf_gym.errors import BadValueError, check_output, check_positive_int
    from rcnf_gym.eval.evaluate import evaluate

    check_positive_int("--epochs", epochs)
    check_positive_int("--workers", workers)
    if suite not in ("paper", "extended"):
        raise BadValueError("--suite", suite, "'paper' or 'extended'")
    out = check_output(out, directory=True)
    start = time.perf_counter()
    print("[1/4] collecting book-task demonstrations")
    collect(demo_jobs(), out / "demos.h5", workers=workers, progress=progress)
    print(f"[2/4] training RC-NF for {epochs} epochs and calibrating")
    train_detector(
        "rcnf",
        out / "demos.h5",
        out / "rcnf",
        options=TrainOptions(epochs=epochs, resume=True, progress=progress),
    )
    print("      and the context monitor (a k-NN over a 144-frame context), beside it")
    train_detector("context", out / "demos.h5", out / "context", options=TrainOptions(progress=progress))
    detectors = [out / "rcnf", out / "context"]
    if suite == "extended":
        for kind in ("mahalanobis", "knn"):
            train_detector(kind, out / "demos.h5", out / kind, options=TrainOptions(progress=progress))
            detectors.append(out / kind)
    print("[3/4] rolling out the anomalies on held-out init states")
    bench = out / ("benchmark.h5" if suite == "paper" else f"benchmark_{suite}.h5")
    collect(
        benchmark_jobs(suite=suite),
        bench,
        workers=workers,
        progress=progress,
        file_attrs={"benchmark": "LIBERO-Anomaly-10 (demo slice)", "benchmark_suite": suite},
    )
    print("[4/4] evaluating")
    eval_dir = out / ("eval" if suite == "paper" else f"eval_{suite}")
    results = evaluate(bench, detectors, eval_dir, progress=progress)
    print((eval_dir / "results.md").read_text())
    curves = ", ".join(str(eval_dir / f"score_curves_{Path(d).name}.png") for d in detectors)
    print(f"score curves: {curves}; done in {time.perf_counter() - start:.0f} s")
    return results

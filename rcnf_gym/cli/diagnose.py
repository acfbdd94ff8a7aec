"""``rcnf-gym diagnose``: where a detector falls short on a benchmark that ``rcnf-gym evaluate``
scored, from evaluate's score cache (:mod:`rcnf_gym.eval.diagnose`); with ``--smoothing``, the
table of causally smoothed scores and threshold margins (:mod:`rcnf_gym.eval.diagnose_smoothing`).

>>> from rcnf_gym.cli import build_parser
>>> args = build_parser().parse_args(["diagnose", "--detector", "runs/rcnf", "--eval", "runs/eval"])
>>> args.benchmark, args.data, args.smoothing, args.out
(None, None, None, None)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from rcnf_gym.cli.common import output_dir, positive_int, refuse_unless, set_flags
from rcnf_gym.cli.data import DEFAULT_BENCHMARK

DEFAULT_VAL_BENCHMARK = "data/libero_anomaly10_val.h5"
"""``--benchmark``'s default with ``--smoothing``: the validation benchmark (``build-benchmark --split val``)."""
DIAGNOSIS_ONLY = ("data", "stride", "spike_level")
DEFAULT_STRIDE = 8


def run_diagnose(args: argparse.Namespace) -> int:
    """Print where a detector falls short on a benchmark that `rcnf-gym evaluate` scored (it reads
    evaluate's score cache in EVAL_DIR/scores): per task and anomaly the frame AUC / AP, the normal
    episodes' score spikes, the AUC of each expert phase's frames, each anomaly's AUC / AP without
    its grasp and lift frames, and with --data the score level of each demonstration split. Writes
    OUT/diagnosis.md and OUT/diagnosis.json."""
    from rcnf_gym.data.benchmark import benchmark_split
    from rcnf_gym.errors import MissingFileError
    from rcnf_gym.eval.diagnose import diagnose, evaluated_episodes
    from rcnf_gym.eval.diagnose_report import diagnosis_markdown
    from rcnf_gym.eval.diagnose_smoothing import check_test_settings, smoothing_markdown, smoothing_table
    from rcnf_gym.eval.evaluate import check_benchmark, check_detectors, detector_name
    from rcnf_gym.monitoring import detector_warmup

    smoothing = args.smoothing is not None
    refuse_unless(not smoothing, set_flags(args, DIAGNOSIS_ONLY), "to the diagnosis (without --smoothing)")
    refuse_unless(args.data is not None, set_flags(args, ["stride"]), "with --data")
    benchmark = args.benchmark or (DEFAULT_VAL_BENCHMARK if smoothing else DEFAULT_BENCHMARK)
    check_detectors([args.detector])  # there, readable, calibrated
    for path, what in (
        (benchmark, "a benchmark file (`rcnf-gym build-benchmark`)"),
        (args.data, "a demonstrations file"),
    ):
        if path is not None and not Path(path).is_file():
            raise MissingFileError(path, what)
    check_benchmark(benchmark)
    rows = check_test_settings(args.smoothing, benchmark_split(benchmark)) if smoothing else None
    name = detector_name(args.detector)
    out = Path(args.out) if args.out else Path(args.eval) / "diagnose" / name
    output_dir(out)
    detector, episodes = evaluated_episodes(args.detector, benchmark, args.eval, args.include_unverified)
    if smoothing:
        result = smoothing_table(episodes, rows, detector_warmup(detector))
        text = smoothing_markdown(result, f"Score smoothing: {name} on {benchmark}")
        stem = "smoothing"
    else:
        result = diagnose(
            detector,
            episodes,
            benchmark,
            demos=args.data,
            stride=args.stride or DEFAULT_STRIDE,
            spike_level=0.0 if args.spike_level is None else args.spike_level,
        )
        text = diagnosis_markdown(result, f"Diagnosis: {name} on {benchmark}")
        stem = "diagnosis"
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.md").write_text(text)
    (out / f"{stem}.json").write_text(json.dumps(result, indent=2))
    print(text)
    print(f"{stem}.md and {stem}.json in {out}")
    return 0


def add_diagnose_parser(sub: Any) -> argparse.ArgumentParser:
    from rcnf_gym.cli.train import add_detector_argument

    p = sub.add_parser(
        "diagnose",
        help="6. where an evaluated detector falls short: tasks, phases",
        description=run_diagnose.__doc__
        + " With --smoothing: the pooled AUC / AP of each smoothing setting instead (on the validation "
        "benchmark by default; a test-split benchmark is read for the one setting chosen on validation), "
        "written to OUT/smoothing.md and OUT/smoothing.json.",
    )
    add_detector_argument(
        p, required=True, help="the evaluated detector: run folder (with model.pt) or checkpoint file"
    )
    p.add_argument(
        "--eval",
        required=True,
        metavar="EVAL_DIR",
        help="the folder `rcnf-gym evaluate --out` wrote (its scores/)",
    )
    p.add_argument(
        "--benchmark",
        default=None,
        help=f"the benchmark file evaluate scored (default: {DEFAULT_BENCHMARK}; with --smoothing: "
        f"{DEFAULT_VAL_BENCHMARK})",
    )
    p.add_argument(
        "--out", default=None, metavar="DIR", help="output folder (default: EVAL_DIR/diagnose/NAME)"
    )
    p.add_argument(
        "--include-unverified",
        action="store_true",
        help="also count anomalous episodes whose anomaly's outcome check failed, as evaluate's flag",
    )
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        metavar="DEMOS.h5",
        help="demonstrations file: also print each split's score level (mean, median, p95)",
    )
    p.add_argument(
        "--stride",
        type=positive_int,
        default=None,
        help=f"with --data: every STRIDE-th window of the splits (default: {DEFAULT_STRIDE})",
    )
    p.add_argument(
        "--spike-level",
        type=float,
        default=None,
        metavar="LEVEL",
        help="list the normal episodes whose score goes above this (default: 0, in RC-NF's NLL per number)",
    )
    p.add_argument(
        "--smoothing",
        nargs="+",
        default=None,
        metavar="SETTING",
        help="the smoothing table instead of the diagnosis, one or two rows a SETTING: K (the max and the "
        "mean of each frame's last K scores), max:K, mean:K, or margin (score minus threshold); "
        "after the detector's own row. On a test-split benchmark: exactly one max:K, mean:K or margin",
    )
    p.set_defaults(func=run_diagnose)
    return p

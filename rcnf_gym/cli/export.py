"""``rcnf-gym export``: a trained detector as one ONNX file for deployment (:mod:`rcnf_gym.detectors.export`).

>>> from rcnf_gym.cli import build_parser
>>> args = build_parser().parse_args(["export", "--detector", "runs/rcnf", "--out", "rcnf.onnx"])
>>> args.format, args.portable, args.check_data, args.task
('onnx', False, None, None)
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rcnf_gym.cli.common import output_file, positive_int, refuse_unless, set_flags

CHECK_WINDOWS = 256
"""Windows the export is checked on against the PyTorch detector."""


def training_form(detector: Any) -> Any:
    """``detector``, or for RC-NF a copy that scores with the eager training form (what the export
    is checked against: by default RC-NF scores with the inference form too)."""
    return detector.with_backend("eager") if detector.kind == "rcnf" else detector


def check_windows(detector: Any, data: Path | None, count: int) -> dict[str, Any]:
    """Up to ``count`` windows to compare the export on: the ``val`` split of ``data`` (a
    demonstrations file) or, without it, windows of the detector's shapes with random values."""
    import numpy as np

    window, num_points = detector.config.window, detector.config.num_points
    if data is None:
        from rcnf_gym.detectors.export import example_inputs

        points, state, _ = example_inputs(window, num_points, detector.config.state_dim, batch=count)
        return {"points": points.numpy(), "robot_state": state.numpy(), "task": [detector.tasks[0]] * count}
    from rcnf_gym.data.windows import iter_batches
    from rcnf_gym.detectors.training import open_splits

    splits = open_splits(data, window, 1, detector.tasks, pad_start=getattr(detector, "pad_start", False))
    name = "val" if "val" in splits else next(iter(splits))
    batch = next(iter_batches(splits[name], 4 * count))  # a random ``count`` of the first 4 * count
    pick = np.random.default_rng(0).permutation(len(batch["task"]))[:count]
    return {k: np.asarray(v)[pick] for k, v in batch.items() if k in ("points", "robot_state", "task")}


def run_export(args: argparse.Namespace) -> int:
    """Write a trained RC-NF or FailDetect detector to one ONNX file (graph, normalisation, task
    vocabulary, thresholds and calibration), then load it with ONNX Runtime and compare its scores
    with the PyTorch detector's on --windows windows (of --check-data's validation split, or random)."""
    import numpy as np

    from rcnf_gym.cli.train import detector_of
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.export import export_onnx, exportable
    from rcnf_gym.detectors.onnx_detector import load_onnx
    from rcnf_gym.errors import BadValueError, MissingFileError

    if args.out.suffix != ".onnx":
        raise BadValueError("--out", str(args.out), "a file name ending in .onnx")
    if args.check_data is not None and not args.check_data.is_file():
        raise MissingFileError(args.check_data, "a demonstrations file (its val split checks the export)")
    output_file(args.out)
    detector = load(detector_of(args))
    if detector.kind == "per_task":  # a combination exports the member of one task
        if args.task is None:
            raise BadValueError(
                "--task", None, f"one of the combination's tasks {detector.tasks} (it exports one member)"
            )
        detector = detector.member(args.task)
    else:
        refuse_unless(False, set_flags(args, ["task"]), "with a per-task detector")
    if not exportable(detector):
        raise BadValueError(
            "--detector",
            str(args.detector),
            f"an RC-NF or FailDetect detector (this one is {detector.kind!r})",
        )
    path = export_onnx(detector, args.out, portable=args.portable)
    exported = load_onnx(path)
    batch = check_windows(detector, args.check_data, args.windows)
    ours, theirs = exported.score(batch), training_form(detector).score(batch)
    difference = np.abs(ours - theirs)
    where = f"{args.check_data}'s validation windows" if args.check_data else "random windows"
    print(
        f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {detector.kind}, "
        f"{'standard ONNX operators' if exported.meta['portable'] else 'with ONNX Runtime fused operators'})"
    )
    print(
        f"checked on {len(ours)} {where}: ONNX Runtime against PyTorch (the training form), max difference "
        f"{difference.max():.2e} (relative {(difference / np.maximum(np.abs(theirs), 1e-12)).max():.2e})"
    )
    return 0


def add_export_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "export",
        help="tool: a trained detector as one ONNX file (ONNX Runtime)",
        description="Write a trained RC-NF (any ablation) or FailDetect detector to one ONNX file: "
        "inputs points (B,T,N,2), robot_state (B,T,16) float32 and task (B,) int64 (the index in the "
        "file's task vocabulary); output score (B,). Normalisation and task embeddings are in the "
        "graph; tasks, thresholds and calibration in its metadata. rcnf_gym.detectors.load(FILE) "
        "reads it back as a detector scored by ONNX Runtime (pip install 'rcnf-gym[deploy]').",
    )
    p.add_argument(
        "--detector",
        type=Path,
        required=True,
        help="the trained detector: run folder (with model.pt) or checkpoint file",
    )
    p.add_argument("--format", choices=("onnx",), default="onnx", help="the file format (default: onnx)")
    p.add_argument("--out", type=Path, required=True, help="the .onnx file to write")
    p.add_argument(
        "--task",
        default=None,
        help="with a per-task detector (rcnf-gym combine): the task whose member to export",
    )
    p.add_argument(
        "--portable",
        action="store_true",
        help="standard ONNX operators only (for TensorRT and other runtimes; slower in ONNX Runtime)",
    )
    p.add_argument(
        "--check-data",
        type=Path,
        default=None,
        help="a demonstrations file whose validation windows check the export (default: random windows)",
    )
    p.add_argument(
        "--windows",
        type=positive_int,
        default=CHECK_WINDOWS,
        help=f"windows the check scores (default: {CHECK_WINDOWS})",
    )
    p.set_defaults(func=run_export)
    return p

"""``rcnf-gym train-baseline``: train FailDetect or a sanity baseline on the demonstrations, then calibrate.

``rcnf_gym/cli.py`` adds it with ``add_train_baseline_parser(subparsers)`` and runs ``args.func(args)``
(an exit code). Splits come from ``rcnf_gym.data.demos.open_window_splits(path, window, stride)``:
the detector fits on ``train`` (FailDetect reports its loss on ``val``) and calibrates on ``calib1``
(S1) and ``calib2`` (S2) — FailDetect with its functional band, the others with the static
per-task thresholds. Writes ``OUT/model.pt`` (default ``OUT`` = ``runs/<kind>``).

>>> import argparse
>>> parser = argparse.ArgumentParser(prog="rcnf-gym")
>>> _ = add_train_baseline_parser(parser.add_subparsers())
>>> args = parser.parse_args(["train-baseline", "--kind", "knn", "--data", "demos.h5"])
>>> args.kind, args.out, args.k, args.func.__name__
('knn', None, 5, 'run_train_baseline')
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from rcnf_gym.detectors.faildetect.config import FailDetectConfig
from rcnf_gym.detectors.rcnf.cli import (
    add_calibration_arguments,
    add_tasks_argument,
    calibrate_from_args,
    print_thresholds,
    task_names,
)

KINDS = ("faildetect", "mahalanobis", "knn")
_FD = FailDetectConfig()


def add_train_baseline_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``train-baseline``: fit a FailDetect / Mahalanobis / k-NN detector, calibrate, save."""
    p = subparsers.add_parser(
        "train-baseline",
        help="train FailDetect or a sanity baseline on successful demonstrations",
        description="Fit on the train split, calibrate on calib1/calib2, write OUT/model.pt.",
    )
    p.add_argument("--kind", choices=KINDS, required=True, help="which detector")
    p.add_argument("--data", type=Path, required=True, help="HDF5 demonstrations file")
    add_tasks_argument(p)
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/<kind>)")
    p.add_argument("--window", type=int, default=_FD.window, help="frames per window T (default: 12)")
    p.add_argument("--stride", type=int, default=1, help="frames between consecutive windows (default: 1)")
    add_calibration_arguments(p)  # faildetect: --level episode only, and its own band's split
    p.add_argument("--no-calibrate", action="store_true", help="skip calibration on calib1/calib2")
    p.add_argument("--seed", type=int, default=0)
    fd = p.add_argument_group("faildetect")
    fd.add_argument("--epochs", type=int, default=100)
    fd.add_argument("--batch-size", type=int, default=128)
    fd.add_argument("--lr", type=float, default=1e-4)
    fd.add_argument("--down-dims", type=int, nargs="+", default=list(_FD.down_dims), help="U-Net widths")
    fd.add_argument("--task-dim", type=int, default=_FD.task_dim, help="learned task embedding; 0: none")
    fd.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    fd.add_argument("--no-progress", action="store_true", help="no progress bar")
    knn = p.add_argument_group("knn")
    knn.add_argument("--k", type=int, default=5, help="neighbours (default: 5)")
    knn.add_argument(
        "--max-reference", type=int, default=5000, help="reference windows per task (default: 5000)"
    )
    p.set_defaults(func=run_train_baseline)
    return p


def build_detector(args: argparse.Namespace, num_points: int) -> Any:
    """The untrained detector ``args`` ask for."""
    if args.kind == "faildetect":
        from rcnf_gym.detectors.faildetect.detector import FailDetectDetector

        cfg = FailDetectConfig(
            window=args.window, num_points=num_points, down_dims=tuple(args.down_dims), task_dim=args.task_dim
        )
        return FailDetectDetector(cfg, device=args.device)
    from rcnf_gym.detectors.baselines import KNNDetector, MahalanobisDetector

    if args.kind == "knn":
        return KNNDetector(k=args.k, max_reference=args.max_reference, seed=args.seed)
    return MahalanobisDetector(seed=args.seed)


def run_train_baseline(args: argparse.Namespace) -> int:
    from rcnf_gym.data.demos import open_window_splits

    if not args.data.is_file():
        raise SystemExit(
            f"error: no demonstrations file at {str(args.data)!r} (make one with `rcnf-gym collect`)"
        )
    out = args.out or Path("runs") / args.kind
    splits = open_window_splits(args.data, args.window, args.stride, tasks=task_names(args.tasks))
    train, val = splits["train"], splits.get("val")
    det = build_detector(args, num_points=len(train[0]["points"][0]))
    print(f"training {args.kind} on {len(train)} windows of {len(train.tasks)} tasks -> {out}")
    t0 = time.perf_counter()
    if args.kind == "faildetect":
        det.fit(
            train,
            val if val is not None and len(val) else None,
            out_dir=out,
            epochs=args.epochs,
            batch_size=args.batch_size,
            lr=args.lr,
            seed=args.seed,
            device=args.device,
            progress=not args.no_progress,
        )
        seen = args.epochs * len(train)
    else:
        det.fit(train)
        seen = len(train)
    dt = time.perf_counter() - t0
    print(f"trained in {dt:.1f} s ({1e3 * dt / max(seen, 1):.3f} ms per window seen)")
    if args.no_calibrate:
        print("not calibrated (--no-calibrate)")
    elif all(len(splits.get(k, ())) for k in ("calib1", "calib2")):
        calibrate_from_args(det, splits, args)
        print_thresholds(det)
    else:
        print("not calibrated: the data has no calib1/calib2 windows (run `rcnf-gym calibrate` later)")
    path = det.save(out / "model.pt")
    print(f"wrote {path}")
    return 0

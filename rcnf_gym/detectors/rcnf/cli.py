"""``rcnf-gym train``, ``rcnf-gym calibrate`` and ``rcnf-gym reference``: argparse subcommands for RC-NF
(``calibrate`` and ``reference`` take any detector).

``rcnf_gym/cli.py`` adds them with ``add_train_parser(subparsers)`` / ``add_calibrate_parser(subparsers)``
and runs ``args.func(args)`` (an exit code). Both read the demonstrations through
``rcnf_gym.data.demos.open_window_splits(path, window, stride)``, which returns a mapping of split name
to :class:`~rcnf_gym.data.windows.WindowDataset` with the splits ``train``, ``val``, ``calib1`` and
``calib2`` (disjoint sets of successful episodes). Heavy imports happen inside the commands.

>>> import argparse
>>> parser = argparse.ArgumentParser(prog="rcnf-gym")
>>> sub = parser.add_subparsers()
>>> _ = add_train_parser(sub), add_calibrate_parser(sub)
>>> args = parser.parse_args(["train", "--data", "demos.h5", "--epochs", "3"])
>>> args.epochs, str(args.out), args.func.__name__
(3, 'runs/rcnf', 'run_train')
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rcnf_gym.detectors.rcnf.config import ABLATIONS, RCNFConfig, refuse_other_config

_DEFAULTS = RCNFConfig()


def add_train_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``train``: fit RC-NF on the ``train`` split (``val`` for validation), then calibrate."""
    p = subparsers.add_parser(
        "train",
        help="train RC-NF on successful demonstrations",
        description="Maximum-likelihood training of RC-NF with the two-stage BalancedHardSampler schedule. "
        "Writes OUT/last.pt every epoch (resume with --resume), OUT/model.pt, OUT/history.json, OUT/loss.png.",
    )
    p.add_argument("--data", type=Path, required=True, help="HDF5 demonstrations file")
    add_tasks_argument(p)
    p.add_argument("--out", type=Path, default=Path("runs/rcnf"), help="output folder (default: runs/rcnf)")
    p.add_argument("--window", type=int, default=_DEFAULTS.window, help="frames per window T (default: 12)")
    p.add_argument("--stride", type=int, default=1, help="frames between consecutive windows (default: 1)")
    p.add_argument("--epochs", type=int, default=100)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument(
        "--stage2-epoch", type=int, default=None, help="first BalancedHardSampler epoch (default: epochs/2)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt if it exists")
    p.add_argument(
        "--ablation", choices=list(ABLATIONS), default="full", help="a Table 2 variant (default: full)"
    )
    p.add_argument(
        "--hidden", type=int, default=_DEFAULTS.hidden, help="RCPQNet width (default: %(default)s)"
    )
    p.add_argument("--flow-steps", type=int, default=_DEFAULTS.flow_steps, help="K (default: 12)")
    p.add_argument("--no-calibrate", action="store_true", help="skip calibration on calib1/calib2")
    p.add_argument(
        "--per-task",
        action="store_true",
        help="one model per task (OUT/tasks/TASK), joined into one per-task detector in OUT/model.pt; "
        "with --resume, tasks already trained are kept",
    )
    add_calibration_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_train)
    return p


def add_calibrate_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``calibrate``: per-task thresholds Upper_T = mu_T + Q_{1-alpha}(D_T) into a checkpoint."""
    p = subparsers.add_parser(
        "calibrate",
        help="set per-task thresholds of a trained detector",
        description="Upper_T = mu_T + Q_{1-alpha}(D_T) per task, from the calib1 and calib2 episodes "
        "(pooled; --split-calibration: mu_T from calib1, D_T from calib2 only, as in the paper). "
        "Stores the thresholds in the checkpoint.",
    )
    p.add_argument("--model", type=Path, default=Path("runs/rcnf/model.pt"), help="detector checkpoint")
    p.add_argument("--data", type=Path, required=True, help="HDF5 demonstrations file")
    p.add_argument("--stride", type=int, default=1)
    p.add_argument("--out", type=Path, default=None, help="where to write (default: overwrite --model)")
    add_calibration_arguments(p)
    p.set_defaults(func=run_calibrate)
    return p


def add_reference_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``reference``: a detector's score relative to the normal score of similar robot states."""
    p = subparsers.add_parser(
        "reference",
        help="score a detector relative to the normal score of similar robot states",
        description="Wrap a trained detector (any kind) in a StateReferencedDetector: each window's "
        "score minus the mean score of the K calibration windows of its task with the closest robot "
        "state. The calib1/calib2 windows become the reference, and the thresholds are set on their "
        "referenced scores (each window against its task's other episodes). Writes OUT/model.pt.",
    )
    p.add_argument("--detector", type=Path, required=True, help="run directory (with model.pt) or checkpoint")
    p.add_argument("--data", type=Path, required=True, help="HDF5 demonstrations file (calib1, calib2)")
    p.add_argument("--k", type=int, default=5, help="neighbours averaged (default: 5)")
    p.add_argument("--stride", type=int, default=1)
    p.add_argument("--out", type=Path, required=True, help="run directory (writes OUT/model.pt) or .pt file")
    add_calibration_arguments(p)
    p.set_defaults(func=run_reference)
    return p


def add_calibration_arguments(p: argparse.ArgumentParser) -> None:
    """``--alpha``, ``--level`` and ``--split-calibration``: how thresholds come from calib1/calib2."""
    p.add_argument("--alpha", type=float, default=0.05, help="calibration level (default: 0.05)")
    p.add_argument(
        "--level",
        choices=["episode", "window"],
        default="episode",
        help="what alpha bounds: normal episodes with any alarm (default) or normal windows above threshold",
    )
    p.add_argument(
        "--split-calibration",
        action="store_true",
        help="the paper's use of the two splits: mu_T from calib1, the deviations from calib2 only "
        "(default: the deviations of both splits' episodes; a static threshold does not depend on mu_T)",
    )


def calibrate_from_args(det: Any, splits: dict[str, Any], args: argparse.Namespace) -> dict[str, float]:
    """``det.calibrate`` on ``splits``' calib1/calib2 with the options of :func:`add_calibration_arguments`."""
    pooled = False if args.split_calibration else None  # None: the detector's own default
    return det.calibrate(
        splits["calib1"], splits["calib2"], alpha=args.alpha, level=args.level, pooled=pooled
    )


def add_tasks_argument(p: argparse.ArgumentParser) -> None:
    """``--tasks``: which tasks of the demonstrations file to train on (default: all it has)."""
    p.add_argument(
        "--tasks",
        default=None,
        help="tasks to train on: 'all' (LIBERO-10), 'all+variants', or indices/names, comma-separated "
        "(default: every task in --data)",
    )


def task_names(spec: str | None) -> list[str] | None:
    """The task names of a ``--tasks`` value (``None``: every task in the file).

    >>> [name.split("_")[0] for name in task_names("5,2")]
    ['STUDY', 'KITCHEN']
    """
    if spec is None:
        return None
    from rcnf_gym.data.collect import parse_tasks
    from rcnf_gym.envs.tasks import ALL_TASKS

    return [ALL_TASKS[i].name for i in parse_tasks(spec)]


def _splits(
    path: Path, window: int, stride: int, tasks: list[str] | None = None, pad_start: bool = False
) -> Mapping[str, Any]:
    from rcnf_gym.data.demos import open_window_splits

    if not path.is_file():
        raise SystemExit(f"error: no demonstrations file at {str(path)!r} (make one with `rcnf-gym collect`)")
    return open_window_splits(path, window, stride, tasks=tasks, pad_start=pad_start)


def print_thresholds(det: Any) -> None:
    """One line per task: the calibrated threshold, after a line saying how it was calibrated."""
    cal = det.calibration
    if cal.get("method") == "functional_band":
        how = "max of each functional band"
    else:
        how = f"per {cal.get('level', 'window')}, " + ("both splits" if cal.get("pooled") else "calib2")
        if "n_episodes" in cal:
            how += f", {cal['n_episodes']} episodes"
    print(f"thresholds (alpha={cal.get('alpha')}, {how}):")
    for key, value in sorted(det.thresholds.items()):
        print(f"  {value:10.4f}  {key}")


def run_train(args: argparse.Namespace) -> int:
    tasks = task_names(args.tasks)
    if not args.per_task:
        train_rcnf(args, _splits(args.data, args.window, args.stride, tasks), args.out)
        print(f"wrote {args.out / 'model.pt'}")
        return 0
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.per_task import PerTaskDetector

    keys = tasks or list(_splits(args.data, args.window, args.stride)["train"].tasks)
    members = {}
    for i, key in enumerate(keys):
        out = args.out / "tasks" / key
        if args.resume and (out / "model.pt").is_file():
            print(f"[task {i + 1}/{len(keys)}] {key}: trained already ({out / 'model.pt'})")
            members[key] = load(out / "model.pt")
            saved = members[key].config
            refuse_other_config(requested_config(args, saved.num_points), saved, str(out / "model.pt"))
            continue
        print(f"[task {i + 1}/{len(keys)}] {key}")
        members[key] = train_rcnf(args, _splits(args.data, args.window, args.stride, [key]), out)
    det = PerTaskDetector(members)
    det.save(args.out / "model.pt")
    print(f"wrote {args.out / 'model.pt'}: {len(members)} per-task models")
    return 0


def requested_config(args: argparse.Namespace, num_points: int) -> RCNFConfig:
    """The flow ``train``'s options ask for, on data of ``num_points`` points a frame."""
    return RCNFConfig.ablation(
        args.ablation,
        window=args.window,
        num_points=num_points,
        hidden=args.hidden,
        flow_steps=args.flow_steps,
    )


def train_rcnf(args: argparse.Namespace, splits: Mapping[str, Any], out: Path) -> Any:
    """Train (and calibrate) one RC-NF on ``splits`` into ``out`` with the options of ``train``."""
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector

    train, val = splits["train"], splits.get("val")
    num_points = len(train[0]["points"][0])  # N is set by the data (the env's points per window)
    det = RCNFDetector(requested_config(args, num_points), device=args.device)
    print(f"training RC-NF ({args.ablation}) on {len(train)} windows of {len(train.tasks)} tasks -> {out}")
    det.fit(
        train,
        val,
        out_dir=out,
        resume=args.resume,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        stage2_epoch=args.stage2_epoch,
        seed=args.seed,
        device=args.device,
        progress=not args.no_progress,
    )
    if not args.no_calibrate:
        if all(len(splits.get(k, ())) for k in ("calib1", "calib2")):
            calibrate_from_args(det, splits, args)
            det.save(out / "model.pt")
            print_thresholds(det)
        else:
            print("not calibrated: the data has no calib1/calib2 windows (run `rcnf-gym calibrate` later)")
    return det


def run_reference(args: argparse.Namespace) -> int:
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.state_reference import StateReferencedDetector
    from rcnf_gym.eval.evaluate import checkpoint_path

    det = StateReferencedDetector(load(checkpoint_path(args.detector)), k=args.k)
    # every frame's window, padded at the start as the monitor and `evaluate` pad it: the reference
    # must know what the first frames of an episode look like too
    splits = _splits(args.data, det.window, args.stride, getattr(det.base, "tasks", None), pad_start=True)
    empty = [k for k in ("calib1", "calib2") if not len(splits.get(k, ()))]
    if empty:
        raise SystemExit(f"error: {str(args.data)!r} has no windows in split(s) {empty}: cannot reference")
    calibrate_from_args(det, splits, args)
    out = det.save(checkpoint_path(args.out))
    print_thresholds(det)
    print(f"wrote {out}")
    return 0


def run_calibrate(args: argparse.Namespace) -> int:
    from rcnf_gym.detectors import load

    det = load(args.model)
    window = getattr(det, "window", None) or getattr(getattr(det, "config", None), "window", _DEFAULTS.window)
    splits = _splits(args.data, window, args.stride, getattr(det, "tasks", None))
    empty = [k for k in ("calib1", "calib2") if not len(splits.get(k, ()))]
    if empty:
        raise SystemExit(f"error: {str(args.data)!r} has no windows in split(s) {empty}: cannot calibrate")
    calibrate_from_args(det, splits, args)
    out = det.save(args.out or args.model)
    print_thresholds(det)
    print(f"wrote {out}")
    return 0

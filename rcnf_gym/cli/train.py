"""``rcnf-gym train``, ``calibrate``, ``reference`` and ``combine``: making detectors from
demonstrations. ``train --kind rcnf|faildetect|mahalanobis|knn|context`` trains any kind through
:func:`rcnf_gym.detectors.training.train_detector`; every setting of the kind's config dataclass is
a flag (``--hidden``, ``--flow-steps``, ``--down-dims``, ...), with the dataclass's default, and a
flag of another kind is refused. ``train-baseline`` is the deprecated name of ``train --kind``.

>>> from rcnf_gym.cli import build_parser
>>> args = build_parser().parse_args(["train", "--data", "demos.h5", "--epochs", "3"])
>>> args.kind, args.epochs, args.out, args.func.__name__
('rcnf', 3, None, 'run_train')
>>> OPTION_KINDS["k"], sorted(k for k, kinds in OPTION_KINDS.items() if kinds == ("context",))
(('knn', 'context'), ['context_weight', 'short_window', 'still_step'])
"""

from __future__ import annotations

import argparse
from dataclasses import fields
from pathlib import Path
from typing import Any

from rcnf_gym.cli.common import add_progress, deprecated, output_dir, output_file, positive_int
from rcnf_gym.detectors.training import (
    KINDS,
    KNN_DEFAULTS,
    NEURAL,
    CalibrationOptions,
    TrainOptions,
    config_defaults,
)
from rcnf_gym.errors import BadValueError, ConflictingOptionsError

_CAL = CalibrationOptions()
_OPT = TrainOptions()

FIELD_HELP = {
    "window": "frames per window T",
    "num_points": "points per frame N (set by the data; given, it is checked against it)",
    "state_dim": "robot-state numbers per frame (set by the data; given, it is checked against it)",
    "flow_steps": "coupling steps K of the flow",
    "hidden": "RCPQNet width",
    "heads": "attention heads (divides --hidden)",
    "encoder_layers": "transformer encoder layers",
    "scale_bound": "bound of each coupling's log-scale",
    "radius": "R of the point encoder",
    "task_embedding": "condition on the task embedding (off: the no_task_embedding ablation)",
    "robot_state": "condition on the robot state (off: no_robot_state)",
    "positional_branch": "the positional-residual branch (off: no_positional_branch)",
    "shape_branch": "the dynamic-shape branch (off: no_shape_branch)",
    "down_dims": "U-Net widths",
    "step_embed_dim": "flow-time embedding size",
    "kernel_size": "U-Net convolution kernel",
    "n_groups": "group-norm groups (divides each of --down-dims)",
    "task_dim": "learned task embedding size; 0: none (FailDetect's original)",
    "time_scale": "flow time to U-Net step",
    "k": "neighbours averaged",
    "max_reference": "reference windows kept per task",
    "short_window": "frames of the short window inside the context window",
    "context_weight": "weight of the context features against the short window's",
    "still_step": "metres a step below which the arm counts as still",
}


def _kind_fields() -> dict[str, dict[str, Any]]:
    """Each kind's settings and their defaults (from the config dataclasses)."""
    from rcnf_gym.detectors.faildetect.config import FailDetectConfig
    from rcnf_gym.detectors.rcnf.config import RCNFConfig

    rcnf = {f.name: f.default for f in fields(RCNFConfig)}
    fd = {f.name: f.default for f in fields(FailDetectConfig)}
    return {
        "rcnf": rcnf,
        "faildetect": fd,
        "knn": dict(KNN_DEFAULTS),
        "mahalanobis": {"window": KNN_DEFAULTS["window"]},
        "context": config_defaults("context"),
    }


KIND_FIELDS = _kind_fields()
SETTINGS = list(dict.fromkeys(name for kind in KINDS for name in KIND_FIELDS[kind]))
"""Every detector setting that is a ``train`` flag."""

OPTION_KINDS: dict[str, tuple[str, ...]] = {
    name: tuple(k for k in KINDS if name in KIND_FIELDS[k]) for name in SETTINGS
} | {
    "epochs": NEURAL,
    "batch_size": NEURAL,
    "lr": NEURAL,
    "device": NEURAL,
    "stage2_epoch": ("rcnf",),
    "ablation": ("rcnf",),
}
"""The kinds each kind-specific flag applies to (the others are refused)."""


def add_settings_arguments(p: argparse.ArgumentParser) -> None:
    """One flag per setting of every kind's config, default ``None`` (the dataclass's value)."""
    titles = {"rcnf": "RC-NF", "faildetect": "FailDetect", "knn": "k-NN", "context": "context monitor"}
    groups = {kind: p.add_argument_group(f"{titles[kind]} settings (--kind {kind})") for kind in titles}
    shared = p.add_argument_group("settings of several kinds")
    for name in SETTINGS:
        kinds = OPTION_KINDS[name]
        default = KIND_FIELDS[kinds[0]][name]
        group = groups[kinds[0]] if len(kinds) == 1 else shared
        where = "" if len(kinds) == 1 else f" ({', '.join(kinds)})"
        flag = "--" + name.replace("_", "-")
        others = [f"{k}: {_show(KIND_FIELDS[k][name])}" for k in kinds if KIND_FIELDS[k][name] != default]
        shown = "; ".join([_show(default), *others])  # a kind whose default differs says its own
        text = f"{FIELD_HELP.get(name, name)}{where} (default: {shown})"
        if isinstance(default, bool):
            group.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=text)
        elif isinstance(default, tuple):
            group.add_argument(flag, type=positive_int, nargs="+", default=None, metavar="N", help=text)
        elif isinstance(default, float):
            group.add_argument(flag, type=float, default=None, help=text)
        else:
            group.add_argument(flag, type=int, default=None, help=text)


def _show(value: Any) -> str:
    return " ".join(map(str, value)) if isinstance(value, tuple) else str(value)


def add_calibration_arguments(p: argparse.ArgumentParser) -> None:
    """``--alpha``, ``--level`` and ``--split-calibration`` (:class:`CalibrationOptions`)."""
    g = p.add_argument_group(
        "calibration", "how the per-task thresholds come from the calib1/calib2 episodes"
    )
    g.add_argument(
        "--alpha", type=float, default=_CAL.alpha, help=f"calibration level in (0, 1) (default: {_CAL.alpha})"
    )
    g.add_argument(
        "--level",
        choices=["episode", "window"],
        default=_CAL.level,
        help=f"what alpha bounds: normal episodes with any alarm, or normal windows above threshold "
        f"(default: {_CAL.level})",
    )
    g.add_argument(
        "--split-calibration",
        action="store_true",
        help="the paper's use of the two splits: mu_T from calib1, the deviations from calib2 only "
        "(default: the deviations of both splits' episodes; a static threshold does not depend on mu_T)",
    )


def calibration_of(args: argparse.Namespace) -> CalibrationOptions:
    """The :class:`CalibrationOptions` of the flags (checked: ``--alpha 2`` is refused here)."""
    return CalibrationOptions(alpha=args.alpha, level=args.level, split_calibration=args.split_calibration)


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

    >>> [name.split("_")[0] for name in task_names("5,2")], task_names("fetch")
    (['STUDY', 'KITCHEN'], ['FetchPickAndPlace'])
    """
    if spec is None:
        return None
    from rcnf_gym.cli.common import tasks_of
    from rcnf_gym.envs.tasks import task_by_index

    return [task_by_index(i).name for i in tasks_of(spec)]


# ----------------------------------------------------------------------------- train
def add_train_parser(
    sub: Any, name: str = "train", kinds: tuple[str, ...] = KINDS
) -> argparse.ArgumentParser:
    """Add ``train`` (or its deprecated alias ``train-baseline``, ``--kind`` required there)."""
    alias = name != "train"
    p = sub.add_parser(
        name,
        help="deprecated: use `train --kind KIND`"
        if alias
        else "3. train and calibrate a detector (--kind rcnf|faildetect|mahalanobis|knn)",
        description="Fit a detector on the demonstrations' train split (val for the validation loss), "
        "then calibrate its per-task thresholds on calib1/calib2. Writes OUT/model.pt (RC-NF also "
        "OUT/last.pt every epoch: resume with --resume; history.json, loss.png).",
    )
    p.add_argument(
        "--kind",
        choices=kinds,
        default=None if alias else "rcnf",
        required=alias,
        help="which detector (default: rcnf)",
    )
    p.add_argument("--data", type=Path, required=True, help="demonstrations HDF5 file (`rcnf-gym collect`)")
    add_tasks_argument(p)
    p.add_argument("--out", type=Path, default=None, help="run folder (default: runs/KIND)")
    p.add_argument(
        "--stride", type=positive_int, default=1, help="frames between consecutive windows (default: 1)"
    )
    p.add_argument(
        "--per-task",
        action="store_true",
        help="one detector per task (OUT/tasks/TASK), joined into one per-task detector in OUT/model.pt",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="rcnf: continue from OUT/last.pt if it exists; --per-task: keep the tasks trained already",
    )
    p.add_argument("--seed", type=int, default=_OPT.seed, help=f"(default: {_OPT.seed})")
    p.add_argument(
        "--no-calibrate", action="store_true", help="skip calibration (run `rcnf-gym calibrate` later)"
    )
    add_progress(p)
    opt = p.add_argument_group(
        "optimisation (--kind rcnf, faildetect)",
        "defaults: the kind's training config (rcnf: 100 epochs, batch 256, lr 1e-3; faildetect: 100, 128, 1e-4)",
    )
    opt.add_argument("--epochs", type=positive_int, default=None)
    opt.add_argument("--batch-size", type=positive_int, default=None)
    opt.add_argument("--lr", type=float, default=None, help="peak learning rate")
    opt.add_argument("--device", default=None, help="torch device: cpu (default), cuda, cuda:N, mps")
    opt.add_argument(
        "--stage2-epoch",
        type=int,
        default=None,
        help="rcnf: first BalancedHardSampler epoch (default: epochs/2)",
    )
    from rcnf_gym.detectors.rcnf.config import ABLATIONS

    opt.add_argument(
        "--ablation",
        choices=list(ABLATIONS),
        default=None,
        help="rcnf: a Table 2 variant (default: full); its switches sit under the flags given",
    )
    add_settings_arguments(p)
    add_calibration_arguments(p)
    p.set_defaults(func=run_train, deprecated_name=name if alias else None)
    return p


def run_train(args: argparse.Namespace) -> int:
    """``train``: check every flag against ``--kind``, then :func:`train_detector`."""
    from rcnf_gym.detectors.training import train_detector

    if args.deprecated_name:
        deprecated(f"`rcnf-gym {args.deprecated_name}`", f"`rcnf-gym train --kind {args.kind}` (same flags)")
    refused = [
        f"--{name.replace('_', '-')} (--kind {'/'.join(kinds)})"
        for name, kinds in OPTION_KINDS.items()
        if getattr(args, name, None) is not None and args.kind not in kinds
    ]
    if refused:
        verb, it = ("applies", "it") if len(refused) == 1 else ("apply", "them")
        raise ConflictingOptionsError(
            f"{', '.join(refused)} {verb} to another kind, not --kind {args.kind}; leave {it} out"
        )
    config = {
        name: getattr(args, name) for name in KIND_FIELDS[args.kind] if getattr(args, name, None) is not None
    }
    if "down_dims" in config:
        config["down_dims"] = tuple(config["down_dims"])
    options = TrainOptions(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        stage2_epoch=args.stage2_epoch,
        seed=args.seed,
        device=args.device or _OPT.device,
        resume=args.resume,
        progress=not args.no_progress,
    )
    calibration = None if args.no_calibrate else calibration_of(args)
    out = args.out or Path("runs") / args.kind
    output_dir(out)
    train_detector(
        args.kind,
        args.data,
        out,
        config=config,
        ablation=args.ablation,
        tasks=task_names(args.tasks),
        stride=args.stride,
        per_task=args.per_task,
        options=options,
        calibration=calibration,
    )
    print(f"wrote {out / 'model.pt'}")
    return 0


# ----------------------------------------------------------------------------- calibrate
def add_detector_argument(p: argparse.ArgumentParser, required: bool = True, help: str = "") -> None:
    """``--detector``: a trained detector, as a run folder (with model.pt) or a checkpoint file."""
    p.add_argument(
        "--detector",
        type=Path,
        default=None,
        required=required,
        help=help or "a trained detector: run folder (with model.pt) or checkpoint file",
    )


def detector_of(args: argparse.Namespace) -> Path:
    """``--detector`` (or the deprecated ``--model``) as a checkpoint path that exists."""
    from rcnf_gym.errors import MissingFileError
    from rcnf_gym.eval.evaluate import checkpoint_path

    if getattr(args, "model", None) is not None:
        deprecated("--model", "--detector (a run folder or a checkpoint file)")
        if args.detector is not None:
            raise ConflictingOptionsError("--detector and its deprecated alias --model: give one")
        args.detector = args.model
    if args.detector is None:
        raise BadValueError(
            "--detector", None, "a trained detector: a run folder (with model.pt) or a .pt file"
        )
    ckpt = checkpoint_path(args.detector)
    if not ckpt.is_file():
        raise MissingFileError(ckpt, "a trained detector: a run folder with model.pt, or a .pt file")
    return ckpt


def run_calibrate(args: argparse.Namespace) -> int:
    """Per-task thresholds Upper_T = mu_T + Q_{1-alpha}(D_T) into a trained detector's checkpoint."""
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.training import calibration_splits_or_error, open_splits, thresholds_report
    from rcnf_gym.eval.evaluate import checkpoint_path
    from rcnf_gym.monitoring import detector_window

    ckpt = detector_of(args)
    calibration = calibration_of(args)
    out = checkpoint_path(args.out) if args.out is not None else ckpt
    output_file(out)
    det = load(ckpt)
    splits = open_splits(
        args.data,
        detector_window(det),
        args.stride,
        getattr(det, "tasks", None),
        pad_start=getattr(det, "pad_start", False),
    )
    calibration_splits_or_error(splits, args.data, "calibrate")
    calibration.apply(det, splits)
    out = det.save(out)
    print(thresholds_report(det))
    print(f"wrote {out}")
    return 0


def add_calibrate_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "calibrate",
        help="4. set a trained detector's per-task thresholds again",
        description="Upper_T = mu_T + Q_{1-alpha}(D_T) per task, from the calib1 and calib2 episodes "
        "(pooled; --split-calibration: mu_T from calib1, D_T from calib2 only, as in the paper). "
        "Stores the thresholds in the checkpoint.",
    )
    add_detector_argument(
        p,
        required=False,
        help="the trained detector: run folder (with model.pt) or checkpoint file (required)",
    )
    p.add_argument(
        "--model", type=Path, default=None, help=argparse.SUPPRESS
    )  # deprecated alias of --detector
    p.add_argument("--data", type=Path, required=True, help="demonstrations HDF5 file (calib1, calib2)")
    p.add_argument(
        "--stride", type=positive_int, default=1, help="frames between consecutive windows (default: 1)"
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="run folder or .pt file to write (default: the detector's own checkpoint)",
    )
    add_calibration_arguments(p)
    p.set_defaults(func=run_calibrate)
    return p


# ----------------------------------------------------------------------------- reference
GRID_ONLY = ("val_benchmark", "val_eval")
"""The flags of ``reference --grid`` (refused without it)."""


def run_reference(args: argparse.Namespace) -> int:
    """A detector's score relative to the normal score of similar robot states (``--grid``: the
    best of several ``--k`` x ``--reach`` settings on a validation benchmark)."""
    from rcnf_gym.cli.common import refuse_unless, set_flags
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.state_reference import StateReferencedDetector, check_neighbours
    from rcnf_gym.detectors.training import calibration_splits_or_error, open_splits, thresholds_report
    from rcnf_gym.eval.evaluate import checkpoint_path

    refuse_unless(args.grid, set_flags(args, GRID_ONLY), "with --grid")
    for flag, values in (("--k", args.k), ("--reach", args.reach)):
        if len(values) > 1 and not args.grid:
            shown = " ".join("none" if v is None else str(v) for v in values)
            raise ConflictingOptionsError(
                f"{flag} {shown}: several values apply with --grid only; give one, or add --grid "
                "(with --val-benchmark and --val-eval)"
            )
    ckpt = detector_of(args)
    calibration = calibration_of(args)
    if args.grid:
        return _reference_grid(args, ckpt, calibration)
    out = checkpoint_path(args.out)
    output_file(out)
    (k,), (reach,) = args.k, args.reach
    det = StateReferencedDetector(load(ckpt), k=k, reach=reach)
    # every frame's window, padded at the start as the monitor and `evaluate` pad it: the reference
    # must know what the first frames of an episode look like too
    splits = open_splits(args.data, det.window, args.stride, getattr(det.base, "tasks", None), pad_start=True)
    calibration_splits_or_error(splits, args.data, "reference")
    check_neighbours([k], splits, calibration.split_calibration, args.data)
    calibration.apply(det, splits)
    written = det.save(out)
    print(thresholds_report(det))
    print(f"wrote {written}")
    return 0


def _reference_grid(args: argparse.Namespace, ckpt: Path, calibration: CalibrationOptions) -> int:
    """``reference --grid``: :func:`~rcnf_gym.eval.reference_grid.reference_grid`, its table printed
    and written, the best setting's detector saved as OUT/model.pt."""
    from rcnf_gym.detectors.training import thresholds_report
    from rcnf_gym.eval.reference_grid import check_validation_benchmark, reference_grid, write_grid

    missing = [
        f for f, v in (("--val-benchmark", args.val_benchmark), ("--val-eval", args.val_eval)) if v is None
    ]
    if missing:
        raise ConflictingOptionsError(
            f"--grid needs {' and '.join(missing)}: the validation benchmark the settings are compared "
            "on, and the `rcnf-gym evaluate --out` folder whose score cache has the detector's scores of it"
        )
    if args.out.suffix == ".pt":
        raise ConflictingOptionsError(
            f"--out {args.out}: with --grid, a run folder (it gets model.pt, grid.md, grid.json); got a .pt file"
        )
    output_dir(args.out)
    check_validation_benchmark(args.val_benchmark)
    grid = reference_grid(
        ckpt,
        args.data,
        args.val_benchmark,
        args.val_eval,
        ks=args.k,
        reaches=args.reach,
        calibration=calibration,
        stride=args.stride,
    )
    md, js = write_grid(grid, args.out)
    written = grid.best.save(args.out / "model.pt")
    print(md.read_text())
    print(thresholds_report(grid.best))
    print(f"chose {grid.best_row.label} ((AUC+AP)/2 {grid.best_row.figure:.4f} on {args.val_benchmark})")
    print(f"wrote {written}, {md.name} and {js.name}")
    return 0


def reach_value(text: str) -> float | None:
    """An argparse type: a ``--reach`` quantile in (0, 1), or ``none`` (no fallback).

    >>> reach_value("0.5"), reach_value("None")
    (0.5, None)
    """
    if text.strip().lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a quantile in (0, 1) or 'none'") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"got {value}, expected a quantile in (0, 1) or 'none'")
    return value


def add_reference_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "reference",
        help="4. a detector scored relative to similar normal robot states",
        description="Wrap a trained detector (any kind) in a StateReferencedDetector: each window's "
        "score minus the mean score of the K calibration windows of its task with the closest robot "
        "state (beyond REACH, the quantile of normal windows' distances, the level gives way to the "
        "task's median). The calib1/calib2 windows become the reference, and the thresholds are set "
        "on their referenced scores (each window against its task's other episodes). Writes "
        "OUT/model.pt. --grid: every --k x --reach setting on a validation benchmark, a table of them "
        "(OUT/grid.md, grid.json), and the best (AUC+AP)/2 one as OUT/model.pt.",
    )
    add_detector_argument(p, required=True)
    p.add_argument("--data", type=Path, required=True, help="demonstrations HDF5 file (calib1, calib2)")
    p.add_argument(
        "--k",
        type=positive_int,
        nargs="+",
        default=[5],
        help="neighbours averaged (default: 5); with --grid, several",
    )
    p.add_argument(
        "--reach",
        type=reach_value,
        nargs="+",
        default=[0.9],
        metavar="Q|none",
        help="quantile of the normal windows' k-th-neighbour distances beyond which the level gives way "
        "to the task's median score, or 'none' (default: 0.9); with --grid, several",
    )
    p.add_argument(
        "--stride", type=positive_int, default=1, help="frames between consecutive windows (default: 1)"
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="run folder (writes OUT/model.pt) or .pt file; with --grid, a run folder",
    )
    add_calibration_arguments(p)
    grid = p.add_argument_group(
        "grid", "--grid: choose k and reach on a validation benchmark (never the test one)"
    )
    grid.add_argument(
        "--grid",
        action="store_true",
        help="try every --k x --reach; print and write the table, keep the best (AUC+AP)/2 as OUT/model.pt",
    )
    grid.add_argument(
        "--val-benchmark",
        type=Path,
        default=None,
        help="the validation benchmark (`build-benchmark --split val`; a test-split file is refused)",
    )
    grid.add_argument(
        "--val-eval",
        type=Path,
        default=None,
        help="the folder of `rcnf-gym evaluate --benchmark VAL --detectors DETECTOR --out DIR`: "
        "the detector's cached scores of the validation episodes",
    )
    p.set_defaults(func=run_reference)
    return p


# ----------------------------------------------------------------------------- combine
def run_combine(args: argparse.Namespace) -> int:
    """Combine trained detectors (one per task, e.g. `train --tasks K`) into one per-task detector."""
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.per_task import PerTaskDetector
    from rcnf_gym.errors import MissingFileError
    from rcnf_gym.eval.evaluate import checkpoint_path, detector_name

    if args.candidates is not None:  # one member per task from candidate runs
        from rcnf_gym.experiments.selection import combine_members

        if args.detectors is not None:
            raise ConflictingOptionsError("--detectors and --candidates: give one")
        output_file(checkpoint_path(args.out))
        combine_members(args.candidates, args.out, select_on=args.select_on)
        return 0
    if args.select_on is not None:
        raise ConflictingOptionsError("--select-on applies with --candidates only")
    if args.detectors is None:
        raise BadValueError("--detectors", None, "run folders or checkpoints to join (or --candidates)")
    paths = [checkpoint_path(run) for run in args.detectors]
    seen: dict[Path, str] = {}
    for run, ckpt in zip(args.detectors, paths, strict=True):
        if ckpt.resolve() in seen:
            raise ConflictingOptionsError(
                f"--detectors: {str(run)!r} is given twice (as {seen[ckpt.resolve()]!r}); expected each detector once"
            )
        seen[ckpt.resolve()] = str(run)
        if not ckpt.is_file():
            raise MissingFileError(ckpt, "a trained detector: a run folder with model.pt, or a .pt file")
    out = checkpoint_path(args.out)
    output_file(out)
    members = {}
    for run, ckpt in zip(args.detectors, paths, strict=True):
        name = detector_name(run)  # its run directory; the whole path where two share one
        members[str(ckpt.parent) if name in members else name] = load(ckpt)
    det = PerTaskDetector(members)
    written = det.save(out)
    print(f"{len(det.tasks)} tasks from {len(members)} detectors -> {written}")
    return 0


def add_combine_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "combine",
        help="4. join detectors of different tasks into one",
        description=run_combine.__doc__,
    )
    p.add_argument(
        "--detectors", nargs="+", default=None, help="run folders (with model.pt) or checkpoint files"
    )
    p.add_argument(
        "--candidates",
        nargs="+",
        default=None,
        help="instead of --detectors: per-task runs; each task's member from the first that has it "
        "(with --select-on: from the best on that task)",
    )
    p.add_argument(
        "--select-on",
        type=Path,
        default=None,
        metavar="VAL_RESULTS",
        help="with --candidates: the results.json of `evaluate` on a validation benchmark that scored "
        "every candidate; each task's member from the candidate with the best (AUC + AP) / 2 there",
    )
    p.add_argument("--out", type=Path, required=True, help="run folder (writes OUT/model.pt) or .pt file")
    p.set_defaults(func=run_combine)
    return p

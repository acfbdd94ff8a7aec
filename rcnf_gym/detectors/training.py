"""Training any detector kind on a demonstrations file, then calibrating it: the one function that
``rcnf-gym train``, ``rcnf-gym demo`` and ``benchmarks/recovery.py`` call.

The demonstrations are read with :func:`rcnf_gym.data.demos.open_window_splits`: the detector fits
on ``train`` (``val`` for the neural detectors' validation loss) and calibrates on ``calib1`` /
``calib2``. Sizes come from the kind's config dataclass (:class:`~rcnf_gym.detectors.rcnf.config.RCNFConfig`,
:class:`~rcnf_gym.detectors.faildetect.config.FailDetectConfig`, the k-NN's ``k`` / ``max_reference``),
optimisation defaults from the kind's training config (``TrainConfig``, ``FailDetectTrainConfig``),
so every default is written once. Everything is checked before the data is read.

>>> resolve_config("rcnf", {"hidden": 64}, ablation="no_robot_state")["robot_state"]
False
>>> resolve_config("knn", {"k": 3})
{'window': 12, 'k': 3, 'max_reference': 5000}
>>> resolve_config("knn", {"hidden": 64})
Traceback (most recent call last):
...
rcnf_gym.errors.ConflictingOptionsError: hidden does not apply to kind 'knn'; its settings are: window, k, max_reference
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any

from rcnf_gym.constants import WINDOW as DEFAULT_WINDOW
from rcnf_gym.errors import (
    BadValueError,
    ConflictingOptionsError,
    MissingFileError,
    UnknownNameError,
    WrongFileKindError,
    check_device,
    check_fraction,
    check_positive_int,
)

KINDS = ("rcnf", "faildetect", "mahalanobis", "knn", "context")
"""The detector kinds :func:`train_detector` trains."""

NEURAL = ("rcnf", "faildetect")
"""The kinds trained by gradient descent (epochs, batch size, learning rate, device)."""

KNN_DEFAULTS = {"window": DEFAULT_WINDOW, "k": 5, "max_reference": 5000}
"""The k-NN baseline's settings (:class:`~rcnf_gym.detectors.baselines.KNNDetector`'s defaults)."""

DATA_FIELDS = ("num_points", "state_dim")
"""Config fields the demonstrations decide; a value given for one is checked against the data."""


@dataclass(frozen=True)
class TrainOptions:
    """How to train (not what): ``None`` takes the kind's training-config default (RC-NF's
    ``TrainConfig``: 100 epochs, batch 256, lr 1e-3; FailDetect's: 100, 128, 1e-4).
    ``stage2_epoch`` is RC-NF's (first BalancedHardSampler epoch, default epochs / 2); ``resume``
    continues RC-NF from ``OUT/last.pt`` and, per task, keeps the tasks trained already."""

    epochs: int | None = None
    batch_size: int | None = None
    lr: float | None = None
    stage2_epoch: int | None = None
    seed: int = 0
    device: str = "cpu"
    resume: bool = False
    progress: bool = True

    def fit_kwargs(self) -> dict[str, Any]:
        """The keywords a neural detector's ``fit`` takes (unset ones left to its config)."""
        given = {k: getattr(self, k) for k in ("epochs", "batch_size", "lr", "stage2_epoch")}
        return {k: v for k, v in given.items() if v is not None} | {
            "seed": self.seed,
            "device": self.device,
            "progress": self.progress,
        }


@dataclass(frozen=True)
class CalibrationOptions:
    """How thresholds come from calib1/calib2: ``alpha`` bounds the share of normal ``level``
    units (``episode``: episodes with any alarm; ``window``: windows above threshold);
    ``split_calibration``: the paper's use of the splits (mu_T from calib1, deviations from calib2).

    >>> CalibrationOptions(alpha=2)
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.BadValueError: --alpha: got 2, expected a number in (0, 1)
    """

    alpha: float = 0.05
    level: str = "episode"
    split_calibration: bool = False

    def __post_init__(self) -> None:
        check_fraction("--alpha", self.alpha)
        if self.level not in ("episode", "window"):
            raise BadValueError("--level", self.level, "'episode' or 'window'")

    def apply(self, detector: Any, splits: Mapping[str, Any]) -> dict[str, float]:
        """``detector.calibrate`` on ``splits``' calib1/calib2 with these options."""
        pooled = False if self.split_calibration else None  # None: the detector's own default
        return detector.calibrate(
            splits["calib1"], splits["calib2"], alpha=self.alpha, level=self.level, pooled=pooled
        )


def config_defaults(kind: str) -> dict[str, Any]:
    """The default settings of ``kind``'s detector (what :func:`resolve_config` starts from).

    >>> config_defaults("faildetect")["down_dims"], config_defaults("mahalanobis")
    ((32, 64, 128), {'window': 12})
    """
    if kind == "rcnf":
        from rcnf_gym.detectors.rcnf.config import RCNFConfig

        return asdict(RCNFConfig())
    if kind == "faildetect":
        from rcnf_gym.detectors.faildetect.config import FailDetectConfig

        return asdict(FailDetectConfig())
    if kind == "knn":
        return dict(KNN_DEFAULTS)
    if kind == "mahalanobis":
        return {"window": DEFAULT_WINDOW}
    if kind == "context":
        from rcnf_gym.detectors.context import CONTEXT_DEFAULTS

        return dict(CONTEXT_DEFAULTS)
    raise UnknownNameError("--kind", kind, KINDS)


def resolve_config(
    kind: str, config: Mapping[str, Any] | Any | None = None, ablation: str | None = None
) -> dict[str, Any]:
    """``kind``'s settings with ``config``'s overrides (a mapping of field names or a config
    dataclass) and, for RC-NF, a Table 2 ``ablation``'s switches under them; checked (unknown
    fields, values the config refuses) without reading any data."""
    defaults = config_defaults(kind)
    if config is None:
        given: dict[str, Any] = {}
    elif is_dataclass(config) and not isinstance(config, type):
        given = asdict(config)
    else:
        given = dict(config)
    unknown = [k for k in given if k not in defaults]
    if unknown:
        raise ConflictingOptionsError(
            f"{', '.join(unknown)} does not apply to kind {kind!r}; its settings are: {', '.join(defaults)}"
        )
    if ablation not in (None, "full") and kind != "rcnf":
        raise ConflictingOptionsError(f"--ablation {ablation} applies to --kind rcnf only; got --kind {kind}")
    settings = {**defaults, **given}
    if kind == "rcnf":
        from rcnf_gym.detectors.rcnf.config import ABLATIONS, RCNFConfig

        if ablation is not None and ablation not in ABLATIONS:
            raise UnknownNameError("--ablation", ablation, ABLATIONS)
        switches = ABLATIONS[ablation or "full"]
        settings = {**defaults, **switches, **given}
        _checked(lambda: RCNFConfig(**settings))
    elif kind == "faildetect":
        from rcnf_gym.detectors.faildetect.config import FailDetectConfig

        settings["down_dims"] = tuple(settings["down_dims"])
        _checked(lambda: FailDetectConfig(**settings))
    elif kind == "context":
        _checked(lambda: build_detector(kind, settings))
    else:
        check_positive_int("window", settings["window"], minimum=2)
        if kind == "knn":
            check_positive_int("k", settings["k"])
            check_positive_int("max_reference", settings["max_reference"])
    return settings


def _checked(build: Callable[[], Any]) -> Any:
    """``build()``, its ValueError (a config's own check) as a user error."""
    try:
        return build()
    except BadValueError:
        raise
    except ValueError as err:
        raise BadValueError("detector settings", str(err), "settings the config accepts") from err


def check_train_options(kind: str, options: TrainOptions) -> None:
    """Refuse options that do not apply to ``kind``, and bad values, before any work."""
    if kind not in KINDS:
        raise UnknownNameError("--kind", kind, KINDS)
    for name in ("epochs", "batch_size"):
        if getattr(options, name) is not None:
            check_positive_int(f"--{name.replace('_', '-')}", getattr(options, name))
    if options.lr is not None and not (isinstance(options.lr, int | float) and options.lr > 0):
        raise BadValueError("--lr", options.lr, "a number > 0")
    if options.stage2_epoch is not None:
        check_positive_int("--stage2-epoch", options.stage2_epoch, minimum=0)
    if kind not in NEURAL:
        set_ = [n for n in ("epochs", "batch_size", "lr") if getattr(options, n) is not None]
        if options.device != "cpu":
            set_.append("device")
        if set_:
            flags = ", ".join(f"--{n.replace('_', '-')}" for n in set_)
            raise ConflictingOptionsError(
                f"{flags} apply to the trained kinds ({', '.join(NEURAL)}) only; got --kind {kind}"
            )
    if options.stage2_epoch is not None and kind != "rcnf":
        raise ConflictingOptionsError(f"--stage2-epoch applies to --kind rcnf only; got --kind {kind}")
    check_device(options.device)


def open_splits(
    data: str | Path,
    window: int,
    stride: int = 1,
    tasks: Sequence[str] | None = None,
    pad_start: bool = False,
) -> Mapping[str, Any]:
    """The demonstrations' window splits (train, val, calib1, calib2), or a clear error for a missing
    file or one that holds a benchmark."""
    from rcnf_gym.data.demos import open_window_splits

    path = check_demonstrations(data)
    check_positive_int("--stride", stride)
    return open_window_splits(path, window, stride, tasks=list(tasks) if tasks else None, pad_start=pad_start)


def check_demonstrations(data: str | Path) -> Path:
    """``data`` as a path to a file that can hold demonstrations: there, and not a benchmark."""
    path = Path(data)
    if not path.is_file():
        raise MissingFileError(path, "a demonstrations file (make one with `rcnf-gym collect`)")
    _refuse_benchmark(path)
    return path


def _refuse_benchmark(path: Path) -> None:
    """A benchmark file is not demonstrations (its normal episodes are held-out init states)."""
    try:
        import h5py

        with h5py.File(path, "r") as f:
            kind = f.attrs.get("benchmark")
    except OSError:
        return  # not HDF5: the reader says what it is
    if kind is not None:
        raise WrongFileKindError(
            path, f"a {kind!s} benchmark file", "a demonstrations file (`rcnf-gym collect`) for --data"
        )


def calibration_splits_or_error(splits: Mapping[str, Any], data: str | Path, doing: str) -> None:
    """Raise if ``splits`` lacks calib1/calib2 windows (``doing``: what needed them)."""
    empty = [k for k in ("calib1", "calib2") if not len(splits.get(k, ()))]
    if empty:
        raise WrongFileKindError(
            data,
            f"no windows in split(s) {empty}",
            f"demonstrations with calib1 and calib2 episodes to {doing}",
        )


def thresholds_report(detector: Any) -> str:
    """How the detector was calibrated, then one line per task with its threshold."""
    cal = detector.calibration
    if cal.get("method") == "functional_band":
        how = "max of each functional band"
    else:
        how = f"per {cal.get('level', 'window')}, " + ("both splits" if cal.get("pooled") else "calib2")
        if "n_episodes" in cal:
            how += f", {cal['n_episodes']} episodes"
    lines = [f"thresholds (alpha={cal.get('alpha')}, {how}):"]
    lines += [f"  {value:10.4f}  {key}" for key, value in sorted(detector.thresholds.items())]
    return "\n".join(lines)


def build_detector(kind: str, settings: Mapping[str, Any], options: TrainOptions = TrainOptions()) -> Any:
    """The untrained detector of ``kind`` with the :func:`resolve_config` ``settings``."""
    if kind == "rcnf":
        from rcnf_gym.detectors.rcnf.config import RCNFConfig
        from rcnf_gym.detectors.rcnf.detector import RCNFDetector

        return RCNFDetector(RCNFConfig(**settings), device=options.device)
    if kind == "faildetect":
        from rcnf_gym.detectors.faildetect.config import FailDetectConfig
        from rcnf_gym.detectors.faildetect.detector import FailDetectDetector

        return FailDetectDetector(FailDetectConfig(**settings), device=options.device)
    from rcnf_gym.detectors.baselines import KNNDetector, MahalanobisDetector

    if kind == "knn":
        return KNNDetector(k=settings["k"], max_reference=settings["max_reference"], seed=options.seed)
    if kind == "context":
        from rcnf_gym.detectors.context import ContextKNNDetector

        return ContextKNNDetector(**settings, seed=options.seed)
    return MahalanobisDetector(seed=options.seed)


def _fit_settings(kind: str, settings: Mapping[str, Any], given: Mapping[str, Any], train: Any) -> dict:
    """``settings`` with the data's sizes (points a frame, robot-state size); a size given that the
    data does not have is refused."""
    settings = dict(settings)
    first = train[0]
    sizes = {"num_points": len(first["points"][0]), "state_dim": len(first["robot_state"][0])}
    for name, value in sizes.items():
        if name not in settings:
            continue
        if name in given and int(given[name]) != value:
            raise ConflictingOptionsError(
                f"--{name.replace('_', '-')} {given[name]}: the demonstrations have {value} "
                f"({'points a frame' if name == 'num_points' else 'robot-state numbers a frame'})"
            )
        settings[name] = value
    return settings


def _train_one(
    kind: str,
    settings: Mapping[str, Any],
    given: Mapping[str, Any],
    splits: Mapping[str, Any],
    out: Path,
    options: TrainOptions,
    calibration: CalibrationOptions | None,
    log: Callable[[str], None],
    label: str,
) -> Any:
    train, val = splits["train"], splits.get("val")
    if not len(train):
        raise WrongFileKindError(out, "no training windows", "demonstrations with a train split")
    det = build_detector(kind, _fit_settings(kind, settings, given, train), options)
    log(f"training {label} on {len(train)} windows of {len(train.tasks)} tasks -> {out}")
    t0 = time.perf_counter()
    if kind in NEURAL:
        val = val if val is not None and len(val) else None
        extra = {"resume": options.resume} if kind == "rcnf" else {}
        det.fit(train, val, out_dir=out, **extra, **options.fit_kwargs())
        seen = len(det.history) * len(train) if getattr(det, "history", None) else len(train)
    else:
        det.fit(train)
        seen = len(train)
    dt = time.perf_counter() - t0
    log(f"trained in {dt:.1f} s ({1e3 * dt / max(seen, 1):.3f} ms per window seen)")
    if calibration is None:
        log("not calibrated (run `rcnf-gym calibrate` later)")
    elif all(len(splits.get(k, ())) for k in ("calib1", "calib2")):
        calibration.apply(det, splits)
        log(thresholds_report(det))
    else:
        log("not calibrated: the data has no calib1/calib2 windows (run `rcnf-gym calibrate` later)")
    det.save(out / "model.pt")
    return det


def train_detector(
    kind: str,
    data: str | Path,
    out: str | Path,
    *,
    config: Mapping[str, Any] | Any | None = None,
    ablation: str | None = None,
    tasks: Sequence[str] | None = None,
    stride: int = 1,
    per_task: bool = False,
    options: TrainOptions = TrainOptions(),
    calibration: CalibrationOptions | None = CalibrationOptions(),
    log: Callable[[str], None] = print,
) -> Any:
    """Train a ``kind`` detector on the demonstrations ``data`` into the run folder ``out``
    (``OUT/model.pt``; RC-NF also ``OUT/last.pt`` every epoch, ``history.json``, ``loss.png``), then
    calibrate it (``calibration=None``: not). Returns the detector.

    ``config``: overrides of the kind's settings (:func:`resolve_config`); ``tasks``: task names to
    train on (default: every task in ``data``); ``per_task``: one detector per task in
    ``OUT/tasks/TASK``, joined into one :class:`~rcnf_gym.detectors.per_task.PerTaskDetector` (with
    ``options.resume``, tasks trained already are kept). ``log`` receives the progress lines.
    """
    check_train_options(kind, options)
    if options.resume and kind != "rcnf" and not per_task:
        raise ConflictingOptionsError(
            f"--resume continues RC-NF training (or, with --per-task, keeps trained tasks); got --kind {kind}"
        )
    given = (
        dict(asdict(config)) if is_dataclass(config) and not isinstance(config, type) else dict(config or {})
    )
    settings = resolve_config(kind, config, ablation)
    out = Path(out)
    label = {"rcnf": f"RC-NF ({ablation or 'full'})"}.get(kind, kind)
    window = int(settings["window"])
    check_demonstrations(data)
    save_settings(
        out,
        {
            "kind": kind,
            "data": str(data),
            "tasks": list(tasks) if tasks else None,
            "stride": stride,
            "per_task": per_task,
            "ablation": ablation,
            "settings": settings,
            "options": asdict(options),
            "calibration": None if calibration is None else asdict(calibration),
        },
    )
    from rcnf_gym.detectors.base import detector_class

    pad_start = detector_class(kind).pad_start
    if not per_task:
        splits = open_splits(data, window, stride, tasks, pad_start=pad_start)
        return _train_one(kind, settings, given, splits, out, options, calibration, log, label)
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.per_task import PerTaskDetector

    keys = list(tasks or open_splits(data, window, stride)["train"].tasks)
    members = {}
    for i, key in enumerate(keys):
        task_out = out / "tasks" / key
        if options.resume and (task_out / "model.pt").is_file():
            log(f"[task {i + 1}/{len(keys)}] {key}: trained already ({task_out / 'model.pt'})")
            members[key] = load(task_out / "model.pt")
            _refuse_other_settings(members[key], kind, settings, str(task_out / "model.pt"))
            continue
        log(f"[task {i + 1}/{len(keys)}] {key}")
        splits = open_splits(data, window, stride, [key], pad_start=pad_start)
        members[key] = _train_one(kind, settings, given, splits, task_out, options, calibration, log, label)
    det = PerTaskDetector(members)
    det.save(out / "model.pt")
    log(f"{len(members)} per-task models joined into {out / 'model.pt'}")
    return det


SETTINGS_FILE = "train_config.json"
"""What :func:`train_detector` was asked for, beside its outputs (``OUT/train_config.json``)."""


def save_settings(out: Path, record: Mapping[str, Any]) -> Path:
    """Write the resolved settings of a training run to ``OUT/train_config.json`` (atomically)."""
    import json

    from rcnf_gym.data.parts import write_text_atomic

    out.mkdir(parents=True, exist_ok=True)
    path = out / SETTINGS_FILE
    write_text_atomic(path, json.dumps(record, indent=1, default=list) + "\n")
    return path


def _refuse_other_settings(saved: Any, kind: str, settings: Mapping[str, Any], where: str) -> None:
    """A task trained already with other settings is not silently reused."""
    if saved.kind != kind:
        raise ConflictingOptionsError(
            f"cannot resume from {where!r}: it is a {saved.kind!r} detector, not {kind!r}"
        )
    config = getattr(saved, "config", None)
    if kind == "rcnf":
        from rcnf_gym.detectors.rcnf.config import RCNFConfig, refuse_other_config

        wanted = RCNFConfig(**{**settings, "num_points": config.num_points, "state_dim": config.state_dim})
        refuse_other_config(wanted, config, where)
    elif config is not None and is_dataclass(config):
        saved_settings = {f.name: getattr(config, f.name) for f in fields(config)}
        changed = {
            k: (v, saved_settings[k])
            for k, v in settings.items()
            if k in saved_settings and k not in DATA_FIELDS and saved_settings[k] != v
        }
        if changed:
            said = ", ".join(f"{k}={a!r} (saved: {b!r})" for k, (a, b) in changed.items())
            raise ConflictingOptionsError(
                f"cannot resume from {where!r}: it was trained with other settings; this run asks for {said}"
            )

"""The experiment file format: ``experiments/NAME.toml``, read with :mod:`tomllib` and checked on load.

A file has an ``[experiment]`` table (``name``, ``description``, ``out``: the folder of the resolved
configuration and the step records, ``uses``: other experiment files whose steps this one may
need), optional ``[defaults.STAGE]`` tables (settings shared by every step of a stage) and one
table per step, ``[STAGE.NAME]``, in the stages of :data:`STAGES`. Every key is checked: an unknown
stage or key is an :class:`~rcnf_gym.errors.UnknownNameError`, a value of the wrong type or a
required key left out a :class:`~rcnf_gym.errors.BadValueError`, each naming the file and the table.

>>> text = '''
... [experiment]
... name = "tiny"
... [train.knn]
... kind = "knn"
... data = "data/demos.h5"
... out = "runs/tiny/knn"
... '''
>>> exp = parse_experiment(text, "tiny.toml")
>>> [(s.stage, s.name, s.settings["stride"]) for s in exp.steps]
[('train', 'knn', 1)]
>>> parse_experiment(text.replace('kind = "knn"', 'kind = "knn"\\nstrid = 2'), "tiny.toml")
Traceback (most recent call last):
...
rcnf_gym.errors.UnknownNameError: tiny.toml [train.knn]: unknown name 'strid'; expected one of: ...
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rcnf_gym.detectors.training import KINDS
from rcnf_gym.errors import BadValueError, CorruptFileError, MissingFileError, UnknownNameError

STAGES = ("data", "benchmark", "train", "combine", "calibrate", "reference", "evaluate", "plots")
"""The stages, in pipeline order: a step of a later stage may read what a step of an earlier one wrote."""

REQUIRED = object()
"""The default of a key that every step must give (directly or through ``[defaults.STAGE]``)."""


@dataclass(frozen=True)
class Key:
    """One setting of a step: its type (``str``, ``int``, ``float``, ``bool``, ``list``, ``dict``),
    its default (:data:`REQUIRED`: none; ``None``: optional, left to the library), the values it
    accepts (``choices``) and what it means."""

    type: type
    default: Any = REQUIRED
    doc: str = ""
    choices: tuple = ()


_WORKERS = Key(int, 2, "worker processes")
_POINTS = {
    "point_source": Key(
        str, "geometry", "object points from the geometry or segmentation masks", ("geometry", "segmentation")
    ),
    "num_points": Key(int, 64, "points per frame"),
}
_CALIBRATION = {
    "alpha": Key(float, 0.05, "calibration level in (0, 1)"),
    "level": Key(str, "episode", "what alpha bounds", ("episode", "window")),
    "split_calibration": Key(bool, False, "mu_T from calib1, the deviations from calib2 only"),
}

SCHEMA: dict[str, dict[str, Key]] = {
    "data": {
        "out": Key(str, doc="demonstrations file (steps may append to one file)"),
        "tasks": Key(str, doc="'all', 'all+variants', 'fetch', or indices/names, comma-separated"),
        "episodes": Key(int, doc="episodes per task"),
        "split": Key(str, "all", "init-state splits: 'all' or names from train,val,calib1,calib2,test"),
        **_POINTS,
        "workers": _WORKERS,
    },
    "benchmark": {
        "out": Key(str, doc="benchmark file"),
        "tasks": Key(str, "all", "as data.tasks"),
        "episodes": Key(int, 10, "episodes per task and anomaly (and compartment)"),
        "split": Key(str, "test", "init-state split", ("test", "val")),
        "suite": Key(str, "paper", "which anomaly families", ("paper", "extended")),
        "anomalies": Key(list, None, "instead of suite: these anomalies (names or module:Class)"),
        "wrong_task": Key(bool, False, "the book task with the variant tasks' experts driving"),
        "keep_unverified": Key(bool, False, "keep anomalous episodes whose outcome check failed"),
        **_POINTS,
        "workers": _WORKERS,
    },
    "train": {
        "kind": Key(str, doc="detector kind", choices=KINDS),
        "data": Key(str, doc="demonstrations file"),
        "out": Key(str, doc="run folder (OUT/model.pt)"),
        "tasks": Key(str, "data", "'data' (every task in the file) or a --tasks value"),
        "stride": Key(int, 1, "frames between consecutive training windows"),
        "per_task": Key(bool, False, "one detector per task (OUT/tasks/TASK), joined in OUT/model.pt"),
        "lanes": Key(int, 1, "per_task: training processes, each a share of the tasks (one core each)"),
        "epochs": Key(int, None, "neural kinds: epochs (default: the kind's training config)"),
        "batch_size": Key(int, None, "neural kinds: batch size"),
        "lr": Key(float, None, "neural kinds: peak learning rate"),
        "stage2_epoch": Key(int, None, "rcnf: first BalancedHardSampler epoch (default: epochs / 2)"),
        "ablation": Key(str, "full", "rcnf: a Table 2 variant"),
        "seed": Key(int, 0, "random seed"),
        "device": Key(str, "cpu", "torch device"),
        "calibrate": Key(bool, True, "set the thresholds on calib1/calib2 after training"),
        **_CALIBRATION,
        "settings": Key(dict, {}, "the kind's config fields (hidden, flow_steps, k, ...)"),
    },
    "combine": {
        "out": Key(str, doc="run folder of the per-task detector"),
        "detectors": Key(list, None, "detectors of different tasks, joined as they are"),
        "candidates": Key(list, None, "per-task runs; each task's member from the first that has it"),
        "select_on": Key(str, None, "with candidates: a validation results.json; each task's best candidate"),
    },
    "calibrate": {
        "detector": Key(str, doc="run folder or checkpoint"),
        "data": Key(str, doc="demonstrations file (calib1, calib2)"),
        "out": Key(str, None, "where to write (default: the detector's own checkpoint)"),
        "stride": Key(int, 1, "frames between consecutive windows"),
        **_CALIBRATION,
    },
    "reference": {
        "detector": Key(str, doc="the base detector"),
        "data": Key(str, doc="demonstrations file (calib1, calib2)"),
        "out": Key(str, doc="run folder of the referenced detector"),
        "k": Key(int, 5, "neighbours averaged"),
        "reach": Key(float, 0.9, "quantile of the neighbour distances a reference reaches"),
        "stride": Key(int, 1, "frames between consecutive windows"),
        **_CALIBRATION,
    },
    "evaluate": {
        "benchmark": Key(str, doc="benchmark file"),
        "detectors": Key(list, doc="run folders or checkpoints"),
        "out": Key(str, doc="output folder (results.md, results.json, plots, scores/)"),
        "workers": _WORKERS,
        "include_unverified": Key(bool, False, "also count episodes whose anomaly's check failed"),
    },
    "plots": {
        "kind": Key(str, "per_task_auc", "which figure", ("per_task_auc",)),
        "results": Key(str, doc="an evaluation's results.json"),
        "detectors": Key(list, doc="the detectors (names in results.json) side by side"),
        "anomalies": Key(list, ["gripper_open", "slippage"], "one panel per anomaly type"),
        "out": Key(str, doc="PNG file"),
    },
}
"""Every stage's keys."""

EXPERIMENT_KEYS = {
    "name": Key(str, doc="the experiment's name"),
    "description": Key(str, "", "what it reproduces"),
    "out": Key(str, None, "folder of experiment.resolved.json and the step records (default: runs/NAME)"),
    "uses": Key(list, [], "experiment files (relative to this one) whose steps make inputs of this one"),
    "threads": Key(int, None, "torch threads a process (OMP_NUM_THREADS); default: torch's own"),
}


@dataclass(frozen=True)
class Step:
    """One step: its stage, its name, its complete settings (defaults filled in), and the file it is from."""

    stage: str
    name: str
    settings: dict[str, Any]
    experiment: str = ""

    @property
    def label(self) -> str:
        """``[stage.name]``, prefixed by the experiment where it comes from another file.

        >>> Step("train", "rcnf", {}).label, Step("train", "rcnf", {}, "shared").label
        ('train.rcnf', 'shared:train.rcnf')
        """
        own = f"{self.stage}.{self.name}"
        return f"{self.experiment}:{own}" if self.experiment else own


@dataclass
class Experiment:
    """A checked experiment file: its ``[experiment]`` settings, its steps in file order, and the
    experiments it ``uses`` (loaded and checked too)."""

    name: str
    description: str
    out: Path
    steps: list[Step]
    path: Path | None = None
    uses: list[Experiment] = field(default_factory=list)
    use_paths: list[str] = field(default_factory=list)
    threads: int | None = None

    def resolved(self) -> dict[str, Any]:
        """Every setting of every step, defaults filled in: what ``experiment.resolved.json`` holds."""
        tables: dict[str, Any] = {
            "experiment": {
                "name": self.name,
                "description": self.description,
                "out": self.out.as_posix(),
                "uses": list(self.use_paths),
                "threads": self.threads,
            }
        }
        for step in self.steps:
            tables.setdefault(step.stage, {})[step.name] = dict(step.settings)
        return tables


def _type_name(kind: type) -> str:
    return {
        str: "a string",
        int: "an integer",
        float: "a number",
        bool: "true or false",
        list: "a list",
        dict: "a table",
    }[kind]


def check_value(where: str, key: str, spec: Key, value: Any) -> Any:
    """``value`` of ``key`` checked against ``spec`` (an int is accepted as a float; a list must hold
    strings); returns it, or raises a :class:`~rcnf_gym.errors.BadValueError` naming ``where``.

    >>> check_value("x.toml [train.a]", "epochs", SCHEMA["train"]["epochs"], 3)
    3
    >>> check_value("x.toml [train.a]", "epochs", SCHEMA["train"]["epochs"], "3")
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.BadValueError: x.toml [train.a] epochs: got '3', expected an integer
    """
    what = f"{where} {key}"
    ok = isinstance(value, spec.type) and not (spec.type is not bool and isinstance(value, bool))
    if spec.type is float and isinstance(value, int) and not isinstance(value, bool):
        value, ok = float(value), True
    if not ok:
        raise BadValueError(what, value, _type_name(spec.type))
    if spec.type is list and not all(isinstance(v, str) for v in value):
        raise BadValueError(what, value, "a list of strings")
    if spec.type is int and value < 0:
        raise BadValueError(what, value, "an integer >= 0")
    if spec.choices and value not in spec.choices:
        raise BadValueError(what, value, "one of " + ", ".join(map(repr, spec.choices)))
    return value


def _check_table(
    where: str, table: Any, keys: Mapping[str, Key], base: Mapping[str, Any], fill: bool = True
) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise BadValueError(where, table, "a table of settings")
    for key in table:
        if key not in keys:
            raise UnknownNameError(where, key, keys)
    settings = {}
    for key, spec in keys.items():
        if key in table:
            settings[key] = check_value(where, key, spec, table[key])
        elif key in base:
            settings[key] = base[key]
        elif not fill:
            continue
        elif spec.default is REQUIRED:
            raise BadValueError(
                f"{where} {key}", None, f"{_type_name(spec.type)} ({spec.doc}); the key is required"
            )
        else:
            settings[key] = copy.deepcopy(spec.default)
    return settings


def _check_step(where: str, stage: str, settings: dict[str, Any]) -> None:
    """The checks of one step that need several keys together."""
    if stage == "combine":
        given = [k for k in ("detectors", "candidates") if settings[k] is not None]
        if len(given) != 1:
            raise BadValueError(f"{where} detectors/candidates", given or None, "exactly one of the two keys")
        if settings["select_on"] is not None and settings["candidates"] is None:
            raise BadValueError(
                f"{where} select_on", settings["select_on"], "select_on together with candidates"
            )
    if stage in ("evaluate", "plots") and not settings["detectors"]:
        raise BadValueError(f"{where} detectors", settings["detectors"], "at least one detector")
    if stage == "benchmark" and settings["anomalies"] is not None and settings["wrong_task"]:
        raise BadValueError(
            f"{where} anomalies", settings["anomalies"], "no anomalies with wrong_task = true"
        )
    for key in ("episodes", "stride", "workers", "num_points", "k", "epochs", "batch_size", "lanes"):
        if settings.get(key) is not None and settings[key] < 1:
            raise BadValueError(f"{where} {key}", settings[key], "an integer >= 1")
    if stage == "train" and settings["lanes"] > 1 and not settings["per_task"]:
        raise BadValueError(f"{where} lanes", settings["lanes"], "1 unless per_task = true")
    if stage == "train":
        from rcnf_gym.detectors.training import resolve_config
        from rcnf_gym.errors import UserError

        try:
            resolve_config(settings["kind"], settings["settings"], settings["ablation"])
        except UserError as err:
            raise BadValueError(
                f"{where} settings", settings["settings"], f"settings of kind {settings['kind']!r} ({err})"
            ) from err
    for key in ("alpha", "reach"):
        if settings.get(key) is not None and not 0 < settings[key] < 1:
            raise BadValueError(f"{where} {key}", settings[key], "a number in (0, 1)")


def parse_experiment(text: str, source: str | Path = "<experiment>") -> Experiment:
    """Check the TOML ``text`` of an experiment file (``source``: its path, for the messages) and
    return the :class:`Experiment`; the files it ``uses`` are named in ``use_paths``, loaded by
    :func:`load_experiment`."""
    src = str(source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise CorruptFileError(src, f"not valid TOML ({err})") from err
    known = ("experiment", "defaults", *STAGES)
    for table in data:
        if table not in known:
            raise UnknownNameError(f"{src}: stage", table, known)
    head = _check_table(f"{src} [experiment]", data.get("experiment", {}), EXPERIMENT_KEYS, {})
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        raise BadValueError(f"{src} [defaults]", defaults, "tables [defaults.STAGE]")
    for stage in defaults:
        if stage not in STAGES:
            raise UnknownNameError(f"{src} [defaults]: stage", stage, STAGES)
    steps = []
    for stage in STAGES:
        tables = data.get(stage, {})
        if not isinstance(tables, dict) or not all(isinstance(t, dict) for t in tables.values()):
            raise BadValueError(f"{src} [{stage}]", tables, f"tables [{stage}.NAME], one per step")
        given = _check_table(
            f"{src} [defaults.{stage}]", defaults.get(stage, {}), SCHEMA[stage], {}, fill=False
        )
        for name, table in tables.items():
            where = f"{src} [{stage}.{name}]"
            settings = _check_table(where, table, SCHEMA[stage], given)
            _check_step(where, stage, settings)
            steps.append(Step(stage, name, settings))
    if not steps:
        raise BadValueError(
            src, "no steps", f"at least one [STAGE.NAME] table, STAGE one of {', '.join(STAGES)}"
        )
    out = Path(head["out"]) if head["out"] is not None else Path("runs") / head["name"]
    if head["threads"] is not None and head["threads"] < 1:
        raise BadValueError(f"{src} [experiment] threads", head["threads"], "an integer >= 1")
    exp = Experiment(head["name"], head["description"], out, steps, Path(source), threads=head["threads"])
    exp.use_paths = list(head["uses"])
    return exp


def load_experiment(path: str | Path, _seen: tuple[Path, ...] = ()) -> Experiment:
    """Read and check the experiment file ``path``, and the files it ``uses`` (relative to it).

    >>> load_experiment("experiments/no-such.toml")
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.MissingFileError: experiments/no-such.toml: no such file; expected an experiment file (experiments/NAME.toml)
    """
    path = Path(path)
    if path.resolve() in _seen:
        raise BadValueError(
            f"{_seen[-1]}: uses", path.as_posix(), "experiment files that do not use each other in a cycle"
        )
    if not path.is_file():
        raise MissingFileError(path.as_posix(), "an experiment file (experiments/NAME.toml)")
    exp = parse_experiment(path.read_text(), path)
    seen = (*_seen, path.resolve())
    exp.uses = [load_experiment(path.parent / u, seen) for u in exp.use_paths]
    return exp

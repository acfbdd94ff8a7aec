"""The plan of an experiment: its steps (and the steps of the experiments it ``uses`` that make its
inputs) in an order where every step comes after the steps that make what it reads, each with what
it reads and writes and whether it is done.

What a step reads and writes comes from its settings (:func:`step_io`); a step depends on every
other step that writes a path it reads (a run folder makes everything under it). A path that a step
reads, that no step makes and that is not on disk either, is refused on load.

>>> from rcnf_gym.experiments.schema import parse_experiment
>>> exp = parse_experiment('''
... [experiment]
... name = "tiny"
... [train.knn]
... kind = "knn"
... data = "demos.h5"
... out = "runs/tiny/knn"
... [evaluate.test]
... benchmark = "bench.h5"
... detectors = ["runs/tiny/knn"]
... out = "runs/tiny/eval"
... ''', "tiny.toml")
>>> step_io(exp.steps[1])
(['bench.h5', 'runs/tiny/knn/model.pt'], ['runs/tiny/eval'])
>>> build_plan(exp, check_inputs=False).order
['train.knn', 'evaluate.test']
>>> build_plan(exp)
Traceback (most recent call last):
...
rcnf_gym.errors.MissingFileError: demos.h5: no such file; expected a file that a step of tiny.toml makes ([train.knn] reads it; no step writes it)
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from rcnf_gym.errors import BadValueError, MissingFileError
from rcnf_gym.experiments.schema import STAGES, Experiment, Step


def _ckpt(path: str) -> str:
    """A run folder means its ``model.pt``; a ``.pt`` file is taken as it is."""
    return path if path.endswith(".pt") else f"{path.rstrip('/')}/model.pt"


def _norm(path: str) -> str:
    return PurePosixPath(path).as_posix()


def step_io(step: Step) -> tuple[list[str], list[str]]:
    """The paths ``step`` reads and the paths it writes (a run folder: all under it)."""
    s, stage = step.settings, step.stage
    if stage in ("data", "benchmark"):
        reads, writes = [], [s["out"]]
    elif stage == "train":
        reads, writes = [s["data"]], [s["out"]]
    elif stage == "combine":
        reads = [_ckpt(d) for d in (s["detectors"] or s["candidates"])]
        reads += [s["select_on"]] if s["select_on"] else []
        writes = [s["out"]]
    elif stage == "calibrate":
        reads, writes = [_ckpt(s["detector"]), s["data"]], [_ckpt(s["out"] or s["detector"])]
    elif stage == "reference":
        reads, writes = [_ckpt(s["detector"]), s["data"]], [s["out"]]
    elif stage == "evaluate":
        reads, writes = [s["benchmark"], *(_ckpt(d) for d in s["detectors"])], [s["out"]]
    else:  # plots
        reads, writes = [s["results"]], [s["out"]]
    return [_norm(p) for p in reads], [_norm(p) for p in writes]


def products(step: Step) -> list[Path]:
    """The files whose presence says the step has run (checked with its record)."""
    s = step.settings
    if step.stage in ("data", "benchmark", "plots"):
        return [Path(s["out"])]
    if step.stage == "calibrate":
        return [Path(_ckpt(s["out"] or s["detector"]))]
    if step.stage == "evaluate":
        return [Path(s["out"]) / "results.json", Path(s["out"]) / "results.md"]
    return [Path(_ckpt(s["out"]))]


def input_files(step: Step) -> list[Path]:
    """The files a step reads (their size and time go into its record: a changed input reruns it)."""
    return [Path(p) for p in step_io(step)[0]]


def _makes(written: str, read: str) -> bool:
    return read == written or read.startswith(written.rstrip("/") + "/")


def settings_hash(step: Step) -> str:
    """A digest of the step's resolved settings (its record keeps it: changed settings rerun it).

    >>> settings_hash(Step("train", "a", {"x": 1})) == settings_hash(Step("train", "b", {"x": 1}))
    True
    """
    text = json.dumps({"stage": step.stage, "settings": step.settings}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class PlannedStep:
    """A step in the plan: the step, the experiment it belongs to, the labels of the steps it
    needs, and where its record goes."""

    step: Step
    experiment: Experiment
    needs: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        return self.step.label

    @property
    def record(self) -> Path:
        """``EXPERIMENT_OUT/steps/STAGE.NAME.json``: the settings and files of its last run."""
        return self.experiment.out / "steps" / f"{self.step.stage}.{self.step.name}.json"


@dataclass
class Plan:
    """The steps of an experiment in running order (:attr:`order`, by label)."""

    experiment: Experiment
    steps: list[PlannedStep]

    @property
    def order(self) -> list[str]:
        return [p.label for p in self.steps]

    def get(self, label: str) -> PlannedStep:
        """The planned step of ``label`` (``stage.name``, or ``experiment:stage.name``)."""
        for p in self.steps:
            if p.label == label:
                return p
        from rcnf_gym.errors import UnknownNameError

        raise UnknownNameError("step", label, self.order)


def _all_steps(exp: Experiment, seen: dict[Path, Experiment] | None = None) -> list[tuple[Step, Experiment]]:
    """The experiment's own steps, then the steps of the files it uses (each file once)."""
    seen = {} if seen is None else seen
    out = [(s, exp) for s in exp.steps]
    for used in exp.uses:
        key = (used.path or Path(used.name)).resolve()
        if key in seen:
            continue
        seen[key] = used
        for step, owner in _all_steps(used, seen):
            qualified = Step(step.stage, step.name, step.settings, step.experiment or owner.name)
            out.append((qualified, owner))
    return out


def build_plan(exp: Experiment, check_inputs: bool = True) -> Plan:
    """Order the steps of ``exp`` and, of the experiments it uses, those that make what its steps
    read (transitively); refuse a read path that no step makes (unless it is on disk, with
    ``check_inputs``) and steps that need each other in a cycle."""
    candidates = _all_steps(exp)
    io = {s.label: step_io(s) for s, _ in candidates}
    rank = {s.label: (STAGES.index(s.stage), i) for i, (s, _) in enumerate(candidates)}
    by_label = {s.label: (s, owner) for s, owner in candidates}
    if len(by_label) != len(candidates):
        raise BadValueError(str(exp.path), "two steps of one label", "distinct step names per stage")

    def producers(label: str) -> list[str]:
        reads, writes = io[label]
        found = []
        for path in reads:
            makers = [
                other
                for other in by_label
                if other != label
                and any(_makes(w, path) for w in io[other][1])
                # a step that rewrites what it reads (calibrate in place) needs only the earlier writers
                and not (any(_makes(w, path) for w in writes) and rank[other] > rank[label])
            ]
            if not makers and check_inputs and not Path(path).exists():
                step, owner = by_label[label]
                raise MissingFileError(
                    path,
                    f"a file that a step of {owner.path or owner.name} makes ([{step.stage}.{step.name}] reads it; "
                    "no step writes it)",
                )
            found += makers
        return list(dict.fromkeys(found))

    wanted = [s.label for s in exp.steps]
    needs: dict[str, list[str]] = {}
    todo = list(wanted)
    while todo:
        label = todo.pop(0)
        if label in needs:
            continue
        needs[label] = producers(label)
        todo += needs[label]
    order: list[str] = []
    state: dict[str, int] = {}

    def visit(label: str, chain: tuple[str, ...]) -> None:
        if state.get(label) == 2:
            return
        if state.get(label) == 1:
            loop = " -> ".join((*chain[chain.index(label) :], label))
            raise BadValueError(str(exp.path), loop, "steps that do not need each other in a cycle")
        state[label] = 1
        for dep in sorted(needs[label], key=rank.__getitem__):
            visit(dep, (*chain, label))
        state[label] = 2
        order.append(label)

    for label in sorted(needs, key=lambda x: (x not in wanted, rank[x])):
        visit(label, ())
    steps = [PlannedStep(by_label[lab][0], by_label[lab][1], needs[lab]) for lab in order]
    return Plan(exp, steps)


def fingerprint(path: Path) -> list[int] | None:
    """``[size, mtime_ns]`` of a file (``None`` if it is not there): what a record compares."""
    try:
        st = path.stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns]


def read_record(planned: PlannedStep) -> dict[str, Any] | None:
    """The step's record of its last finished run, or ``None``."""
    try:
        return json.loads(planned.record.read_text())
    except (OSError, ValueError):
        return None


def write_record(planned: PlannedStep) -> Path:
    """Record that the step finished with its settings, reading and writing these files."""
    step = planned.step
    record = {
        "step": planned.label,
        "settings": step.settings,
        "hash": settings_hash(step),
        "inputs": {p.as_posix(): fingerprint(p) for p in input_files(step)},
        "outputs": {p.as_posix(): fingerprint(p) for p in products(step)},
    }
    planned.record.parent.mkdir(parents=True, exist_ok=True)
    tmp = planned.record.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1, default=str))
    tmp.replace(planned.record)
    return planned.record


def _data_done(step: Step) -> bool:
    """Whether every episode job of a data or benchmark step is in its file (or failed for good)."""
    from rcnf_gym.data.parts import done_jobs, parts_dir_for

    out = Path(step.settings["out"])
    if not out.is_file():
        return False
    parts = parts_dir_for(out)
    if parts.is_dir() and any(p.suffix == ".h5" for p in parts.iterdir()):
        return False  # finished episodes not merged yet
    finished, _ = done_jobs(out)
    return all(job.name in finished for job in episode_jobs(step))


def episode_jobs(step: Step) -> list[Any]:
    """The episode jobs of a data or benchmark step (what ``collect`` rolls out)."""
    from rcnf_gym.data.jobs import SPLITS, demo_jobs, parse_tasks

    s = step.settings
    if step.stage == "data":
        names = (
            list(SPLITS)
            if s["split"].strip() == "all"
            else [x.strip() for x in s["split"].split(",") if x.strip()]
        )
        bad = [x for x in names if x not in SPLITS]
        if bad or not names:
            raise BadValueError(
                f"[data.{step.name}] split", s["split"], f"'all' or names from {', '.join(SPLITS)}"
            )
        return demo_jobs(parse_tasks(s["tasks"]), s["episodes"], names)
    if s["wrong_task"]:
        from rcnf_gym.data.wrong_task import wrong_task_jobs

        return wrong_task_jobs(s["episodes"], split=s["split"])
    from rcnf_gym.data.benchmark import benchmark_jobs

    return benchmark_jobs(
        parse_tasks(s["tasks"]), s["episodes"], split=s["split"], suite=s["suite"], anomalies=s["anomalies"]
    )


def _untrained_members(step: Step) -> list[str]:
    """The tasks of a per-task train step without a member ``OUT/tasks/TASK/model.pt``."""
    from rcnf_gym.experiments.runner import train_tasks

    try:
        tasks = train_tasks(step)
    except (OSError, ValueError, KeyError):
        return []  # the data cannot be read: leave the step to the run (that reports it)
    out = Path(step.settings["out"])
    return [t for t in tasks if not (out / "tasks" / t / "model.pt").is_file()]


def status(planned: PlannedStep) -> tuple[bool, str]:
    """``(done, why)``: whether the step can be skipped, and a few words saying why (or why not).

    Data and benchmark steps are done when every episode job is in the file; a training step when
    its ``model.pt`` is there (made with the same settings, if this runner made it: other settings
    are refused by :func:`~rcnf_gym.experiments.runner.run_experiment`); every other step when its
    record says it ran with the same settings on the same input files and its outputs are unchanged.
    """
    step = planned.step
    if step.stage in ("data", "benchmark"):
        try:
            done = _data_done(step)
        except OSError as err:  # e.g. another process is writing the file
            return False, f"to run: {step.settings['out']} cannot be read now ({err})"
        if done:
            return True, f"done: every episode is in {step.settings['out']}"
        return False, f"to run: collect into {step.settings['out']} (keeps the episodes done)"
    record = read_record(planned)
    missing = [p.as_posix() for p in products(step) if not p.is_file()]
    if step.stage == "train":
        if missing:
            return False, "to run" + (
                " (resumes from what is there)" if Path(step.settings["out"]).exists() else ""
            )
        if record is not None and record.get("hash") != settings_hash(step):
            return False, f"stale: {step.settings['out']} was trained with other settings"
        if record is None and step.settings["per_task"]:  # a lane's share, or every task?
            untrained = _untrained_members(step)
            if untrained:
                return (
                    False,
                    f"to run: {len(untrained)} tasks are not trained yet (resumes from what is there)",
                )
        return True, "done" if record else f"done: {products(step)[0].as_posix()} exists"
    if missing:
        return False, "to run"
    if record is None:
        return False, "to run (its outputs exist but were not made by this step)"
    if record.get("hash") != settings_hash(step):
        return False, "to run again: its settings changed"
    now_in = {p.as_posix(): fingerprint(p) for p in input_files(step)}
    if record.get("inputs") != now_in:
        return False, "to run again: an input changed"
    now_out = {p.as_posix(): fingerprint(p) for p in products(step)}
    if record.get("outputs") != now_out:
        return False, "to run again: an output changed since it ran"
    return True, "done"

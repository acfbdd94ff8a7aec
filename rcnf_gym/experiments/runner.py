"""Running an experiment file: each step by the library function that does its work, skipping what is done.

| stage | library call |
| --- | --- |
| data | :func:`rcnf_gym.data.collect.collect` of :func:`~rcnf_gym.data.jobs.demo_jobs` |
| benchmark | :func:`~rcnf_gym.data.collect.collect` of :func:`~rcnf_gym.data.benchmark.benchmark_jobs` (or :func:`~rcnf_gym.data.wrong_task.wrong_task_jobs`) |
| train | :func:`rcnf_gym.detectors.training.train_detector` (calibrates at the end) |
| combine | :func:`rcnf_gym.experiments.selection.combine_members`, or a :class:`~rcnf_gym.detectors.per_task.PerTaskDetector` of the detectors as they are |
| calibrate | :meth:`rcnf_gym.detectors.training.CalibrationOptions.apply` |
| reference | :class:`rcnf_gym.detectors.state_reference.StateReferencedDetector`, calibrated |
| evaluate | :func:`rcnf_gym.eval.evaluate.evaluate` |
| plots | :func:`rcnf_gym.eval.report.plot_per_task_auc` |

Collection and training resume from what an interrupted run left; every finished step writes a
record (``EXPERIMENT_OUT/steps/STAGE.NAME.json``) so that a rerun skips it while its settings and
inputs are the same (:func:`~rcnf_gym.experiments.plan.status`). The resolved configuration, every
setting with its default filled in, goes to ``EXPERIMENT_OUT/experiment.resolved.json``.

>>> from rcnf_gym.experiments.schema import parse_experiment
>>> exp = parse_experiment('''
... [experiment]
... name = "tiny"
... out = "runs/tiny-doctest"
... [data.demos]
... out = "runs/tiny-doctest/demos.h5"
... tasks = "5"
... episodes = 2
... ''', "tiny.toml")
>>> print(describe(exp.steps[0]))
collect 2 episodes a task of tasks 5 (splits all) -> runs/tiny-doctest/demos.h5
>>> run_experiment(exp, dry_run=True)  # doctest: +NORMALIZE_WHITESPACE
experiment tiny (tiny.toml): 1 step
  [1/1] data.demos  to run: collect into runs/tiny-doctest/demos.h5 (keeps the episodes done)
        collect 2 episodes a task of tasks 5 (splits all) -> runs/tiny-doctest/demos.h5
dry run: nothing was run
[]
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rcnf_gym.errors import ConflictingOptionsError, UnknownNameError
from rcnf_gym.experiments.plan import (
    Plan,
    PlannedStep,
    build_plan,
    episode_jobs,
    status,
    write_record,
)
from rcnf_gym.experiments.schema import STAGES, Experiment, Step, load_experiment


def describe(step: Step) -> str:
    """One line saying what the step runs."""
    s = step.settings
    if step.stage == "data":
        return f"collect {s['episodes']} episodes a task of tasks {s['tasks']} (splits {s['split']}) -> {s['out']}"
    if step.stage == "benchmark":
        what = (
            "wrong-task rollouts"
            if s["wrong_task"]
            else f"suite {','.join(s['anomalies']) if s['anomalies'] else s['suite']}"
        )
        return f"build-benchmark {what}, {s['episodes']} episodes, tasks {s['tasks']}, split {s['split']} -> {s['out']}"
    if step.stage == "train":
        sizes = ", ".join(f"{k} {s[k]}" for k in ("epochs", "stride") if s[k] is not None)
        extra = "".join(f", {k}={v}" for k, v in sorted(s["settings"].items()))
        per = (" per task" + (f" in {s['lanes']} lanes" if s["lanes"] > 1 else "")) if s["per_task"] else ""
        abl = f" ({s['ablation']})" if s["ablation"] != "full" else ""
        return f"train_detector {s['kind']}{abl}{per} on {s['data']} (tasks {s['tasks']}, {sizes}{extra}) -> {s['out']}"
    if step.stage == "combine":
        if s["detectors"]:
            return f"combine {len(s['detectors'])} detectors -> {s['out']}"
        how = f"best on {s['select_on']}" if s["select_on"] else "first that has it"
        return f"combine per task from {', '.join(s['candidates'])} ({how}) -> {s['out']}"
    if step.stage == "calibrate":
        return f"calibrate {s['detector']} on {s['data']} (alpha {s['alpha']}, per {s['level']}) -> {s['out'] or s['detector']}"
    if step.stage == "reference":
        return f"reference {s['detector']} on {s['data']} (k {s['k']}, reach {s['reach']}) -> {s['out']}"
    if step.stage == "evaluate":
        n = len(s["detectors"])
        return f"evaluate {n} detector{'s' * (n != 1)} on {s['benchmark']} -> {s['out']}/results.md"
    return f"plot {s['kind']} of {', '.join(s['detectors'])} from {s['results']} -> {s['out']}"


def _calibration(s: dict[str, Any]) -> Any:
    from rcnf_gym.detectors.training import CalibrationOptions

    return CalibrationOptions(alpha=s["alpha"], level=s["level"], split_calibration=s["split_calibration"])


def _task_names(spec: str) -> list[str] | None:
    if spec == "data":
        return None
    from rcnf_gym.data.jobs import parse_tasks
    from rcnf_gym.envs.tasks import INDEXED_TASKS

    return [INDEXED_TASKS[i].name for i in parse_tasks(spec)]


def _collect(step: Step, progress: bool, log: Callable[[str], None]) -> None:
    from rcnf_gym.data.collect import collect
    from rcnf_gym.data.episodes import DEMONSTRATIONS, check_append_compatible

    s = step.settings
    env_kwargs = {"point_source": s["point_source"], "num_points": s["num_points"]}
    attrs: dict[str, Any] = {}
    kind = DEMONSTRATIONS
    if step.stage == "benchmark":
        from rcnf_gym.data.benchmark import LIBERO_ANOMALY_10
        from rcnf_gym.data.wrong_task import WRONG_TASK_BENCHMARK

        kind = WRONG_TASK_BENCHMARK if s["wrong_task"] else LIBERO_ANOMALY_10
        suite = ",".join(s["anomalies"]) if s["anomalies"] else ("paper" if s["wrong_task"] else s["suite"])
        attrs = {"benchmark": kind, "benchmark_split": s["split"], "benchmark_suite": suite}
    check_append_compatible(
        s["out"],
        kind=kind,
        split=attrs.get("benchmark_split"),
        suite=attrs.get("benchmark_suite"),
        num_points=s["num_points"],
        point_source=s["point_source"],
    )
    Path(s["out"]).parent.mkdir(parents=True, exist_ok=True)
    extra = {"keep_unverified": s["keep_unverified"]} if step.stage == "benchmark" else {}
    report = collect(
        episode_jobs(step),
        s["out"],
        workers=s["workers"],
        env_kwargs=env_kwargs,
        progress=progress,
        file_attrs=attrs,
        **extra,
    )
    log(
        f"{report['kept']} episodes in {s['out']} ({report['ran']} run now, {len(report['failures'])} failed of {report['jobs']})"
    )


def train_tasks(step: Step) -> list[str]:
    """The task names a train step trains: its ``tasks``, or (``"data"``) every task with training
    episodes in its data file."""
    names = _task_names(step.settings["tasks"])
    if names is not None:
        return names
    from rcnf_gym.data.episodes import episode_index

    index = episode_index(step.settings["data"])
    return list(dict.fromkeys(a["task_name"] for a in index.values() if a.get("split") == "train"))


def _lane(kwargs: dict[str, Any], tasks: list[str], log_path: str) -> None:
    """One training lane (a spawned process): each of ``tasks`` trained on its own into
    ``OUT/tasks/TASK``, as ``train_detector(per_task=True)`` trains its members (a member that is
    there already is kept)."""
    from dataclasses import replace

    from rcnf_gym.detectors.training import train_detector

    out = Path(kwargs["out"])
    options = kwargs["options"]
    with open(log_path, "a") as f:

        def log(line: str) -> None:
            print(line, file=f, flush=True)

        for task in tasks:
            member = out / "tasks" / task
            if (member / "model.pt").is_file():
                log(f"{task}: trained already ({member / 'model.pt'})")
                continue
            log(f"{task}")
            one = {**kwargs, "out": member, "tasks": [task], "per_task": False}
            one["options"] = replace(options, resume=kwargs["kind"] == "rcnf")
            train_detector(**one, log=log)


def _train_lanes(kwargs: dict[str, Any], tasks: list[str], lanes: int, log: Callable[[str], None]) -> None:
    """Train the tasks of a per-task step in ``lanes`` processes at once (one core each); the join
    into ``OUT/model.pt`` comes after, in this process."""
    import multiprocessing

    out = Path(kwargs["out"])
    out.mkdir(parents=True, exist_ok=True)
    shares = [tasks[i::lanes] for i in range(lanes) if tasks[i::lanes]]
    ctx = multiprocessing.get_context("spawn")
    procs = []
    for i, share in enumerate(shares, 1):
        log_path = out / f"lane{i}.log"
        log(f"lane {i}: {len(share)} tasks, log in {log_path}")
        proc = ctx.Process(target=_lane, args=(kwargs, share, str(log_path)))
        proc.start()
        procs.append((proc, log_path))
    try:
        for proc, _ in procs:
            proc.join()
    finally:
        for proc, _ in procs:
            if proc.is_alive():
                proc.terminate()
    failed = [str(p) for proc, p in procs if proc.exitcode != 0]
    if failed:
        raise RuntimeError(f"training lanes failed; see {', '.join(failed)}")


def _train(step: Step, progress: bool, log: Callable[[str], None]) -> None:
    from dataclasses import replace

    from rcnf_gym.detectors.training import TrainOptions, train_detector

    s = step.settings
    options = TrainOptions(
        epochs=s["epochs"],
        batch_size=s["batch_size"],
        lr=s["lr"],
        stage2_epoch=s["stage2_epoch"],
        seed=s["seed"],
        device=s["device"],
        resume=s["kind"] == "rcnf" or s["per_task"],
        progress=progress,
    )
    config = dict(s["settings"])
    if "down_dims" in config:
        config["down_dims"] = tuple(config["down_dims"])
    kwargs = dict(
        kind=s["kind"],
        data=s["data"],
        out=s["out"],
        config=config,
        ablation=s["ablation"],
        tasks=_task_names(s["tasks"]),
        stride=s["stride"],
        per_task=s["per_task"],
        options=options,
        calibration=_calibration(s) if s["calibrate"] else None,
    )
    if s["per_task"] and s["lanes"] > 1:
        lane_options = replace(options, progress=False)
        _train_lanes({**kwargs, "options": lane_options}, train_tasks(step), s["lanes"], log)
        kwargs["tasks"] = train_tasks(step)  # every member is trained: this joins them
    train_detector(**kwargs, log=log)


def _combine(step: Step, log: Callable[[str], None]) -> None:
    from rcnf_gym.experiments.selection import combine_members

    s = step.settings
    if s["candidates"]:
        combine_members(s["candidates"], s["out"], select_on=s["select_on"], log=log)
        return
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.per_task import PerTaskDetector
    from rcnf_gym.eval.evaluate import checkpoint_path, detector_names

    names = detector_names(s["detectors"])
    det = PerTaskDetector({n: load(checkpoint_path(d)) for n, d in zip(names, s["detectors"], strict=True)})
    log(f"{len(det.tasks)} tasks from {len(names)} detectors -> {det.save(checkpoint_path(s['out']))}")


def _calibrate(step: Step, log: Callable[[str], None]) -> None:
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.training import calibration_splits_or_error, open_splits, thresholds_report
    from rcnf_gym.eval.evaluate import checkpoint_path
    from rcnf_gym.monitoring import detector_window

    s = step.settings
    det = load(checkpoint_path(s["detector"]))
    if step.stage == "reference":
        from rcnf_gym.detectors.state_reference import StateReferencedDetector, check_neighbours

        det = StateReferencedDetector(det, k=s["k"], reach=s["reach"])
        tasks = getattr(det.base, "tasks", None)
        splits = open_splits(s["data"], det.window, s["stride"], tasks, pad_start=True)
        check_neighbours([s["k"]], splits, s["split_calibration"], s["data"])
    else:
        splits = open_splits(
            s["data"],
            detector_window(det),
            s["stride"],
            getattr(det, "tasks", None),
            pad_start=getattr(det, "pad_start", False),
        )
    calibration_splits_or_error(splits, s["data"], step.stage)
    _calibration(s).apply(det, splits)
    out = checkpoint_path(s["out"] or s["detector"])
    log(thresholds_report(det))
    log(f"wrote {det.save(out)}")


def _evaluate(step: Step, progress: bool, log: Callable[[str], None]) -> None:
    from rcnf_gym.eval.backends import make_backend
    from rcnf_gym.eval.evaluate import evaluate

    s = step.settings
    with make_backend("local", workers=s["workers"]) as backend:
        evaluate(
            s["benchmark"],
            s["detectors"],
            s["out"],
            progress=progress,
            backend=backend,
            unverified=s["include_unverified"],
        )
    log((Path(s["out"]) / "results.md").read_text())


def _plots(step: Step, log: Callable[[str], None]) -> None:
    from rcnf_gym.eval.report import plot_per_task_auc

    s = step.settings
    results = json.loads(Path(s["results"]).read_text())
    log(f"wrote {plot_per_task_auc(results, s['detectors'], s['out'], anomalies=s['anomalies'])}")


def execute(step: Step, progress: bool = True, log: Callable[[str], None] = print) -> None:
    """Run one step by its library function (whatever its record says)."""
    if step.stage in ("data", "benchmark"):
        _collect(step, progress, log)
    elif step.stage == "train":
        _train(step, progress, log)
    elif step.stage == "combine":
        _combine(step, log)
    elif step.stage in ("calibrate", "reference"):
        _calibrate(step, log)
    elif step.stage == "evaluate":
        _evaluate(step, progress, log)
    else:
        _plots(step, log)


def _selected(plan: Plan, stage: str | None, step: str | None) -> list[PlannedStep]:
    if stage is not None and stage not in STAGES:
        raise UnknownNameError("--stage", stage, STAGES)
    chosen = plan.steps
    if stage is not None:
        chosen = [p for p in chosen if p.step.stage == stage]
    if step is not None:
        chosen = [plan.get(step)] if stage is None else [p for p in chosen if p.label == step]
    return chosen


def write_resolved(exp: Experiment) -> Path:
    """``EXPERIMENT_OUT/experiment.resolved.json``: every setting of every step, defaults filled in."""
    from rcnf_gym.detectors.training import resolve_config

    tables = exp.resolved()
    for s in tables.get("train", {}).values():  # the detector's settings, its defaults filled in
        s["settings"] = resolve_config(s["kind"], s["settings"], s["ablation"])
    out = exp.out / "experiment.resolved.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"file": str(exp.path), **tables}, indent=1, default=list) + "\n")
    return out


def run_experiment(
    experiment: Experiment | str | Path,
    stage: str | None = None,
    step: str | None = None,
    dry_run: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> list[str]:
    """Run the steps of ``experiment`` (a file or a loaded :class:`Experiment`) that are not done,
    in plan order; ``stage`` / ``step``: only the steps of that stage / that one step (what they
    need must be done already). ``dry_run``: print the plan, run nothing. Returns the labels of the
    steps run, and prints where the tables are.
    """
    exp = experiment if isinstance(experiment, Experiment) else load_experiment(experiment)
    plan = build_plan(exp)
    chosen = _selected(plan, stage, step)
    picked = {p.label for p in chosen}
    n = len(plan.steps)
    log(f"experiment {exp.name} ({exp.path}): {n} step{'s' * (n != 1)}")
    pending: set[str] = set()
    states: dict[str, tuple[bool, str]] = {}
    for i, planned in enumerate(plan.steps, 1):
        done, why = status(planned)
        waits = [d for d in planned.needs if d in pending]
        if done and waits and planned.step.stage not in ("data", "benchmark", "train"):
            done, why = False, f"to run after {', '.join(waits)}"
        states[planned.label] = (done, why)
        if not done:
            pending.add(planned.label)
        mark = "" if planned.label in picked else "  (not selected)"
        log(f"  [{i}/{n}] {planned.label}  {why}{mark}")
        log(f"        {describe(planned.step)}")
    problems = []
    stale = [lab for lab in plan.order if lab in picked and states[lab][1].startswith("stale")]
    if stale:
        outs = ", ".join(plan.get(lab).step.settings["out"] for lab in stale)
        problems.append(
            f"{', '.join(stale)}: the run folder was trained with other settings than the file asks for; "
            f"delete {outs} or give the step another out"
        )
    for planned in chosen:
        blocked = [d for d in planned.needs if d in pending and d not in picked]
        if blocked:
            problems.append(
                f"{planned.label} needs {', '.join(blocked)}, which {'is' if len(blocked) == 1 else 'are'} "
                "not done; run without --stage/--step first (or select those too)"
            )
    if dry_run:
        for problem in problems:
            log(f"a run would stop here: {problem}")
        log("dry run: nothing was run")
        return []
    if problems:  # before any work
        raise ConflictingOptionsError(problems[0])
    for owner in {id(p.experiment): p.experiment for p in plan.steps}.values():
        write_resolved(owner)  # each experiment's settings beside its records
    if exp.threads:  # this process and the workers it starts
        os.environ["OMP_NUM_THREADS"] = str(exp.threads)
        import torch

        torch.set_num_threads(exp.threads)
    ran = []
    for planned in chosen:
        if planned.label not in pending:
            continue
        done, _ = status(planned)  # a step before it may have made it current
        if done and (
            planned.step.stage in ("data", "benchmark", "train") or not set(planned.needs) & set(ran)
        ):
            continue
        log(f"== {planned.label}: {describe(planned.step)}")
        t0 = time.perf_counter()
        execute(planned.step, progress=progress, log=log)
        write_record(planned)
        ran.append(planned.label)
        log(f"== {planned.label} done in {time.perf_counter() - t0:.0f} s")
    tables = [
        p.step.settings["out"] for p in plan.steps if p.step.stage == "evaluate" and not p.step.experiment
    ]
    for out in tables:
        log(f"tables: {Path(out) / 'results.md'}")
    log(f"resolved configuration: {exp.out / 'experiment.resolved.json'}")
    return ran

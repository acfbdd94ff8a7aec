"""Task success with and without recovery, where recovery can help: the object knocked out of the hand,
pushed out of it, a stalled controller, an object moved before the grasp, a fixture that moves back.

    python benchmarks/recovery.py [--detector runs/demo/rcnf] [--threshold calibrated -1.5] [--episodes 10]
    python benchmarks/recovery.py --tasks fetch --detector runs/fetch/rcnf --horizon 200
    python benchmarks/recovery.py --policy runs/policy --detector runs/rcnf --tasks 0,5,9 --episodes 10
    python benchmarks/recovery.py --scenario push:0,5,6 freeze:0,5,6 relocate:0,5,6 fixture_change:2,3,9 \\
        --episodes 5 --train-baseline mahalanobis

Any task of either family (``--tasks``: indices, names or ``fetch``; the default is the book task).
``--policy RUN`` puts a trained imitation policy (``rcnf-gym train-policy``) in the expert's place:
its episodes may fail on their own, so its ``normal`` rows are its own success rate; after a homing
it acts afresh from the scene (``LearnedPolicy.restart``); results go to ``policy_<stem>.*``.

``--scenario`` (default ``knock``) takes one or more scenarios, each ``name`` (on ``--tasks``) or
``name:tasks``; a task its family does not apply to is skipped with a note (the table is in
``benchmarks/recovery_scenarios.py``):

- ``knock``: a transient :class:`~rcnf_gym.anomalies.Slippage`: as soon as the expert has lifted the
  object 3 cm (plus a delay of 0-4 steps) the finger friction drops to zero for ``--duration`` steps;
  the object slips out and falls back onto the table (the book: 3-6 cm, and it stays upright); then
  the friction is back, so a re-grasp holds;
- ``push`` and ``freeze`` (their families' defaults), handled by rollback like the knock;
- ``relocate`` and ``fixture_change`` (their families' defaults), handled by an expert replan.

Each held-out episode (LIBERO ``test`` init states 40-49, seeds from a block of the benchmark range)
is rolled out under ``monitor only`` (nobody acts on the alarm; the expert carries on blindly, as an
imitation policy does) and the scenario's handler: ``+ state rollback`` (knock, push, freeze:
StateRollbackWrapper homes the arm, gripper open, then ``expert.restart(obs, info)``), ``+ expert
replan`` (relocate, fixture_change: ReplanWrapper's callback returns ``"continue"`` and the loop calls
``expert.restart(obs, info)`` once per alarm, ``--replan-cooldown`` steps apart, ``--max-replans`` at
most) or ``+ replan (ends the episode)`` (knock: ReplanWrapper's default, never a success by itself;
it says how often and how early);
and the same handlers on ``normal`` episodes (no anomaly), where false alarms must not cost success.
Success is the env's own predicate (LIBERO's, Fetch's) at the end of the episode (the expert done
and 10 idle steps, or ``--horizon`` steps: by default the task's own episode length, 520 on LIBERO
and 100 on Fetch, where a re-grasp needs more). Extra steps are counted against the normal,
monitor-only episode of the same init state and seed. The monitor-only outcome does not depend on
the threshold, so it is rolled once and its alarms are counted at every threshold.

``--detector`` takes any Detector checkpoint (a run directory or a ``.pt`` file). Without it,
``--train-baseline mahalanobis`` (or ``knn``, ``context``) collects 16 expert demonstrations per task (8 train,
2 val, 3 + 3 calibration init states) into ``--workdir`` and fits and calibrates that baseline per
task there (seconds; the demonstrations take about 5 s each on one core). Otherwise the detector of
``rcnf-gym demo`` (``runs/demo/rcnf``, the book task only) is used if it exists, or a small RC-NF is
trained into ``--workdir`` (``/tmp`` by default) from 16 book demonstrations, 8 epochs, exactly as
the demo does (about 15 minutes on 2 cores). The output says which. Writes
``benchmarks/results/recovery.{json,md}`` for the default knock on the book
(``recovery_fetch.*`` for ``--tasks fetch``, ``recovery_tasks_<tasks>.*`` for other tasks; other
scenarios ``recovery_<scenario>.*``, several ``recovery_families.*``; ``--stem`` names it).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from recovery_scenarios import (  # benchmarks/recovery_scenarios.py, beside this script
    HANDLERS,
    MONITOR,
    NORMAL,
    SCENARIOS,
    Scenario,
    conditions_of,
    parse_scenarios,
    task_plan,
    wrap,
)

OUT = Path(__file__).parent / "results"
DEMO_DETECTOR = Path(__file__).resolve().parent.parent / "runs" / "demo" / "rcnf" / "model.pt"
IDLE_STEPS = 10  # as in collection: steps after the expert is done, before success is read
SEED_BLOCK = 9_000  # benchmark seeds of this benchmark: SEED_BASE["benchmark"] + task * 10_000 + 9_000 + k
BASELINE_DEMOS = {"train": 8, "val": 2, "calib1": 3, "calib2": 3}  # per task, as `rcnf-gym demo` does


# ----------------------------------------------------------------------------- the detector
def find_detector(args: argparse.Namespace, tasks: list[int]) -> tuple[Path, str]:
    """The checkpoint to use and a sentence saying where it came from (trained here if need be)."""
    from rcnf_gym.eval.evaluate import checkpoint_path

    if args.detector is not None:
        ckpt = checkpoint_path(args.detector)
        if not ckpt.is_file():
            raise FileNotFoundError(
                f"--detector {args.detector!r}: no checkpoint at {ckpt}; expected a .pt file or run dir"
            )
        return ckpt, f"{ckpt} (given with --detector)"
    if args.train_baseline is not None:
        return train_baseline(args.train_baseline, tasks, args.workdir)
    if DEMO_DETECTOR.is_file():
        return (
            DEMO_DETECTOR,
            "runs/demo/rcnf/model.pt (made by `rcnf-gym demo`: 16 book demonstrations, 8 epochs)",
        )
    return train_demo_rcnf(args.workdir, args.train_epochs)


def train_demo_rcnf(workdir: Path, epochs: int) -> tuple[Path, str]:
    """A small RC-NF on 16 book demonstrations, as ``rcnf-gym demo`` makes it."""
    from rcnf_gym.data.collect import collect
    from rcnf_gym.demo import demo_jobs
    from rcnf_gym.detectors.training import TrainOptions, train_detector

    workdir.mkdir(parents=True, exist_ok=True)
    ckpt = workdir / "rcnf" / "model.pt"
    if not ckpt.is_file():
        print(f"no detector given and none at {DEMO_DETECTOR}: training a small RC-NF into {workdir}")
        collect(demo_jobs(), workdir / "demos.h5", workers=1)
        options = TrainOptions(epochs=epochs, resume=True)
        train_detector("rcnf", workdir / "demos.h5", workdir / "rcnf", options=options)
    return ckpt, f"{ckpt} (trained by this benchmark: 16 book demonstrations, {epochs} epochs)"


def train_baseline(kind: str, tasks: list[int], workdir: Path) -> tuple[Path, str]:
    """A ``kind`` baseline fitted and calibrated per task on a few expert demonstrations of ``tasks``."""
    from rcnf_gym.data.collect import collect, demo_jobs
    from rcnf_gym.detectors.training import train_detector

    tag = "-".join(str(t) for t in tasks)
    run, demos = workdir / f"{kind}_tasks_{tag}", workdir / f"demos_tasks_{tag}.h5"
    ckpt = run / "model.pt"
    if not ckpt.is_file():
        print(f"no detector given: fitting {kind} on demonstrations of tasks {tasks} into {run}")
        jobs = [j for split, n in BASELINE_DEMOS.items() for j in demo_jobs(tasks, n, splits=(split,))]
        workdir.mkdir(parents=True, exist_ok=True)
        collect(jobs, demos, workers=1)
        train_detector(kind, demos, run)
    per_split = ", ".join(f"{n} {split}" for split, n in BASELINE_DEMOS.items())
    return ckpt, (
        f"{ckpt} ({kind}, fitted by this benchmark with `rcnf-gym train --kind {kind}` on "
        f"{sum(BASELINE_DEMOS.values())} expert demonstrations per task of tasks {tasks} ({per_split} "
        f"init states, {demos}), calibrated per task at alpha 0.05 on calib1/calib2)"
    )


def parse_threshold(value: str) -> float | None:
    """``calibrated`` (None: the detector's own per-task threshold) or a float."""
    if value == "calibrated":
        return None
    try:
        return float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"threshold {value!r}; expected 'calibrated' or a number") from None


# ----------------------------------------------------------------------------- rolling out
def run_episode(env, expert, task: int, init: int, seed: int, horizon: int, replanner=None) -> dict[str, Any]:
    """Roll the expert; on a handback or a replan request it re-plans, while the arm homes it is paused."""
    obs, info = env.reset(seed=seed, options={"init_state_id": init})
    expert.reset(seed)
    if replanner is not None:
        replanner.reset()
    alarms, scores, homing, handbacks, restarts, idle = [], [], 0, 0, 0, 0
    replan = False
    start = time.perf_counter()
    for _ in range(horizon):
        if info.get("recovery_active", False):
            # overridden by the homing; the policy waits
            action = np.zeros(env.action_space.shape, np.float32)
        else:
            action = expert(obs, info)
        obs, _, terminated, truncated, info = env.step(action)
        scores.append(info["anomaly_score"])
        alarms.append(bool(info["anomaly_detected"]))
        homing += int(info.get("recovery_active", False))
        if info.get("recovery_handback", False):
            handbacks += 1
            restart(expert, obs, info)
        if replanner is not None and replanner.take():
            restarts += restart(expert, obs, info)
        if info.get("replan_requested", False):
            replan = True
        if terminated or truncated:
            break
        if expert.done and not info.get("recovery_active", False):
            idle += 1
            if idle >= IDLE_STEPS:
                break
    return {
        "task": task,
        "init_state_id": init,
        "seed": seed,
        "success": bool(info["is_success"]),
        "length": len(scores),
        "t_anomaly": int(info.get("t_anomaly", -1)),
        "scores": scores,
        "threshold": float(info["anomaly_threshold"]),
        "alarms": alarms,
        "recoveries": int(info.get("recoveries", 0)),
        "handbacks": handbacks,
        "expert_replans": restarts,
        "homing_steps": homing,
        "timeouts": int(getattr(env, "timeouts", 0)),
        "replan_requested": replan,
        "seconds": time.perf_counter() - start,
    }


def restart(expert, obs: dict, info: dict) -> bool:
    """``expert.restart(obs, info)``, unless the task is already done (nothing to re-plan: the
    expert holds still; the basket expert's plan has no stages for a filled basket and fails)."""
    if info.get("is_success", False):
        return False
    expert.restart(obs, info)
    return True


def roll_all(plan: dict[int, list[Scenario]], detector, thresholds: list, args, done=None) -> list[dict]:
    """Every condition of every task, ``--episodes`` held-out episodes each, one env per task;
    ``done(episodes)`` after each task (the report so far is written there)."""
    from tqdm import tqdm

    from rcnf_gym.data.collect import SEED_BASE, SPLITS, make_task_env
    from rcnf_gym.envs.tasks import task_by_index
    from rcnf_gym.experts import make_expert
    from rcnf_gym.policies import PolicyFactory

    test = SPLITS["test"]
    todo = {task: conditions_of(scenarios, thresholds) for task, scenarios in plan.items()}
    bar = tqdm(total=args.episodes * sum(len(c) for c in todo.values()), unit="ep", desc="recovery")
    episodes: list[dict] = []
    for task, conditions in todo.items():
        horizon = args.horizon or task_by_index(task).max_steps
        base = make_task_env(task, horizon=None, terminate_on_success=False)
        expert = PolicyFactory(args.policy)(task) if args.policy else make_expert(task)
        for scenario, handler, threshold in conditions:
            env, replanner = wrap(base, detector, scenario, handler, threshold, args)
            wins = 0
            for k in range(args.episodes):
                seed = SEED_BASE["benchmark"] + task * 10_000 + SEED_BLOCK + k
                row = run_episode(env, expert, task, test[k % len(test)], seed, horizon, replanner)
                row.update(scenario=scenario.name, handler=handler, threshold_setting=threshold)
                row["verified"] = verdict(env) if scenario.anomaly else None
                episodes.append(row)
                wins += row["success"]
                bar.update(1)
                label = f"{task} {scenario.name} {handler.split(' (')[0]}"
                bar.set_postfix(condition=label, success=f"{wins}/{k + 1}")
        base.close()
        if done is not None:
            done(episodes)
    bar.close()
    return episodes


def verdict(env) -> bool | None:
    """The episode's anomaly outcome check (``Anomaly.outcome``): did it physically happen?"""
    return env.get_wrapper_attr("anomaly_outcome")().get("verified")


# ----------------------------------------------------------------------------- summaries
def alarm_stats(episode: dict, threshold: float, window: int) -> dict[str, Any]:
    """Alarm onsets before ``t_anomaly`` and the first alarm from it on, at ``threshold``.

    Frame ``t`` (1-based, the frame after step ``t``) can alarm once the window is full (``t >= T - 1``),
    exactly as the monitor decides it.
    """
    scores = np.asarray(episode["scores"])
    frames = np.arange(1, len(scores) + 1)
    alarm = (frames >= window - 1) & (scores > threshold)
    onsets = frames[alarm & ~np.concatenate([[False], alarm[:-1]])]
    t_anomaly = episode["t_anomaly"]
    before = onsets[onsets < t_anomaly] if t_anomaly >= 0 else onsets
    after = frames[alarm & (frames >= t_anomaly)] if t_anomaly >= 0 else np.array([], int)
    return {
        "false_alarms": int(len(before)),
        "detected": bool(len(after)),
        "delay": int(after[0] - t_anomaly) if len(after) else None,
    }


def summarise(rows: list[dict], normals: dict[tuple, int]) -> dict[str, Any]:
    n = len(rows)
    extra = [r["length"] - normals[(r["task"], r["init_state_id"], r["seed"])] for r in rows]
    delays = [r["delay"] for r in rows if r.get("delay") is not None]

    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in rows]))

    return {
        "episodes": n,
        "successes": sum(r["success"] for r in rows),
        "success_rate": sum(r["success"] for r in rows) / max(n, 1),
        "injected": sum(r["t_anomaly"] >= 0 for r in rows),
        "verified": sum(r["verified"] is True for r in rows),
        "detected": sum(bool(r.get("detected")) for r in rows),
        "mean_delay_steps": float(np.mean(delays)) if delays else None,
        "false_alarms_per_episode": mean("false_alarms"),
        "recoveries_per_episode": mean("recoveries"),
        "homing_timeouts_per_episode": mean("timeouts"),
        "homing_steps_per_episode": mean("homing_steps"),
        "expert_replans_per_episode": mean("expert_replans"),
        "replans_requested": sum(r["replan_requested"] for r in rows),
        "mean_extra_steps": float(np.mean(extra)),
        "mean_length": mean("length"),
        "seconds": float(sum(r["seconds"] for r in rows)),
    }


def results_of(episodes: list[dict], scenarios: list[str], thresholds: list, window: int) -> list[dict]:
    """One summary per threshold, scenario, task (and all its tasks pooled, if several) and handler."""
    normals = {
        (e["task"], e["init_state_id"], e["seed"]): e["length"]
        for e in episodes
        if e["scenario"] == NORMAL.name and e["handler"] == MONITOR
    }
    calibrated = {e["task"]: e["threshold"] for e in episodes if e["threshold_setting"] is None}
    results = []
    for threshold in thresholds:
        for scenario in [*scenarios, NORMAL.name]:
            tasks = list(dict.fromkeys(e["task"] for e in episodes if e["scenario"] == scenario))
            for task in tasks + (["all"] if len(tasks) > 1 else []):
                for handler in HANDLERS:
                    setting = None if handler == MONITOR else threshold  # monitor only: rolled once
                    rows = []
                    for e in episodes:
                        key = (e["scenario"], e["handler"], e["threshold_setting"])
                        if key == (scenario, handler, setting) and task in ("all", e["task"]):
                            level = calibrated[e["task"]] if threshold is None else threshold
                            rows.append({**e, **alarm_stats(e, level, window)})
                    if rows:
                        results.append(
                            {
                                "scenario": scenario,
                                "task": task,
                                "handler": handler,
                                "threshold": "calibrated" if threshold is None else threshold,
                                **summarise(rows, normals),
                            }
                        )
    return results


def result_stem(tasks: list[int], scenarios: list[str]) -> str:
    """``recovery`` for the knock on the book task, ``recovery_fetch`` on Fetch, else the task indices;
    ``recovery_<scenario>`` for one other scenario, ``recovery_families`` for several."""
    from rcnf_gym.envs.tasks import BOOK_TASK_INDEX, FETCH_TASK_INDEX

    if scenarios != ["knock"]:
        return f"recovery_{scenarios[0]}" if len(scenarios) == 1 else "recovery_families"
    if tasks == [BOOK_TASK_INDEX]:
        return "recovery"
    if tasks == [FETCH_TASK_INDEX]:
        return "recovery_fetch"
    return "recovery_tasks_" + "-".join(str(t) for t in tasks)


def markdown(report: dict) -> str:
    def th(value, task, scenario) -> str:
        if value != "calibrated":
            return f"{value:g}"
        levels = {int(t): v for t, v in report["calibrated_thresholds"].items()}  # (JSON: str keys)
        of = report["scenarios"].get(scenario, {}).get("tasks", report["tasks_done"])
        tasks = [t for t in of if t in levels] if task == "all" else [int(task)]
        return "calibrated (" + ", ".join(f"{levels[t]:.3f}" for t in tasks) + ")"

    res = report["results"]
    knock = report["knock"]
    used = [h for h in HANDLERS if any(r["handler"] == h for r in res)]
    scenarios = "; ".join(f"{name} = {report['scenarios'][name]['what']}" for name in report["scenarios"])
    lines = [
        f"**Recovery benchmark**: {report['episodes_per_task']} held-out episodes per task and condition "
        f"(test init states 40-49), the env's own success at the end of the episode (horizon "
        f"{' / '.join(str(h) for h in dict.fromkeys(report['horizon'].values()))}). Scenarios (tasks): "
        + ", ".join(f"{n} ({report['scenarios'][n]['tasks']})" for n in report["scenarios"])
        + f". {scenarios}"
        + (
            f" (knock: delay {knock['delay'][0]}-{knock['delay'][1]}, duration {knock['duration']})."
            if "knock" in report["scenarios"]
            else "."
        ),
        "",
        f"Detector: {report['detector']}. Rollback: target {report['rollback']['target']}, cooldown "
        f"{report['rollback']['cooldown']}, at most {report['rollback']['max_recoveries']} homings per episode; "
        f"expert replan: cooldown {report['replan']['cooldown']}, at most {report['replan']['max_replans']} "
        f"re-plans per episode; {report['seconds'] / 60:.1f} min.",
        *[f"Skipped: {note}." for note in report["skipped"]],
        *(
            [f"Partial: tasks {report['tasks_done']} of {report['tasks']} so far."]
            if report["tasks_done"] != report["tasks"]
            else []
        ),
        "",
        "| scenario | task | threshold | " + " | ".join(used) + " |",
        "|---|---|---|" + "---|" * len(used),
    ]
    for r0 in (r for r in res if r["handler"] == MONITOR):
        cells = []
        for handler in used:
            key = (r0["scenario"], r0["task"], r0["threshold"], handler)
            r = next(
                (x for x in res if (x["scenario"], x["task"], x["threshold"], x["handler"]) == key), None
            )
            if r is None and handler != MONITOR:  # monitor only is listed under every threshold
                cells.append("-")
                continue
            r = r or r0
            cells.append(f"{r['successes']}/{r['episodes']} ({100 * r['success_rate']:.0f}%)")
        row = f"| {r0['scenario']} | {r0['task']} | {th(r0['threshold'], r0['task'], r0['scenario'])} | "
        lines.append(row + " | ".join(cells) + " |")
    lines += [
        "",
        "| scenario | task | handler | success | detected / injected | verified | delay (steps) | "
        "false alarms / ep | homings / ep | homing steps / ep | homing timeouts / ep | expert replans / ep | "
        "replans requested | extra steps | length |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res:
        anomalous = r["scenario"] != NORMAL.name
        detected = f"{r['detected']}/{r['injected']}" if anomalous else "-"
        verified = f"{r['verified']}/{r['injected']}" if anomalous else "-"
        delay = f"{r['mean_delay_steps']:.1f}" if r["mean_delay_steps"] is not None else "-"
        lines.append(
            f"| {r['scenario']} | {r['task']} | {r['handler']} | {r['successes']}/{r['episodes']} | {detected} | "
            f"{verified} | {delay} | {r['false_alarms_per_episode']:.2f} | {r['recoveries_per_episode']:.2f} | "
            f"{r['homing_steps_per_episode']:.1f} | {r['homing_timeouts_per_episode']:.2f} | "
            f"{r['expert_replans_per_episode']:.2f} | {r['replans_requested']} | "
            f"{r['mean_extra_steps']:+.1f} | {r['mean_length']:.0f} |"
        )
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- main
def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--detector", default=None, help="a Detector checkpoint (run dir or .pt)")
    parser.add_argument(
        "--policy",
        default=None,
        help="a trained policy (`rcnf-gym train-policy` run) drives the episodes instead of the experts; "
        "after a homing it acts afresh from the scene (LearnedPolicy.restart)",
    )
    parser.add_argument(
        "--train-baseline",
        choices=("mahalanobis", "knn", "context"),
        default=None,
        help="without --detector: fit this baseline on 16 demonstrations per task, in --workdir",
    )
    parser.add_argument(
        "--threshold",
        nargs="+",
        type=parse_threshold,
        default=[None],
        help="'calibrated' (default: the detector's own) and/or numbers; the recovery conditions run at each",
    )
    parser.add_argument(
        "--tasks", nargs="+", default=["5"], help="task indices, names or 'fetch' (default: the book task 5)"
    )
    parser.add_argument(
        "--scenario",
        nargs="+",
        default=["knock"],
        help=f"one or more of {list(SCENARIOS)}, each optionally ':tasks' (e.g. push:0,5,6); default knock",
    )
    parser.add_argument("--episodes", type=int, default=10, help="per task, over the test init states 40-49")
    parser.add_argument("--duration", type=int, default=10, help="knock: steps of zero finger friction")
    parser.add_argument("--delay", type=int, nargs=2, default=(0, 4), help="knock: steps after the 3 cm lift")
    parser.add_argument(
        "--horizon", type=int, default=None, help="steps per episode (default: the task's own, 520 on LIBERO)"
    )
    parser.add_argument("--target", default="last_normal", choices=("last_normal", "home"))
    parser.add_argument("--cooldown", type=int, default=20, help="StateRollbackWrapper's cooldown")
    parser.add_argument("--max-recoveries", type=int, default=3)
    parser.add_argument("--replan-cooldown", type=int, default=30, help="steps between expert replans")
    parser.add_argument("--max-replans", type=int, default=3, help="expert replans per episode at most")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/rcnf-gym-recovery"))
    parser.add_argument("--train-epochs", type=int, default=8)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--stem", default=None, help="result file names (default: from scenarios and tasks)")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}; expected >= 1")
    try:
        from rcnf_gym.data.collect import parse_tasks

        args.tasks = parse_tasks(",".join(args.tasks))
        args.scenario_tasks = parse_scenarios(args.scenario, args.tasks)
    except (ValueError, KeyError) as err:
        parser.error(str(err))
    return args


def main() -> None:
    args = parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from rcnf_gym.detectors import load
    from rcnf_gym.envs.tasks import task_by_index
    from rcnf_gym.monitoring import detector_window

    torch.set_num_threads(1)
    plan, skipped = task_plan(args.scenario_tasks)
    for note in skipped:
        print(f"skipped: {note}")
    if not plan:
        print(
            "recovery.py: error: no scenario applies to any task asked for (see --scenario)", file=sys.stderr
        )
        raise SystemExit(2)
    tasks = list(plan)
    ckpt, origin = find_detector(args, tasks)
    detector = load(ckpt)
    print(f"detector: {origin}")
    thresholds = list(dict.fromkeys(args.threshold))
    start = time.perf_counter()
    if args.policy:
        from rcnf_gym.policies import load_policy

        load_policy(args.policy).check_fits(tasks)  # a task it was not trained on: refused before any episode
    meta = {
        "detector": origin,
        "policy": args.policy or "scripted experts",
        "tasks": tasks,
        "scenarios": {
            name: {
                "anomaly": SCENARIOS[name].anomaly,
                "what": SCENARIOS[name].what,
                "tasks": [t for t in ts if t in plan and SCENARIOS[name] in plan[t]],
            }
            for name, ts in args.scenario_tasks.items()
        },
        "skipped": skipped,
        "episodes_per_task": args.episodes,
        "knock": {"anomaly": "slippage", "delay": list(args.delay), "duration": args.duration},
        "horizon": {task: args.horizon or task_by_index(task).max_steps for task in tasks},
        "rollback": {"target": args.target, "cooldown": args.cooldown, "max_recoveries": args.max_recoveries},
        "replan": {"cooldown": args.replan_cooldown, "max_replans": args.max_replans},
    }
    stem = args.stem or ("policy_" if args.policy else "") + result_stem(tasks, list(args.scenario_tasks))

    def write(episodes: list[dict]) -> str:
        done = list(dict.fromkeys(e["task"] for e in episodes))
        report = {
            **meta,
            "tasks_done": done,
            "seconds": time.perf_counter() - start,
            "calibrated_thresholds": {
                e["task"]: e["threshold"] for e in episodes if e["threshold_setting"] is None
            },
            "results": results_of(episodes, list(args.scenario_tasks), thresholds, detector_window(detector)),
            "episodes": [{k: v for k, v in e.items() if k not in ("scores", "alarms")} for e in episodes],
        }
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"{stem}.json").write_text(json.dumps(report, indent=2, default=float))
        table = markdown(report)
        (args.out / f"{stem}.md").write_text(table)
        return table

    print(write(roll_all(plan, detector, thresholds, args, done=write)))


if __name__ == "__main__":
    main()

"""Task success with and without recovery, where recovery can help: the object knocked out of the hand.

    python benchmarks/recovery.py [--detector runs/demo/rcnf] [--threshold calibrated -1.5] [--episodes 10]
    python benchmarks/recovery.py --tasks fetch --detector runs/fetch/rcnf --horizon 200

Any task of either family (``--tasks``: indices, names or ``fetch``; the default is the book task).

The scenario (``knock``): a transient :class:`~rcnf_gym.anomalies.Slippage`: as soon as
the expert has lifted the object 3 cm (plus a delay of 0-4 steps) the finger friction drops to zero
for ``--duration`` steps; the object slips out and falls back onto the table (the book: 3-6 cm, and
it stays upright);
then the friction is back, so a re-grasp holds. Each held-out episode (LIBERO ``test`` init states
40-49, seeds from a block of the benchmark range) is rolled out under

- ``monitor only``: the monitor raises its alarm, nobody acts on it; the expert carries on blindly
  (as an imitation policy does) and closes its hand on air;
- ``+ state rollback``: :class:`~rcnf_gym.wrappers.StateRollbackWrapper` homes the arm (gripper
  open) until the score is normal, then hands back; the expert re-plans from the scene as it is
  (``expert.restart(obs, info)``) and the policy is paused while the arm homes;
- ``+ replan (ends the episode)``: :class:`~rcnf_gym.wrappers.ReplanWrapper`'s default, which asks a
  planner or a human to take over: never a success by itself, it says how often and how early;

and the same three on ``normal`` episodes (no anomaly), where false alarms must not cost success.
Success is the env's own predicate (LIBERO's, Fetch's) at the end of the episode (the expert done
and 10 idle steps, or ``--horizon`` steps: by default the task's own episode length, 520 on LIBERO
and 100 on Fetch, where a re-grasp needs more). Extra steps are counted against the normal, monitor-only episode of the same
init state and seed. The monitor-only outcome does not depend on the threshold, so it is rolled
once and its alarms are counted at every threshold.

``--detector`` takes any Detector checkpoint (a run directory or a ``.pt`` file). Without it the
detector of ``rcnf-gym demo`` (``runs/demo/rcnf``) is used if it exists; otherwise a small RC-NF
is trained into ``--workdir`` (``/tmp`` by default) from 16 book demonstrations, 8 epochs, exactly
as the demo does (about 15 minutes on 2 cores on top of the benchmark's own ~10). The output says
which. Writes ``benchmarks/results/recovery.{json,md}`` (``recovery_fetch.*`` for ``--tasks fetch``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

OUT = Path(__file__).parent / "results"
DEMO_DETECTOR = Path(__file__).resolve().parent.parent / "runs" / "demo" / "rcnf" / "model.pt"
HANDLERS = ("monitor only", "+ state rollback", "+ replan (ends the episode)")
SCENARIOS = ("knock", "normal")
IDLE_STEPS = 10  # as in collection: steps after the expert is done, before success is read
SEED_BLOCK = 9_000  # benchmark seeds of this benchmark: SEED_BASE["benchmark"] + task * 10_000 + 9_000 + k


def find_detector(path: str | None, workdir: Path, epochs: int) -> tuple[Path, str]:
    """The checkpoint to use and a sentence saying where it came from (trained here if need be)."""
    from rcnf_gym.eval.evaluate import checkpoint_path

    if path is not None:
        ckpt = checkpoint_path(path)
        if not ckpt.is_file():
            raise FileNotFoundError(
                f"--detector {path!r}: no checkpoint at {ckpt}; expected a .pt file or run dir"
            )
        return ckpt, f"{ckpt} (given with --detector)"
    if DEMO_DETECTOR.is_file():
        return (
            DEMO_DETECTOR,
            "runs/demo/rcnf/model.pt (made by `rcnf-gym demo`: 16 book demonstrations, 8 epochs)",
        )
    from rcnf_gym.cli import main as cli
    from rcnf_gym.data.collect import collect
    from rcnf_gym.demo import demo_jobs

    workdir.mkdir(parents=True, exist_ok=True)
    ckpt = workdir / "rcnf" / "model.pt"
    if not ckpt.is_file():
        print(f"no detector given and none at {DEMO_DETECTOR}: training a small RC-NF into {workdir}")
        collect(demo_jobs(), workdir / "demos.h5", workers=1)
        cli(
            [
                "train",
                "--data",
                str(workdir / "demos.h5"),
                "--out",
                str(workdir / "rcnf"),
                "--epochs",
                str(epochs),
                "--resume",
            ]
        )
    return ckpt, f"{ckpt} (trained by this benchmark: 16 book demonstrations, {epochs} epochs)"


def parse_threshold(value: str) -> float | None:
    """``calibrated`` (None: the detector's own per-task threshold) or a float."""
    if value == "calibrated":
        return None
    try:
        return float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"threshold {value!r}; expected 'calibrated' or a number") from None


def run_episode(env, expert, task: int, init: int, seed: int, horizon: int) -> dict[str, Any]:
    """Roll the expert; on a handback it re-plans, while the arm homes it is paused."""
    obs, info = env.reset(seed=seed, options={"init_state_id": init})
    expert.reset(seed)
    alarms, scores, homing, handbacks, idle = [], [], 0, 0, 0
    replan = False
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
            expert.restart(obs, info)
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
        "homing_steps": homing,
        "timeouts": int(getattr(env, "timeouts", 0)),
        "replan_requested": replan,
    }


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
    return {
        "episodes": n,
        "successes": sum(r["success"] for r in rows),
        "success_rate": sum(r["success"] for r in rows) / max(n, 1),
        "knocked": sum(r["t_anomaly"] >= 0 for r in rows),
        "detected": sum(bool(r.get("detected")) for r in rows),
        "mean_delay_steps": float(np.mean(delays)) if delays else None,
        "false_alarms_per_episode": float(np.mean([r["false_alarms"] for r in rows])),
        "recoveries_per_episode": float(np.mean([r["recoveries"] for r in rows])),
        "homing_timeouts_per_episode": float(np.mean([r["timeouts"] for r in rows])),
        "homing_steps_per_episode": float(np.mean([r["homing_steps"] for r in rows])),
        "replans_requested": sum(r["replan_requested"] for r in rows),
        "mean_extra_steps": float(np.mean(extra)),
        "mean_length": float(np.mean([r["length"] for r in rows])),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--detector", default=None, help="a Detector checkpoint (run dir or .pt)")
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
    parser.add_argument("--episodes", type=int, default=10, help="per task, over the test init states 40-49")
    parser.add_argument("--duration", type=int, default=10, help="steps of zero finger friction")
    parser.add_argument("--delay", type=int, nargs=2, default=(0, 4), help="steps after the 3 cm lift")
    parser.add_argument(
        "--horizon", type=int, default=None, help="steps per episode (default: the task's own, 520 on LIBERO)"
    )
    parser.add_argument("--target", default="last_normal", choices=("last_normal", "home"))
    parser.add_argument("--cooldown", type=int, default=20, help="StateRollbackWrapper's cooldown")
    parser.add_argument("--max-recoveries", type=int, default=3)
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/rcnf-gym-recovery"))
    parser.add_argument("--train-epochs", type=int, default=8)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes}; expected >= 1")

    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch
    from tqdm import tqdm

    from rcnf_gym.anomalies import Slippage
    from rcnf_gym.data.collect import SEED_BASE, SPLITS, make_task_env, parse_tasks
    from rcnf_gym.detectors import load
    from rcnf_gym.envs.tasks import task_by_index
    from rcnf_gym.experts import make_expert
    from rcnf_gym.wrappers import AnomalyInjectionWrapper, RCNFMonitorWrapper
    from rcnf_gym.wrappers.monitor import detector_window
    from rcnf_gym.wrappers.recovery import ReplanWrapper, StateRollbackWrapper

    torch.set_num_threads(1)
    args.tasks = parse_tasks(",".join(args.tasks))
    horizons = {task: args.horizon or task_by_index(task).max_steps for task in args.tasks}
    ckpt, origin = find_detector(args.detector, args.workdir, args.train_epochs)
    detector = load(ckpt)
    print(f"detector: {origin}")
    test = SPLITS["test"]
    jobs = [
        (task, test[k % len(test)], SEED_BASE["benchmark"] + task * 10_000 + SEED_BLOCK + k)
        for task in args.tasks
        for k in range(args.episodes)
    ]
    thresholds = list(dict.fromkeys(args.threshold))
    conditions = [(s, HANDLERS[0], None) for s in SCENARIOS]
    conditions += [(s, h, th) for th in thresholds for s in SCENARIOS for h in HANDLERS[1:]]
    episodes: list[dict] = []
    bar = tqdm(total=len(jobs) * len(conditions), unit="ep", desc="recovery")
    start = time.perf_counter()
    for task in args.tasks:
        base = make_task_env(task, horizon=None, terminate_on_success=False)
        expert = make_expert(task)
        for scenario, handler, threshold in conditions:
            env = base
            if scenario == "knock":
                env = AnomalyInjectionWrapper(env, Slippage(delay=tuple(args.delay), duration=args.duration))
            env = RCNFMonitorWrapper(env, detector, threshold=threshold)
            if handler == HANDLERS[1]:
                env = StateRollbackWrapper(
                    env, target=args.target, cooldown=args.cooldown, max_recoveries=args.max_recoveries
                )
            elif handler == HANDLERS[2]:
                env = ReplanWrapper(env)
            for job in (j for j in jobs if j[0] == task):
                row = run_episode(env, expert, *job, horizon=horizons[task])
                row.update(scenario=scenario, handler=handler, threshold_setting=threshold)
                episodes.append(row)
                bar.update(1)
                same = [e for e in episodes if e["scenario"] == scenario and e["handler"] == handler]
                same = [e for e in same if e["threshold_setting"] == threshold]
                wins = sum(e["success"] for e in same)
                bar.set_postfix(
                    condition=f"{scenario} {handler.split(' (')[0]}", success=f"{wins}/{len(same)}"
                )
        base.close()
    bar.close()
    seconds = time.perf_counter() - start

    normals = {
        (e["task"], e["init_state_id"], e["seed"]): e["length"]
        for e in episodes
        if e["scenario"] == "normal" and e["handler"] == HANDLERS[0]
    }
    calibrated = {e["task"]: e["threshold"] for e in episodes if e["threshold_setting"] is None}
    window = detector_window(detector)
    results = []
    for threshold in thresholds:
        for scenario in SCENARIOS:
            for handler in HANDLERS:
                setting = None if handler == HANDLERS[0] else threshold  # monitor only: rolled once
                rows = []
                for e in episodes:
                    if (e["scenario"], e["handler"], e["threshold_setting"]) == (scenario, handler, setting):
                        level = calibrated[e["task"]] if threshold is None else threshold
                        rows.append({**e, **alarm_stats(e, level, window)})
                results.append(
                    {
                        "scenario": scenario,
                        "handler": handler,
                        "threshold": "calibrated" if threshold is None else threshold,
                        **summarise(rows, normals),
                    }
                )
    report = {
        "detector": origin,
        "calibrated_thresholds": calibrated,
        "tasks": args.tasks,
        "episodes_per_task": args.episodes,
        "knock": {"anomaly": "slippage", "delay": list(args.delay), "duration": args.duration},
        "horizon": horizons,
        "rollback": {"target": args.target, "cooldown": args.cooldown, "max_recoveries": args.max_recoveries},
        "seconds": seconds,
        "results": results,
        "episodes": [{k: v for k, v in e.items() if k not in ("scores", "alarms")} for e in episodes],
    }
    args.out.mkdir(parents=True, exist_ok=True)
    stem = result_stem(args.tasks)
    (args.out / f"{stem}.json").write_text(json.dumps(report, indent=2, default=float))
    table = markdown(report)
    (args.out / f"{stem}.md").write_text(table)
    print(table)


def result_stem(tasks: list[int]) -> str:
    """``recovery`` for the default book task, ``recovery_fetch`` for Fetch, else the task indices."""
    from rcnf_gym.envs.tasks import BOOK_TASK_INDEX, FETCH_TASK_INDEX

    if tasks == [BOOK_TASK_INDEX]:
        return "recovery"
    if tasks == [FETCH_TASK_INDEX]:
        return "recovery_fetch"
    return "recovery_tasks_" + "-".join(str(t) for t in tasks)


def markdown(report: dict) -> str:
    def th(value) -> str:
        if value == "calibrated":
            return (
                "calibrated (" + ", ".join(f"{v:.3f}" for v in report["calibrated_thresholds"].values()) + ")"
            )
        return f"{value:g}"

    res = report["results"]
    knock = report["knock"]
    lines = [
        f"**Recovery benchmark**: tasks {report['tasks']}, {report['episodes_per_task']} held-out episodes per task "
        f"(test init states 40-49), the env's own success at the end of the episode (horizon {' / '.join(str(h) for h in dict.fromkeys(report['horizon'].values()))}). "
        f"knock = Slippage(delay {knock['delay'][0]}-{knock['delay'][1]}, duration {knock['duration']}): the object "
        f"slips out right after the lift starts and the finger friction is back {knock['duration']} steps later.",
        "",
        f"Detector: {report['detector']}. Rollback: target {report['rollback']['target']}, cooldown "
        f"{report['rollback']['cooldown']}, at most {report['rollback']['max_recoveries']} homings per episode; "
        f"{report['seconds'] / 60:.1f} min.",
        "",
        "| scenario | threshold | " + " | ".join(HANDLERS) + " |",
        "|---|---|---|---|---|",
    ]
    for r0 in (r for r in res if r["handler"] == HANDLERS[0]):
        cells = []
        for handler in HANDLERS:
            r = next(
                x
                for x in res
                if x["scenario"] == r0["scenario"]
                and x["threshold"] == r0["threshold"]
                and x["handler"] == handler
            )
            cells.append(f"{r['successes']}/{r['episodes']} ({100 * r['success_rate']:.0f}%)")
        lines.append(f"| {r0['scenario']} | {th(r0['threshold'])} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| scenario | threshold | handler | success | detected / knocked | delay (steps) | false alarms / ep | "
        "recoveries / ep | homing steps / ep | homing timeouts / ep | replans requested | extra steps | length |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res:
        detected = f"{r['detected']}/{r['knocked']}" if r["scenario"] == "knock" else "-"
        delay = f"{r['mean_delay_steps']:.1f}" if r["mean_delay_steps"] is not None else "-"
        lines.append(
            f"| {r['scenario']} | {th(r['threshold'])} | {r['handler']} | {r['successes']}/{r['episodes']} | {detected} | "
            f"{delay} | {r['false_alarms_per_episode']:.2f} | {r['recoveries_per_episode']:.2f} | "
            f"{r['homing_steps_per_episode']:.1f} | {r['homing_timeouts_per_episode']:.2f} | "
            f"{r['replans_requested']} | {r['mean_extra_steps']:+.1f} | {r['mean_length']:.0f} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()

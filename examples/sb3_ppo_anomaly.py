"""Train PPO on a LIBERO-10 scene with a reward term driven by the anomaly monitor, then evaluate it
with anomaly statistics.

The agent (``MultiInputPolicy`` on ``points`` and ``robot_state``) gets LIBERO's own sparse success
reward minus ``lambda * relu(score - threshold)`` per step: the detector was trained on successful
demonstrations only, so the penalty pushes the agent towards behaviour that looks like them. The
monitor is :class:`~rcnf_gym.wrappers.SB3RCNFMonitor` (every sub-env's window scored in one batched
call per step), the penalty :class:`~rcnf_gym.wrappers.SB3AnomalyPenalty`. The trained model is then
rolled out through :class:`~rcnf_gym.wrappers.SB3Policy` under the gymnasium monitor, and the
script prints and writes (``OUT/eval.json``) per episode: length, return, success, alarms (frames
with ``anomaly_detected``), the first alarm, mean and max score; plus the same totals for training.

Detector: ``--detector runs/demo/rcnf`` (a checkpoint or run directory, e.g. from ``rcnf-gym demo``;
its calibrated thresholds are used unless ``--threshold`` is given), or by default a Mahalanobis
baseline fitted on ``--demos`` expert demonstrations collected on the spot, with a rough threshold:
the largest score on those demonstrations (calibrate properly with ``rcnf-gym calibrate``).

    python examples/sb3_ppo_anomaly.py --detector runs/demo/rcnf --timesteps 200000 --out runs/sb3_ppo
    python examples/sb3_ppo_anomaly.py --timesteps 2048 --n-steps 128 --out /tmp/sb3_ppo   # a quick look

A monitored, penalised LIBERO step costs about 15-25 ms on one core, so the default 200k steps take
one to two hours (``DummyVecEnv`` steps its sub-envs one after another; ``--subproc`` runs them in
spawned processes, ``SubprocVecEnv``).
"""

from __future__ import annotations

import argparse
import json
import time
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np

import rcnf_gym  # noqa: F401  (registers the env ids)
from rcnf_gym.data.collect import IDLE_STEPS, MAX_STEPS


def make_train_env(task: int, max_episode_steps: int) -> gym.Env:
    """One training sub-env (module-level and module-qualified id: importable in spawned processes)."""
    return gym.make("rcnf_gym:Libero10-v0", task=task, max_episode_steps=max_episode_steps)


def collect_demos(env: gym.Env, task: int, seeds: list[int]) -> list[dict]:
    """Scripted-expert episodes (points, robot state per frame) for fitting a detector."""
    from rcnf_gym.experts import make_expert

    episodes = []
    for seed in seeds:
        expert = make_expert(task, seed=seed)
        obs, info = env.reset(seed=seed)
        points, states, idle = [], [], 0
        for _ in range(MAX_STEPS):
            points.append(obs["points"])
            states.append(obs["robot_state"])
            obs, _, terminated, truncated, info = env.step(expert(obs, info))
            idle += int(expert.done)
            if idle >= IDLE_STEPS or terminated or truncated:
                break
        episodes.append(
            {"points": np.stack(points), "robot_state": np.stack(states), "task": info["task_name"]}
        )
        print(f"demo seed {seed}: {len(points)} frames, success={info['is_success']}")
    return episodes


def fit_detector(env: gym.Env, task: int, demos: int, window: int, seed: int):
    """A Mahalanobis baseline on ``demos`` expert episodes; threshold = its largest score on them."""
    from rcnf_gym.data.windows import ArrayWindowDataset
    from rcnf_gym.detectors.baselines import MahalanobisDetector

    episodes = collect_demos(env, task, [seed + k for k in range(demos)])
    windows = ArrayWindowDataset.from_episodes(episodes, window=window, pad_start=True)
    detector = MahalanobisDetector(seed=seed).fit(windows)
    scores, _ = detector.score_dataset(windows)
    return detector, float(scores.max())


def train_stats_callback():
    """An SB3 callback that totals the monitor's keys over the training steps."""
    from stable_baselines3.common.callbacks import BaseCallback

    class AnomalyStats(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.stats = {"steps": 0, "alarms": 0, "score_sum": 0.0, "penalty_sum": 0.0, "episodes": 0}
            self.returns: list[float] = []

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                self.stats["steps"] += 1
                self.stats["alarms"] += int(info["anomaly_detected"])
                self.stats["score_sum"] += info["anomaly_score"]
                self.stats["penalty_sum"] += info["anomaly_penalty"]
                if "episode" in info:  # VecMonitor: the episode's (penalised) return
                    self.stats["episodes"] += 1
                    self.returns.append(float(info["episode"]["r"]))
            return True

        def summary(self) -> dict:
            n = max(self.stats["steps"], 1)
            return {
                "steps": self.stats["steps"],
                "episodes": self.stats["episodes"],
                "alarm_rate": self.stats["alarms"] / n,
                "mean_score": self.stats["score_sum"] / n,
                "mean_penalty": self.stats["penalty_sum"] / n,
                "mean_return": float(np.mean(self.returns)) if self.returns else None,
            }

    return AnomalyStats()


def evaluate(
    env: gym.Env, policy, episodes: int, max_steps: int, seed: int, anomaly: str | None
) -> list[dict]:
    """Roll the policy out under the gymnasium monitor; anomaly statistics per episode."""
    rows = []
    for k in range(episodes):
        policy.reset()
        options = {"anomaly": anomaly} if anomaly else None
        obs, info = env.reset(seed=seed + k, options=options)
        scores, alarms, ret = [info["anomaly_score"]], [info["anomaly_detected"]], 0.0
        for _ in range(max_steps):
            obs, reward, terminated, truncated, info = env.step(policy(obs, info))
            scores.append(info["anomaly_score"])
            alarms.append(info["anomaly_detected"])
            ret += float(reward)
            if terminated or truncated:
                break
        first = int(np.argmax(alarms)) if any(alarms) else -1
        rows.append(
            {
                "seed": seed + k,
                "length": len(scores) - 1,
                "return": ret,
                "success": bool(info["is_success"]),
                "alarms": int(np.sum(alarms)),
                "first_alarm": first,
                "mean_score": float(np.mean(scores)),
                "max_score": float(np.max(scores)),
                "t_anomaly": int(info.get("t_anomaly", -1)),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", type=int, default=5, help="LIBERO-10 task index (5: the book task)")
    parser.add_argument("--timesteps", type=int, default=200_000, help="PPO's training budget (env steps)")
    parser.add_argument("--n-envs", type=int, default=2)
    parser.add_argument("--n-steps", type=int, default=512, help="PPO rollout length per sub-env")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--n-epochs", type=int, default=10)
    parser.add_argument("--max-episode-steps", type=int, default=300, help="training and evaluation horizon")
    parser.add_argument(
        "--penalty", type=float, default=0.01, help="lambda of lambda * relu(score - threshold)"
    )
    parser.add_argument("--max-penalty", type=float, default=1.0, help="cap of the penalty per step")
    parser.add_argument("--detector", default=None, help="checkpoint or run dir; default: fit Mahalanobis")
    parser.add_argument("--threshold", type=float, default=None, help="override the detector's threshold")
    parser.add_argument("--demos", type=int, default=3, help="expert demos for the default detector")
    parser.add_argument("--window", type=int, default=12, help="T for the default detector")
    parser.add_argument("--eval-episodes", type=int, default=4)
    parser.add_argument("--eval-anomaly", default=None, help="an anomaly for the evaluation episodes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--subproc", action="store_true", help="SubprocVecEnv (spawned) instead of DummyVecEnv"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (small nets on busy cores: 1)")
    parser.add_argument("--out", default="runs/sb3_ppo")
    args = parser.parse_args(argv)

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from rcnf_gym.wrappers import RCNFMonitorWrapper, SB3AnomalyPenalty, SB3Policy, SB3RCNFMonitor

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()

    # one scene for the demonstrations and the evaluation (no anomaly until a reset option picks one)
    eval_env = gym.make("rcnf_gym:LiberoAnomaly-v0", task=args.task, anomaly=None, terminate_on_success=False)
    if args.detector:
        from rcnf_gym.detectors import load
        from rcnf_gym.eval.evaluate import checkpoint_path

        detector, threshold = load(checkpoint_path(args.detector)), args.threshold
    else:
        detector, threshold = fit_detector(eval_env, args.task, args.demos, args.window, 1000 + args.seed)
        threshold = threshold if args.threshold is None else args.threshold
    print(
        f"detector {type(detector).__name__}, threshold {threshold if threshold is not None else 'calibrated'}"
    )

    fns = [partial(make_train_env, args.task, args.max_episode_steps)] * args.n_envs
    venv = SubprocVecEnv(fns, start_method="spawn") if args.subproc else DummyVecEnv(fns)
    venv.seed(args.seed)
    monitor = SB3RCNFMonitor(venv, detector, threshold=threshold)
    train_env = VecMonitor(SB3AnomalyPenalty(monitor, coef=args.penalty, max_penalty=args.max_penalty))
    model = PPO(
        "MultiInputPolicy",
        train_env,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    stats = train_stats_callback()
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, callback=stats)
    train_s = time.perf_counter() - t0
    train_env.close()
    model.save(out / "model.zip")
    train = {**stats.summary(), "timesteps": int(model.num_timesteps), "seconds": train_s}
    print(
        f"trained {train['timesteps']} steps in {train_s:.0f} s: {train['episodes']} episodes, "
        f"alarm rate {train['alarm_rate']:.3f}, mean score {train['mean_score']:.2f}, "
        f"mean penalty {train['mean_penalty']:.4f}"
    )

    env = RCNFMonitorWrapper(eval_env, detector, threshold=threshold)
    rows = evaluate(
        env, SB3Policy(model), args.eval_episodes, args.max_episode_steps, 2000 + args.seed, args.eval_anomaly
    )
    env.close()
    print("seed   length  return  success  alarms  first_alarm  mean_score  max_score")
    for r in rows:
        print(
            f"{r['seed']:<6} {r['length']:>6} {r['return']:>7.2f} {r['success']!s:>8} {r['alarms']:>7}"
            f" {r['first_alarm']:>12} {r['mean_score']:>11.2f} {r['max_score']:>10.2f}"
        )
    summary = {
        "episodes": len(rows),
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "alarms_per_episode": float(np.mean([r["alarms"] for r in rows])),
        "episodes_with_alarm": int(sum(r["alarms"] > 0 for r in rows)),
        "mean_score": float(np.mean([r["mean_score"] for r in rows])),
    }
    print(
        f"success rate {summary['success_rate']:.2f}, alarms per episode {summary['alarms_per_episode']:.1f}, "
        f"mean score {summary['mean_score']:.2f} ({time.perf_counter() - start:.0f} s in all)"
    )
    report = {
        "args": vars(args),
        "detector": type(detector).__name__,
        "threshold": threshold,
        "train": train,
        "eval": {"summary": summary, "episodes": rows},
    }
    (out / "eval.json").write_text(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()

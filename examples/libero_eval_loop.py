"""A LIBERO evaluation loop, written the way LIBERO's and OpenVLA's evaluation scripts are, with an
rcnf-gym monitor put around the env the loop builds itself.

The loop keeps its own ``OffScreenRenderEnv`` (cameras, resolution, init states from the LIBERO
benchmark); two lines change: the env is wrapped (``from_libero`` and a monitor), and ``step``
returns gymnasium's five values with ``info["anomaly_score"]``. A scripted expert stands in for the
VLA: it reads the same observation dictionary (a VLA would read ``obs["agentview_image"]``).

python examples/libero_eval_loop.py --detector runs/rcnf [--suite libero_10] [--task 5] [--episodes 2]
"""

from __future__ import annotations

import argparse
import os

import numpy as np


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--detector", required=True, help="a trained detector: its run folder or model.pt")
    parser.add_argument("--suite", default="libero_10")
    parser.add_argument("--task", type=int, default=5, help="task index within the suite")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--max-steps", type=int, default=520)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args(argv)

    from libero.libero import benchmark, get_libero_path
    from libero.libero.envs import OffScreenRenderEnv

    from rcnf_gym.detectors import load
    from rcnf_gym.envs import from_libero
    from rcnf_gym.experts import make_expert
    from rcnf_gym.wrappers import RCNFMonitorWrapper

    # --- as in LIBERO's evaluation scripts: the suite, the task, its init states, the env
    task_suite = benchmark.get_benchmark_dict()[args.suite]()
    task = task_suite.get_task(args.task)
    bddl = os.path.join(get_libero_path("bddl_files"), task.problem_folder, task.bddl_file)
    env = OffScreenRenderEnv(bddl_file_name=bddl, camera_heights=128, camera_widths=128)
    env.seed(args.seed)

    # --- the change: the monitor around the user's env
    monitored = RCNFMonitorWrapper(from_libero(env), load(args.detector))

    results = []
    for episode in range(args.episodes):
        obs, info = monitored.reset(seed=args.seed + episode, options={"init_state_id": episode})
        policy = make_expert(info["task_index"], seed=args.seed + episode)  # stands in for the VLA
        scores, first_alarm, done = [], None, False
        for t in range(args.max_steps):
            action = policy(obs, info)
            obs, reward, done, truncated, info = monitored.step(action)
            scores.append(info["anomaly_score"])
            if info["anomaly_detected"] and first_alarm is None:
                first_alarm = t
            if done or truncated or policy.done:
                break
        row = {
            "episode": episode,
            "success": bool(info["is_success"]),
            "steps": len(scores),
            "max_score": float(np.max(scores)),
            "threshold": float(info["anomaly_threshold"]),
            "first_alarm": first_alarm,
            "image": tuple(obs["agentview_image"].shape),
        }
        results.append(row)
        print(
            f"episode {episode}: success={row['success']} steps={row['steps']} max anomaly_score="
            f"{row['max_score']:.2f} (threshold {row['threshold']:.2f}) first alarm at {first_alarm}"
        )
    monitored.close()
    env.close()
    return results


if __name__ == "__main__":
    main()

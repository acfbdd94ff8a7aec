"""Roll the book-task expert out under the slippage anomaly and print when the book falls.

python examples/expert_under_slippage.py [--seed 0]
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import rcnf_gym  # noqa: F401  (registers the env ids)
from rcnf_gym.experts import make_expert


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    env = gym.make("LiberoAnomaly-Slippage-v0", task=5)
    expert = make_expert(5, seed=args.seed)
    obs, info = env.reset(seed=args.seed)
    for t in range(520):
        obs, reward, terminated, truncated, info = env.step(expert(obs, info))
        book_z = info["object_poses"]["black_book_1"][2]
        if t % 20 == 0 or info["anomaly_label"] and t == info["t_anomaly"]:
            print(f"t={t:3d} phase={expert.phase:9s} book z={book_z:.3f} label={info['anomaly_label']}")
        if terminated or truncated or expert.done:
            break
    print(f"t_anomaly={info['t_anomaly']}, success={info['is_success']}")
    env.close()


if __name__ == "__main__":
    main()

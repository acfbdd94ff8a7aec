"""A demonstrations file and a policy trained on it in about a second, for the policy tests."""

from __future__ import annotations

from pathlib import Path

from episode_files import write_demos

BOOK = "STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy"
MUGS = "KITCHEN_SCENE6_put_the_yellow_and_white_mug_in_the_microwave_and_close_it"
TINY = dict(hidden=16, depth=2, task_dim=4, chunk=4, execute=2, frames=2, gap=2)


def tiny_policy(tmp: Path, epochs: int = 2, tasks=(BOOK, MUGS), **config) -> Path:
    """Train a tiny policy on random demonstrations of real task names; returns its run folder."""
    from rcnf_gym.policies import PolicyConfig, PolicyTraining, train_policy

    demos = write_demos(tmp / "demos.h5", length=20, tasks=tasks)
    out = tmp / "policy"
    settings = TINY | config
    train_policy(
        demos,
        out,
        PolicyConfig(**settings),
        PolicyTraining(epochs=epochs, batch_size=32),
        progress=False,
        log=lambda s: None,
    )
    return out

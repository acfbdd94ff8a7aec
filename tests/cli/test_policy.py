"""``train-policy`` and ``build-benchmark --policy``: what they write, and what they refuse first."""

from __future__ import annotations

import json

import numpy as np
import pytest
from episode_files import write_benchmark, write_demos
from policy_files import BOOK, MUGS, tiny_policy

from rcnf_gym.cli import main
from rcnf_gym.errors import ConflictingOptionsError, DeviceError, WrongFileKindError

TINY_FLAGS = [
    "--hidden",
    "16",
    "--depth",
    "2",
    "--chunk",
    "4",
    "--execute",
    "2",
    "--epochs",
    "2",
    "--batch-size",
    "32",
]


def test_train_policy_writes_the_policy_and_its_settings(tmp_path, capsys):
    demos = write_demos(tmp_path / "demos.h5", length=20, tasks=(BOOK, MUGS))
    out = tmp_path / "policy"
    code = main(
        [
            "train-policy",
            "--data",
            str(demos),
            "--out",
            str(out),
            "--tasks",
            "5",
            "--val-episodes",
            "0",
            "--no-progress",
            *TINY_FLAGS,
        ]
    )
    assert code == 0
    settings = json.loads((out / "train_config.json").read_text())
    assert settings["tasks"] == [BOOK] and settings["config"]["chunk"] == 4
    assert (out / "policy.pt").is_file() and (out / "last.pt").is_file()
    assert "policy of 1 task(s)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("flags", "error", "message"),
    [
        (
            ["--tasks", "0"],
            ValueError,
            "no successful training episodes .* of tasks .*alphabet_soup.*it has training episodes of .*back_compartment",
        ),
        (["--execute", "8", "--chunk", "4"], ValueError, "execute=8 > chunk=4"),
        (["--device", "cuda"], DeviceError, "--device cuda"),
    ],
)
def test_train_policy_refuses_bad_input(tmp_path, flags, error, message):
    demos = write_demos(tmp_path / "demos.h5", length=10, tasks=(BOOK,))
    args = [
        "train-policy",
        "--data",
        str(demos),
        "--out",
        str(tmp_path / "p"),
        "--val-episodes",
        "0",
        "--no-progress",
    ]
    with pytest.raises(error, match=message):
        main([*args, *flags])


def test_train_policy_refuses_a_benchmark_as_demonstrations(tmp_path):
    bench = write_benchmark(tmp_path / "bench.h5")
    with pytest.raises(WrongFileKindError, match="benchmark file"):
        main(["train-policy", "--data", str(bench), "--out", str(tmp_path / "p")])


@pytest.fixture(scope="module")
def policy_run(tmp_path_factory):
    return tiny_policy(tmp_path_factory.mktemp("policy"))


@pytest.mark.parametrize(
    ("flags", "error", "message"),
    [
        (["--suite", "extended"], ConflictingOptionsError, "--suite applies without --policy"),
        (["--tasks", "0"], ValueError, "trained on tasks .* not task 0"),
        (["--num-points", "32"], ValueError, "trained on 64 points a frame; the env would give 32"),
    ],
)
def test_policy_benchmark_checks_before_any_episode(tmp_path, policy_run, flags, error, message):
    args = ["build-benchmark", "--policy", str(policy_run), "--tasks", "5", "--out", str(tmp_path / "r.h5")]
    with pytest.raises(error, match=message):
        main([*args, *flags] if "--tasks" not in flags else [*args[:4], *args[6:], *flags])


def test_calib_split_needs_a_policy(tmp_path):
    with pytest.raises(ConflictingOptionsError, match="--split calib applies with --policy only"):
        main(["build-benchmark", "--split", "calib", "--out", str(tmp_path / "b.h5")])


def test_a_missing_policy_says_how_to_make_one(tmp_path):
    with pytest.raises(FileNotFoundError, match="train-policy"):
        main(
            [
                "build-benchmark",
                "--policy",
                str(tmp_path / "none"),
                "--tasks",
                "5",
                "--out",
                str(tmp_path / "r.h5"),
            ]
        )


def test_the_policy_drives_a_real_libero_scene(book_env, policy_run):
    """On the real book scene: every action is in the env's action space, the episode policy sees
    the env's own observations, and it checks the env runs its task."""
    from rcnf_gym.policies import load_policy

    policy = load_policy(policy_run).for_task(5, seed=0)
    obs, info = book_env.reset(seed=0, options={"init_state_id": 0})
    for _ in range(12):
        action = policy(obs, info)
        assert book_env.action_space.contains(action)
        obs, _, _, _, info = book_env.step(action)
    assert np.isfinite(obs["robot_state"]).all() and not policy.done


@pytest.mark.slow
def test_policy_benchmark_records_real_rollouts_labelled_by_the_env(tmp_path, policy_run, capsys):
    """A real LIBERO rollout of the (untrained, so failing) policy: kept, labelled a failure by the
    env's own predicate, run to the task's horizon, in the benchmark layout."""
    import h5py

    from rcnf_gym.constants import HORIZON
    from rcnf_gym.data.episodes import episode_index, file_attrs

    out = tmp_path / "rollouts.h5"
    args = ["build-benchmark", "--policy", str(policy_run), "--tasks", "5", "--episodes", "1"]
    assert main([*args, "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    attrs = file_attrs(out)
    assert attrs["benchmark"] == "policy-rollouts" and attrs["benchmark_split"] == "test"
    ((name, episode),) = episode_index(out).items()
    assert episode["init_state_id"] == 40 and episode["success"] is False
    assert "policy not done after 520 steps" in episode["reason"]
    with h5py.File(out) as f:
        group = f["episodes"][name]
        assert len(group["actions"]) == HORIZON and not group["is_success"][()].any()
        assert "anomaly_label" not in group
    assert (
        "| 5: pick up the book and place it in the back compartment of the caddy | 0 | 1 | 0.00 |"
        in capsys.readouterr().out
    )


def test_a_policy_and_the_experts_do_not_share_a_file(tmp_path, policy_run):
    experts = write_demos(tmp_path / "experts.h5", length=10, tasks=(BOOK,))
    with pytest.raises(WrongFileKindError, match="the scripted experts' episodes"):
        main(
            ["collect", "--policy", str(policy_run), "--tasks", "5", "--episodes", "1", "--out", str(experts)]
        )
    policy_file = write_demos(
        tmp_path / "policy.h5", length=10, tasks=(BOOK,), attrs={"policy_sha256": "ab" * 32}
    )
    with pytest.raises(WrongFileKindError, match="a trained policy's episodes"):
        main(["collect", "--tasks", "5", "--episodes", "1", "--out", str(policy_file)])
    with pytest.raises(WrongFileKindError, match="rollouts of another policy"):
        main(
            [
                "collect",
                "--policy",
                str(policy_run),
                "--tasks",
                "5",
                "--episodes",
                "1",
                "--out",
                str(policy_file),
            ]
        )


def test_live_evaluation_checks_the_policy_first(tmp_path, policy_run):
    from episode_files import fit_mahalanobis

    det = fit_mahalanobis(tmp_path / "maha")
    args = [
        "evaluate",
        "--detectors",
        str(det.parent),
        "--out",
        str(tmp_path / "e"),
        "--policy",
        str(policy_run),
    ]
    with pytest.raises(ConflictingOptionsError, match="--policy applies with --live only"):
        main(args)
    with pytest.raises(ValueError, match="trained on tasks .* not task 0"):
        main([*args, "--live", "--tasks", "0"])
    with pytest.raises(ConflictingOptionsError, match="--wrong-task is driven by the variant tasks' experts"):
        main([*args, "--live", "--tasks", "5", "--wrong-task"])


@pytest.mark.slow
def test_the_live_runner_drives_the_book_scene_with_the_policy(tmp_path, policy_run):
    """``run_live`` with a :class:`PolicyFactory`: the policy acts in a real sub-env every step, every
    frame is scored, and its failed normal episode is left out with the reason."""
    from episode_files import fit_mahalanobis

    from rcnf_gym.data.collect import EpisodeJob
    from rcnf_gym.detectors import load
    from rcnf_gym.eval.live import run_live
    from rcnf_gym.policies import PolicyFactory

    detector = load(fit_mahalanobis(tmp_path / "maha", tasks=(BOOK,)))
    job = EpisodeJob(5, 40, 8_050_000)
    _, episodes = run_live(
        {"maha": detector},
        [job],
        num_envs=1,
        policy_factory=PolicyFactory(policy_run),
        max_steps=60,
        vectorization="sync",
        progress=False,
    )
    (episode,) = episodes
    assert episode.length == 60 and len(episode.scores["maha"]) == 60
    assert type(episode.policy).__name__ == "LearnedPolicy" and not episode.kept
    assert "policy not done after 60 steps" in episode.reason

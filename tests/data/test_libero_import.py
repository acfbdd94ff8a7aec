"""``import-demos``: LIBERO-layout files written from expert rollouts in the real scene, replayed
into the project's episodes with the very observations the rollouts saw."""

import json

import h5py
import numpy as np
import pytest
from libero_files import expert_rollouts, write_libero_file

from rcnf_gym.data.episodes import episode_index, iter_episodes
from rcnf_gym.data.libero_import import (
    LiberoFileError,
    import_libero_demos,
    import_splits,
    read_libero_header,
)

BOOK = 5


@pytest.fixture(scope="module")
def book_rollouts():
    return expert_rollouts(BOOK, init_states=(0, 1))


@pytest.fixture(scope="module")
def imported(book_rollouts, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("libero")
    full, cut = book_rollouts
    cut = {
        k: v[:60] for k, v in cut.items() if k in ("states", "actions", "robot_state")
    }  # stops short of success
    cut["model_file"] = book_rollouts[1]["model_file"]
    source = write_libero_file(tmp / "book_demo.hdf5", BOOK, [full, cut])
    out = tmp / "demos.h5"
    report = import_libero_demos([source], out, progress=False)
    return source, out, report


def test_replay_reproduces_the_rollout_s_observations_exactly(book_rollouts, imported):
    source, out, report = imported
    ((name, episode),) = list(iter_episodes(out))
    original = book_rollouts[0]
    for key in ("robot_state", "points", "object_poses", "actions", "states"):
        assert np.array_equal(episode[key], np.asarray(original[key], dtype=episode[key].dtype)), key
    attrs = episode["attrs"]
    assert attrs["success"] and attrs["task_name"].startswith("STUDY_SCENE1") and attrs["init_state_id"] == 0
    assert attrs["expert_params"] == {"source": "libero", "file": "book_demo.hdf5", "demo": "demo_0"}


def test_a_demonstration_libero_refuses_is_reported_not_kept(imported):
    source, out, report = imported
    assert report["jobs"] == 2 and report["kept"] == 1 and len(report["failures"]) == 1
    assert "demo_1: LIBERO's success check is false" in report["failures"][0]["reason"]
    assert json.loads(out.with_name(out.name + ".failures.json").read_text())[0]["init_state_id"] == 1


def test_a_second_run_resumes_and_redoes_nothing(imported):
    source, out, report = imported
    again = import_libero_demos([source], out, progress=False)
    assert again["ran"] == 0 and again["kept"] == 1


def test_splits_follow_a_seeded_rule():
    splits = import_splits(range(50), split_seed=0)
    assert splits == import_splits(range(50), split_seed=0) != import_splits(range(50), split_seed=1)
    assert [sum(s == name for s in splits.values()) for name in ("train", "val", "calib1", "calib2")] == [
        37,
        5,
        4,
        4,
    ]


def test_the_task_comes_from_the_bddl_path_or_the_instruction(imported, tmp_path):
    source, out, report = imported
    task, demos, _ = read_libero_header(source)
    assert task.index == BOOK and demos == ["demo_0", "demo_1"]
    with h5py.File(source, "r") as f, h5py.File(tmp_path / "moved.hdf5", "w") as g:
        f.copy("data", g)
        g["data"].attrs["bddl_file_name"] = "/elsewhere/my_copy.bddl"  # only the instruction is left
    assert read_libero_header(tmp_path / "moved.hdf5")[0].index == BOOK


def _edited(source, tmp_path, edit):
    path = tmp_path / "edited.hdf5"
    with h5py.File(source, "r") as f, h5py.File(path, "w") as g:
        f.copy("data", g)
        edit(g)
    return path


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda g: g.move("data", "episodes"), "no 'data' group; expected LIBERO's layout"),
        (lambda g: g["data"].__delitem__("demo_0/actions"), "data/demo_0 has no 'actions'"),
        (
            lambda g: (
                g["data"].attrs.__setitem__("bddl_file_name", "x/cook_dinner.bddl")
                or g["data"].attrs.__setitem__(
                    "problem_info", json.dumps({"language_instruction": "cook dinner"})
                )
            ),
            "is no task of LIBERO's suites",
        ),
        (
            lambda g: g["data"].attrs.__setitem__(
                "env_args", json.dumps({"env_kwargs": {"controller_configs": {"type": "JOINT_VELOCITY"}}})
            ),
            "controller 'JOINT_VELOCITY'; expected OSC_POSE",
        ),
    ],
)
def test_files_not_in_libero_s_layout_are_refused_by_name(imported, tmp_path, edit, match):
    source, *_ = imported
    with pytest.raises(LiberoFileError, match=match):
        read_libero_header(_edited(source, tmp_path, edit))


def test_a_demonstration_of_another_scene_is_refused(imported, tmp_path):
    source, *_ = imported

    def other_scene(g):
        states = g["data/demo_0/states"][()]
        del g["data/demo_0/states"]
        g["data/demo_0"].create_dataset("states", data=states[:, :-3])

    with pytest.raises(LiberoFileError, match="demo_0: its states have .* entries a step; the STUDY_SCENE1"):
        import_libero_demos([_edited(source, tmp_path, other_scene)], tmp_path / "o.h5", progress=False)
    bddl = "(:fixtures main_table - table) (:objects black_book_1 - black_book  a_mug_1 - mug)"
    with pytest.raises(LiberoFileError, match="declares objects .*a_mug_1"):
        import_libero_demos(
            [_edited(source, tmp_path, lambda g: g["data"].attrs.__setitem__("bddl_file_content", bddl))],
            tmp_path / "b.h5",
            progress=False,
        )
    assert not (tmp_path / "o.h5").exists() and not (tmp_path / "b.h5").exists()


def test_imported_demonstrations_train_a_detector_through_the_cli(imported, tmp_path):
    from rcnf_gym.cli import main

    source, *_ = imported
    out = tmp_path / "human.h5"
    assert main(["import-demos", str(source), "--out", str(out), "--no-progress"]) == 0
    assert {a["split"] for a in episode_index(out).values()} == {"train"}
    assert (
        main(
            [
                "train",
                "--kind",
                "mahalanobis",
                "--data",
                str(out),
                "--out",
                str(tmp_path / "run"),
                "--no-progress",
            ]
        )
        == 0
    )
    assert (tmp_path / "run" / "model.pt").is_file()

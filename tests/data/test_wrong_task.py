"""Wrong-task rollouts: job lists, the shadow expert's parting step, and one real rollout."""

from collections import Counter

import h5py
import numpy as np
import pytest

from rcnf_gym.data.benchmark import benchmark_jobs
from rcnf_gym.data.collect import SPLITS, collect, demo_jobs
from rcnf_gym.data.episodes import iter_episodes
from rcnf_gym.data.wrong_task import VARIANT_OF, WRONG_TASK, ShadowedExpert, wrong_task_jobs


def test_jobs_cover_every_wrong_compartment_on_held_out_states_with_seeds_of_their_own():
    jobs = wrong_task_jobs(episodes=3)
    wrong = [j for j in jobs if j.anomaly == WRONG_TASK]
    assert len(wrong) == 9 and len(jobs) == 18 and {j.task_index for j in jobs} == {5}
    assert Counter(dict(j.anomaly_kwargs)["compartment"] for j in wrong) == {
        "front": 3,
        "left": 3,
        "right": 3,
    }
    assert {j.init_state_id for j in jobs} <= set(SPLITS["test"])
    assert {j.init_state_id for j in wrong_task_jobs(2, split="val")} <= set(SPLITS["val"])
    others = benchmark_jobs(range(14), 10) + benchmark_jobs(range(14), 6, "val") + demo_jobs(range(14), 50)
    seeds = {j.seed for j in jobs} | {j.seed for j in wrong_task_jobs(10, split="val")}
    assert not seeds & {j.seed for j in others}
    assert len({j.name for j in jobs}) == len(jobs)


@pytest.mark.parametrize(
    "kwargs, match", [({"episodes": 0}, "episodes=0"), ({"split": "train"}, "split='train'")]
)
def test_jobs_refuse_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        wrong_task_jobs(**kwargs)


class _Scripted:
    """A stand-in expert that plays a fixed list of actions."""

    def __init__(self, actions):
        self.actions, self.t = actions, 0
        self.done, self.phase, self.params = False, "approach", {"speed": 1.0}

    def reset(self, seed=None):
        self.t = 0

    def __call__(self, obs, info):
        self.t += 1
        return np.full(7, self.actions[self.t - 1], np.float32)


def test_the_shadow_marks_the_first_step_where_the_actions_differ_and_the_actual_expert_acts():
    expert = ShadowedExpert(_Scripted([0, 0, 0, 1, 1]), _Scripted([0, 0, 0, 0, 0]))
    expert.reset(3)
    acted = [float(expert({}, {})[0]) for _ in range(5)]
    assert acted == [0, 0, 0, 1, 1] and expert.t_part == 3
    expert.reset(3)
    assert expert.t_part == -1
    same = ShadowedExpert(_Scripted([2] * 4), _Scripted([2] * 4))
    [same({}, {}) for _ in range(4)]
    assert same.t_part == -1


def test_a_wrong_task_rollout_parts_at_transport_and_puts_the_book_in_the_wrong_compartment(tmp_path):
    job = next(j for j in wrong_task_jobs(1) if dict(j.anomaly_kwargs).get("compartment") == "front")
    out = tmp_path / "wrong.h5"
    report = collect([job], out, workers=1, progress=False)
    assert not report["failures"], report["failures"]
    (_, episode), *_ = iter_episodes(out)
    attrs, params = episode["attrs"], episode["attrs"]["anomaly_params"]
    t = attrs["t_anomaly"]
    assert attrs["anomaly_type"] == WRONG_TASK and 0 < t < len(episode["actions"])
    assert params["phase_at_parting"] == "transport" and params["expert_task"] == VARIANT_OF["front"]
    assert not episode["anomaly_label"][:t].any() and episode["anomaly_label"][t:].all()
    # physically: the book ends in the front compartment, and the book task's own check says failure
    assert params["book_in_wrong_compartment"] is True
    assert attrs["success"] is False and not episode["is_success"][-1]
    # the paths part after the book is lifted, as the back-compartment expert lifts it too
    book = list(episode["object_names"]).index("black_book_1")
    book_heights = np.asarray(episode["object_poses"])[:, book, 2]
    assert book_heights[t] > book_heights[0] + 0.05  # the book was lifted before the paths parted


def test_build_benchmark_keeps_wrong_task_rollouts_out_of_the_benchmark_file(tmp_path):
    from rcnf_gym.cli import main
    from rcnf_gym.errors import ConflictingOptionsError, WrongFileKindError

    out = tmp_path / "bench.h5"
    with h5py.File(out, "w") as f:
        f.attrs["benchmark"] = "LIBERO-Anomaly-10"
    with pytest.raises(WrongFileKindError, match="holds 'LIBERO-Anomaly-10' episodes, expected .*wrong-task"):
        main(["build-benchmark", "--wrong-task", "--episodes", "1", "--out", str(out)])
    with pytest.raises(ConflictingOptionsError, match="book task .5. only.*'3'"):
        main(["build-benchmark", "--wrong-task", "--tasks", "3", "--out", str(tmp_path / "w.h5")])

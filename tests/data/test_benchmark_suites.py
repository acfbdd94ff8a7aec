"""The two suites: the extended one holds the paper one's jobs and adds each family where it applies."""

from collections import Counter

import h5py
import pytest

from rcnf_gym.anomalies import anomaly_class
from rcnf_gym.data.benchmark import EXTENDED_ANOMALIES, benchmark_jobs, task_anomalies
from rcnf_gym.envs.tasks import task_by_index


def test_the_extended_suite_is_the_paper_suite_and_each_family_where_it_applies():
    paper, extended = benchmark_jobs(range(10), 2), benchmark_jobs(range(10), 2, suite="extended")
    assert {j.name for j in paper} < {j.name for j in extended}  # same jobs, same seeds
    extra = [j for j in extended if j.name not in {p.name for p in paper}]
    assert {j.anomaly for j in extra} == set(EXTENDED_ANOMALIES)  # no extra normal episodes
    for task in range(10):
        fits = {a for a in EXTENDED_ANOMALIES if anomaly_class(a).applies_to(task_by_index(task))}
        assert {j.anomaly for j in extra if j.task_index == task} == fits
    assert Counter(j.task_index for j in extra if j.anomaly == "fixture_change") == {2: 2, 3: 2, 8: 2, 9: 2}
    assert len({j.seed for j in extended}) == len(extended)
    val = benchmark_jobs(range(10), 2, split="val", suite="extended")
    assert not {j.seed for j in val} & {j.seed for j in extended}
    assert [a for a, _ in task_anomalies(13, "extended")] == [
        "gripper_open",
        "slippage",
        "misplace",
        "freeze",
        "push",
        "relocate",
    ]


def test_named_anomalies_run_where_they_apply_with_as_many_normals():
    jobs = benchmark_jobs([3, 5], 1, anomalies=["fixture_change", "spatial_misalignment"])
    assert Counter((j.task_index, j.anomaly) for j in jobs) == {
        (3, "fixture_change"): 1,
        (3, ""): 1,
        (5, "spatial_misalignment"): 3,
        (5, ""): 3,
    }
    with pytest.raises(ValueError, match="suite='mixed'; expected one of"):
        benchmark_jobs([5], 1, suite="mixed")


def test_a_file_of_one_suite_refuses_another_but_a_paper_file_grows_into_the_extended(tmp_path):
    from rcnf_gym.data.episodes import check_append_compatible
    from rcnf_gym.errors import WrongFileKindError

    out = tmp_path / "bench.h5"
    with h5py.File(out, "w") as f:
        f.attrs["benchmark"], f.attrs["benchmark_suite"] = "LIBERO-Anomaly-10", "extended"
    with pytest.raises(
        WrongFileKindError, match="holds the 'extended' suite's episodes, expected the 'paper'"
    ):
        check_append_compatible(out, kind="LIBERO-Anomaly-10", split="test", suite="paper")
    with h5py.File(out, "a") as f:
        f.attrs["benchmark_suite"] = "paper"
    check_append_compatible(out, kind="LIBERO-Anomaly-10", split="test", suite="extended")  # no error

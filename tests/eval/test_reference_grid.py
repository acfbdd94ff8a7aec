"""``reference_grid``: the validation episodes scored from the base detector's cached scores (the
base never scores them again), one row per setting, the best one returned calibrated."""

from __future__ import annotations

import pytest
from episode_files import fit_mahalanobis, write_benchmark, write_demos

import rcnf_gym.eval.offline as offline
from rcnf_gym.errors import WrongFileKindError
from rcnf_gym.eval.evaluate import evaluate
from rcnf_gym.eval.reference_grid import reference_grid


def test_the_grid_reads_the_base_scores_from_the_cache(tmp_path, monkeypatch):
    demos = write_demos(tmp_path / "demos.h5")
    val = write_benchmark(tmp_path / "val.h5", attrs={"benchmark_split": "val"}, n=6, jump=0.1)
    base = fit_mahalanobis(tmp_path / "maha").parent
    evaluate(val, [base], tmp_path / "val_eval", progress=False)

    def no_scoring(*args, **kwargs):
        raise AssertionError("the base detector scored a validation episode again")

    monkeypatch.setattr(offline, "score_episode", no_scoring)
    lines = []
    grid = reference_grid(
        base, demos, val, tmp_path / "val_eval", ks=(1, 3), reaches=(None,), log=lines.append
    )
    assert [(r.k, r.reach) for r in grid.rows] == [(None, None), (1, None), (3, None)]
    assert [line.split(":")[0] for line in lines] == ["base", "k=1 reach=None", "k=3 reach=None"]
    best = max(grid.rows[1:], key=lambda r: r.figure)
    assert (grid.best.k, grid.best.reach) == (best.k, best.reach) and grid.best_row is best
    assert grid.best.thresholds and grid.best.calibration["selected_on"]["value"] == best.figure
    with pytest.raises(WrongFileKindError, match="a benchmark of the test split"):
        reference_grid(base, demos, write_benchmark(tmp_path / "test.h5"), tmp_path / "val_eval")


def test_a_detector_of_some_tasks_is_compared_on_their_episodes(tmp_path):
    import json

    from rcnf_gym.envs.tasks import task_by_index
    from rcnf_gym.eval.reference_grid import write_grid

    kitchen, book = task_by_index(2).name, task_by_index(5).name
    demos = write_demos(tmp_path / "demos.h5", tasks=(book,))
    val = write_benchmark(tmp_path / "val.h5", attrs={"benchmark_split": "val"}, tasks=(kitchen, book))
    base = fit_mahalanobis(tmp_path / "maha", tasks=(book,)).parent  # knows the book task only
    evaluate(val, [base], tmp_path / "val_eval", progress=False, tasks=[book])  # its scores of those
    grid = reference_grid(base, demos, val, tmp_path / "val_eval", ks=(2,))
    assert grid.tasks == [book]
    assert all(set(r.results["slippage"]["per_task"]) == {book} for r in grid.rows)
    assert grid.rows[0].results["slippage"]["episodes"] == 2  # the book task's 2 of the file's 4
    md, js = write_grid(grid, tmp_path / "out")
    assert f"tasks {book} only" in md.read_text() and json.loads(js.read_text())["tasks"] == [book]

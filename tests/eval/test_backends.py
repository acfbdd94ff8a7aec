"""``evaluate --backend``: local worker processes and a real local Ray instance give the same
scores, tables and files as scoring in this process."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from backend_standins import counting_policy, noisy_jump_env, small_rcnf, write_benchmark
from monitor_standins import StepDetector

from rcnf_gym.data.collect import EpisodeJob
from rcnf_gym.eval.backends import LocalBackend, RayBackend, make_backend
from rcnf_gym.eval.evaluate import evaluate
from rcnf_gym.eval.live import evaluate_live, run_live
from rcnf_gym.eval.offline import distributed_scores, score_benchmark

SUPPORT = str(Path(__file__).parents[1] / "support")


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """A small benchmark (8 episodes, two tasks, half with slippage) and two real detectors."""
    root = tmp_path_factory.mktemp("bench")
    names = write_benchmark(root / "bench.h5")
    small_rcnf(seed=0).save(root / "rcnf" / "model.pt")
    small_rcnf(seed=1).save(root / "rcnf_b" / "model.pt")
    return root, names


@pytest.fixture(scope="module")
def ray_backend():
    """One local Ray instance (2 CPUs, no dashboard) for the module; its workers import the test
    support modules through PYTHONPATH, as cluster nodes would import an installed package."""
    import ray

    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (SUPPORT, old) if p)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        backend = make_backend("ray", workers=2)
        assert isinstance(backend, RayBackend) and backend.workers == 2
        yield backend
        backend.close()  # ray was initialised by the fixture: close leaves it running
        assert ray.is_initialized()
    finally:
        ray.shutdown()
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old


def _outputs(out: Path) -> dict:
    """What an evaluation leaves behind that must not depend on the backend."""
    (cache,) = (out / "scores").glob("rcnf-*.npz")
    with np.load(cache) as data:
        scores = {k: data[k] for k in data.files}
    return {
        "md": (out / "results.md").read_text(),
        "json": json.loads((out / "results.json").read_text()),
        "cache_name": cache.name,
        "scores": scores,
    }


def _same_outputs(a: Path, b: Path) -> None:
    x, y = _outputs(a), _outputs(b)
    assert x["md"] == y["md"] and x["json"] == y["json"] and x["cache_name"] == y["cache_name"]
    assert sorted(x["scores"]) == sorted(y["scores"])
    for name in x["scores"]:
        np.testing.assert_array_equal(x["scores"][name], y["scores"][name])


# ----------------------------------------------------------------------------- choosing a backend
def test_the_docstring_examples_run():
    import doctest

    import rcnf_gym.eval.backends as backends

    result = doctest.testmod(backends)
    assert result.attempted >= 4 and result.failed == 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"name": "dask"}, "backend='dask'; expected one of 'local', 'ray'"),
        ({"name": "local", "workers": 0}, "workers=0; expected an integer of at least 1"),
        ({"name": "local", "address": "auto"}, "address='auto' is for the ray backend"),
        ({"name": "ray", "workers": -2}, "workers=-2"),
    ],
)
def test_bad_backend_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_backend(**kwargs)


def test_a_missing_ray_names_the_fix(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'rcnf-gym\[ray\]'"):
        make_backend("ray")


def test_cli_evaluate_backend_flags(monkeypatch, tmp_path, capsys):
    import importlib

    evaluate_module = importlib.import_module(
        "rcnf_gym.eval.evaluate"
    )  # (rcnf_gym.eval.evaluate: the function)
    from rcnf_gym.cli import main

    with pytest.raises(SystemExit):
        main(["evaluate", "--backend", "dask", "--detectors", "runs/a"])
    assert "invalid choice: 'dask' (choose from 'local', 'ray')" in capsys.readouterr().err

    seen = {}

    def fake(benchmark, detectors, out_dir, backend=None, chunk_size=None, unverified=False):
        seen.update(backend=backend, chunk_size=chunk_size)
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "results.md").write_text("table\n")
        return {}

    monkeypatch.setattr(evaluate_module, "evaluate", fake)
    argv = ["evaluate", "--detectors", "runs/a", "--out", str(tmp_path)]
    assert main([*argv, "--backend", "local", "--workers", "2", "--chunk-size", "5"]) == 0
    assert isinstance(seen["backend"], LocalBackend) and seen["backend"].workers == 2
    assert seen["chunk_size"] == 5 and seen["backend"]._pool is None  # closed after the run
    assert main(argv) == 0 and seen["backend"].workers == 2  # the default of every --workers
    assert main([*argv, "--workers", "1"]) == 0 and seen["backend"].in_process  # 1: this process
    with pytest.raises(ValueError, match="--ray-address applies with --backend ray only"):
        main([*argv, "--ray-address", "auto"])


def test_a_detector_travels_as_its_checkpoint_bytes(bench):
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.base import CheckpointError, from_bytes

    root, _ = bench
    detector = load(root / "rcnf" / "model.pt")
    copy = from_bytes(detector.to_bytes())
    assert copy.thresholds == detector.thresholds and type(copy) is type(detector)
    batch = {"points": np.zeros((2, 6, 64, 2), np.float32), "robot_state": np.zeros((2, 6, 16), np.float32)}
    batch["task"] = ["TASK_A", "TASK_B"]
    np.testing.assert_array_equal(copy.score(batch), detector.score(batch))
    with pytest.raises(CheckpointError, match="not a readable detector checkpoint"):
        from_bytes(b"not a checkpoint")


def test_units_that_do_not_pickle_are_refused_with_the_fix():
    with LocalBackend(2) as backend, pytest.raises(ValueError, match="need picklable work"):
        backend.map(len, [[1]], shared=lambda: None)


# ----------------------------------------------------------------------------- local workers
def test_local_workers_give_the_same_scores_and_files(bench, tmp_path):
    root, names = bench
    detector = small_rcnf(seed=0)
    here = {e.name: e.scores for e in score_benchmark(detector, root / "bench.h5")}
    with LocalBackend(2) as backend:
        shipped = distributed_scores(detector, root / "bench.h5", backend, chunk_size=3)
        some = distributed_scores(detector, root / "bench.h5", backend, names=names[5:1:-1])
        evaluate(root / "bench.h5", [root / "rcnf"], tmp_path / "two", progress=False, backend=backend)
    assert list(shipped) == names  # the benchmark's order, whatever finished first
    assert list(some) == names[5:1:-1]  # only those asked for, in that order
    for name in some:
        np.testing.assert_array_equal(some[name], here[name])
    for name in names:
        np.testing.assert_array_equal(shipped[name], here[name])
    one = evaluate(root / "bench.h5", [root / "rcnf"], tmp_path / "one", progress=False)
    assert one["rcnf"]["slippage"]["auc"] > 0.5  # the jump shows: a table worth comparing
    _same_outputs(tmp_path / "one", tmp_path / "two")


# ----------------------------------------------------------------------------- ray
def test_ray_gives_the_same_table_as_local(bench, ray_backend, tmp_path):
    root, names = bench
    detectors = [root / "rcnf", root / "rcnf_b"]
    local = evaluate(root / "bench.h5", detectors, tmp_path / "local", progress=False)
    ray = evaluate(
        root / "bench.h5", detectors, tmp_path / "ray", progress=False, backend=ray_backend, chunk_size=2
    )
    np.testing.assert_equal(ray, local)
    _same_outputs(tmp_path / "local", tmp_path / "ray")
    assert "rcnf_b" in (tmp_path / "ray" / "results.md").read_text()  # both, in the Table 2 layout too


def test_ray_scores_every_episode_in_benchmark_order(bench, ray_backend):
    root, names = bench
    detector = small_rcnf(seed=1)
    got = distributed_scores(detector, root / "bench.h5", ray_backend)  # default chunks: 1 episode
    assert list(got) == names
    for e in score_benchmark(detector, root / "bench.h5"):
        np.testing.assert_array_equal(got[e.name], e.scores)


def test_an_error_on_a_ray_worker_reaches_the_caller(ray_backend, tmp_path):
    with pytest.raises(Exception, match="no episode file at"):
        distributed_scores(StepDetector(), tmp_path / "missing.h5", ray_backend)


def test_live_rollouts_on_ray_and_on_local_workers_equal_the_local_ones(ray_backend, tmp_path):
    """Two tasks of stand-in rollouts (seeded noise, episodes of different lengths), scored live by
    a real RC-NF and a stand-in: on Ray and on 2 local workers (a task per unit) exactly as one
    task after another in this process, down to every file written."""
    detectors = {"rcnf": small_rcnf(num_points=4, window=4), "step": StepDetector()}
    jobs = [EpisodeJob(task, 0, 10 * task + k) for k in range(3) for task in (0, 1)]
    kwargs = dict(num_envs=2, policy_factory=counting_policy, max_steps=30, env_factory=noisy_jump_env)
    kwargs.update(vectorization="sync", progress=False)
    here, here_records = run_live(detectors, jobs, **kwargs)
    assert len({len(e.scores) for e in here["rcnf"]}) > 1  # episodes differ in length
    with LocalBackend(2) as pool:
        results = {"local": evaluate_live(detectors, tmp_path / "local", jobs=jobs, **kwargs)}
        results["pool"] = evaluate_live(detectors, tmp_path / "pool", jobs=jobs, backend=pool, **kwargs)
    results["ray"] = evaluate_live(detectors, tmp_path / "ray", jobs=jobs, backend=ray_backend, **kwargs)
    ray_scored, ray_records = run_live(detectors, jobs, backend=ray_backend, **kwargs)
    assert [r.summary() for r in ray_records] == [r.summary() for r in here_records]
    for name in detectors:
        assert [e.name for e in ray_scored[name]] == [j.name for j in jobs]
        for a, b in zip(here[name], ray_scored[name], strict=True):
            np.testing.assert_array_equal(a.scores, b.scores)
            np.testing.assert_array_equal(a.labels, b.labels)
            np.testing.assert_array_equal(a.threshold, b.threshold)
    np.testing.assert_equal(results["ray"], results["local"])
    np.testing.assert_equal(results["pool"], results["local"])
    for other in ("pool", "ray"):
        for file in ("results.md", "results.json", "live_episodes.json"):
            assert (tmp_path / other / file).read_text() == (tmp_path / "local" / file).read_text()


@pytest.mark.slow
def test_live_book_task_on_ray_equals_local(ray_backend, tmp_path):
    """Real LIBERO book-task rollouts (scripted expert, two anomalies and a normal episode) in
    spawned sub-envs: on a Ray worker as in this process (about a minute on 2 cores)."""
    from rcnf_gym.data.benchmark import benchmark_jobs

    jobs = benchmark_jobs([5], episodes=1)
    picked = [jobs[0], jobs[1], jobs[5]]
    detectors = {"step": StepDetector()}
    kwargs = dict(jobs=picked, num_envs=1, threshold=1.0, progress=False)
    local = evaluate_live(detectors, tmp_path / "local", **kwargs)
    ray = evaluate_live(detectors, tmp_path / "ray", backend=ray_backend, **kwargs)
    np.testing.assert_equal(ray, local)
    assert sorted(local["step"]) == ["average", "gripper_open", "slippage"]  # all three kept
    for file in ("results.md", "results.json", "live_episodes.json"):
        assert (tmp_path / "ray" / file).read_text() == (tmp_path / "local" / file).read_text()

"""Upper_T = mu_T + Q_{1-alpha}(D_T), checked by hand."""

from __future__ import annotations

import numpy as np
import pytest

from rcnf_gym.detectors.calibration import conformal_quantile, task_thresholds


def test_conformal_quantile_by_hand():
    values = [5.0, 1.0, 4.0, 2.0, 3.0, 9.0, 7.0, 8.0, 6.0, 10.0]  # sorted: 1..10
    assert conformal_quantile(values, 0.5) == 6.0  # ceil(11 * 0.5) = 6th
    assert conformal_quantile(values, 0.8) == 9.0  # ceil(8.8) = 9th
    assert conformal_quantile(values, 0.1) == 2.0  # ceil(1.1) = 2nd
    with pytest.warns(UserWarning, match="using the largest value"):
        assert conformal_quantile(values, 0.95) == 10.0  # ceil(10.45) = 11 > 10
    nineteen = np.arange(1.0, 20.0)
    assert conformal_quantile(nineteen, 0.95) == 19.0  # ceil(20 * 0.95) = 19, no float slip to 20


def test_task_thresholds_by_hand():
    s1 = [1.0, 2.0, 3.0, 10.0, 20.0]
    t1 = ["a", "a", "a", "b", "b"]  # mu_a = 2, mu_b = 15
    s2 = [2.5, 1.0, 4.0, 3.0, 14.0, 18.0, 15.0]
    t2 = ["a", "a", "a", "a", "b", "b", "b"]
    # a: deviations 0.5, -1, 2, 1 -> sorted -1, 0.5, 1, 2; alpha 0.25: ceil(5 * 0.75) = 4th = 2 -> 4
    # b: deviations -1, 3, 0 -> sorted -1, 0, 3; alpha 0.25: ceil(4 * 0.75) = 3rd = 3 -> 18
    assert task_thresholds(s1, t1, s2, t2, alpha=0.25) == {"a": 4.0, "b": 18.0}
    # alpha 0.5: a: ceil(2.5) = 3rd = 1 -> 3; b: ceil(2) = 2nd = 0 -> 15
    assert task_thresholds(s1, t1, s2, t2, alpha=0.5) == {"a": 3.0, "b": 15.0}


def test_deviations_are_signed_so_low_scores_do_not_raise_the_threshold():
    th = task_thresholds([0.0] * 4, ["a"] * 4, [-50.0, -40.0, 0.0, 1.0], ["a"] * 4, alpha=0.2)
    assert th == {"a": 1.0}


def test_every_task_needs_both_splits():
    with pytest.raises(ValueError, match=r"only in S1: \['b'\], only in S2: \[\]"):
        task_thresholds([1.0, 2.0], ["a", "b"], [1.0], ["a"])
    with pytest.raises(ValueError, match="alpha must be in"):
        task_thresholds([1.0], ["a"], [1.0], ["a"], alpha=1.5)
    with pytest.raises(ValueError, match="differ in length"):
        task_thresholds([1.0, 2.0], ["a"], [1.0], ["a"])
    with pytest.raises(ValueError, match="finite"):
        conformal_quantile([1.0, np.nan], 0.5)


def test_per_episode_deviations_are_each_episodes_largest():
    s1, t1 = [0.0, 2.0], ["a", "a"]  # mu = 1
    s2 = [1.5, 4.0, 0.0, 2.0, 3.0, 1.0]
    e2 = [0, 0, 1, 1, 2, 2]  # episode maxima 4, 2, 3 -> deviations 3, 1, 2
    # alpha 0.5: ceil(4 * 0.5) = 2nd smallest of 1, 2, 3 = 2 -> 3
    assert task_thresholds(s1, t1, s2, ["a"] * 6, alpha=0.5, episodes_s2=e2) == {"a": 3.0}
    # per window the six deviations 0.5, 3, -1, 1, 2, 0: ceil(7 * 0.5) = 4th = 1 -> 2
    assert task_thresholds(s1, t1, s2, ["a"] * 6, alpha=0.5) == {"a": 2.0}
    with pytest.raises(ValueError, match="one episode id per S2 score"):
        task_thresholds(s1, t1, s2, ["a"] * 6, episodes_s2=[0, 1])


def test_episode_level_bounds_normal_episodes_with_an_alarm():
    """With 300 frames an episode, a window-level threshold alarms on nearly every normal episode."""
    rng = np.random.default_rng(0)
    frames, alpha = 300, 0.05
    s1 = rng.normal(size=(20, frames))
    s2 = rng.normal(size=(39, frames))  # ceil(40 * 0.95) = 38th of 39 episode maxima
    fresh = rng.normal(size=(400, frames))
    t1, t2 = ["a"] * s1.size, ["a"] * s2.size
    ids = np.repeat(np.arange(39), frames)
    per_episode = task_thresholds(s1.ravel(), t1, s2.ravel(), t2, alpha, episodes_s2=ids)["a"]
    per_window = task_thresholds(s1.ravel(), t1, s2.ravel(), t2, alpha)["a"]
    alarmed = lambda th: float(np.mean((fresh > th).any(axis=1)))  # noqa: E731
    assert alarmed(per_episode) <= 2 * alpha
    assert alarmed(per_window) > 0.99
    assert np.mean(fresh > per_window) == pytest.approx(alpha, abs=0.01)

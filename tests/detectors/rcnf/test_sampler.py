"""BalancedHardSampler and its per-window weights."""

from __future__ import annotations

import numpy as np
import pytest

from rcnf_gym.detectors.rcnf.sampler import BalancedHardSampler, balanced_hard_weights


def test_crowded_easy_windows_lose_weight_and_rare_hard_ones_gain():
    rng = np.random.default_rng(0)
    scores = np.concatenate([rng.normal(0, 0.05, 900), rng.uniform(1, 3, 100)])  # 900 near-duplicates
    w = balanced_hard_weights(scores, ["a"] * 1000)
    assert w.sum() == pytest.approx(1.0)
    assert w[:900].sum() < 0.5  # was 0.9 under uniform sampling
    assert w[900:].mean() > 3 * w[:900].mean()


def test_each_task_keeps_its_share_and_the_ratio_is_capped():
    scores = np.r_[np.zeros(300), 5.0, np.linspace(0, 1, 100)]
    tasks = ["a"] * 301 + ["b"] * 100
    w = balanced_hard_weights(scores, tasks, n_bins=10, max_ratio=4.0)
    assert w[:301].sum() == pytest.approx(301 / 401)
    assert w[:301].max() / w[:301].min() <= 4.0 + 1e-9


def test_constant_scores_give_uniform_weights():
    np.testing.assert_allclose(balanced_hard_weights(np.ones(7), ["a"] * 7), np.full(7, 1 / 7))


def test_bad_inputs():
    with pytest.raises(ValueError, match="equally long"):
        balanced_hard_weights([1.0, 2.0], ["a"])
    with pytest.raises(ValueError, match="finite"):
        balanced_hard_weights([1.0, np.inf], ["a", "a"])


def test_sampler_is_deterministic_per_epoch_and_follows_the_weights():
    weights = np.array([0.7, 0.2, 0.1, 0.0])
    s = BalancedHardSampler(weights, num_samples=20_000, seed=3)
    s.set_epoch(1)
    first = list(s)
    assert len(first) == len(s) == 20_000
    assert first == list(s)
    s.set_epoch(2)
    assert first != list(s)
    freq = np.bincount(first, minlength=4) / len(first)
    np.testing.assert_allclose(freq, weights, atol=0.02)
    assert freq[3] == 0.0

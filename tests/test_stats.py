"""The intervals and tests of safedrive.analysis.stats, against values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from safedrive.analysis.stats import holm, mean_ci, ratio_ci, welch_p, wilson_ci

Z = 1.959963984540054  # the 97.5% normal quantile


def test_mean_ci_by_hand():
    mean, low, high = mean_ci(torch.tensor([1.0, 2.0, 3.0]))
    half = 4.302652729911275 / math.sqrt(3)  # t(0.975, 2) * s / sqrt(n), s = 1
    assert (mean, low, high) == pytest.approx((2.0, 2.0 - half, 2.0 + half))
    mean, low, high = mean_ci([5.0])  # one value: no interval, not a zero-width one
    assert mean == 5.0 and math.isnan(low) and math.isnan(high)
    assert mean_ci(np.ones(4)) == (1.0, 1.0, 1.0)


def test_wilson_by_hand():
    # 0 of 10: the interval is [0, z^2 / (n + z^2)].
    assert wilson_ci(0, 10) == pytest.approx((0.0, 0.0, Z**2 / (10 + Z**2)))
    # 10 of 10 mirrors it.
    assert wilson_ci(10, 10) == pytest.approx((1.0, 10 / (10 + Z**2), 1.0))
    # 5 of 20: centre (p + z^2/2n) / (1 + z^2/n), half z sqrt(p(1-p)/n + z^2/4n^2) / (1 + z^2/n).
    n, p = 20, 0.25
    centre = (p + Z**2 / (2 * n)) / (1 + Z**2 / n)
    half = Z * math.sqrt(p * (1 - p) / n + Z**2 / (4 * n * n)) / (1 + Z**2 / n)
    assert wilson_ci(5, 20) == pytest.approx((0.25, centre - half, centre + half))
    assert wilson_ci(5, 20)[1:] == pytest.approx((0.1119, 0.4687), abs=1e-4)  # the published Wilson interval


def test_ratio_ci_by_hand():
    num = np.array([1.0, 0.0, 1.0, 0.0])
    den = np.array([2.0, 2.0, 4.0, 4.0])
    ratio, low, high = ratio_ci(num, den)
    assert ratio == pytest.approx(2 / 12)
    residual = num - ratio * den  # [2/3, -1/3, 1/3, -2/3]
    se = residual.std(ddof=1) / (2 * 3.0)  # sqrt(n) * mean(den)
    half = 3.182446305284263 * se  # t(0.975, 3)
    assert (low, high) == pytest.approx((max(0.0, ratio - half), ratio + half))
    # No event in 5 km: the exact Poisson 95% upper bound is -ln(0.025) = 3.689 events, over 5.
    assert ratio_ci(np.zeros(5), np.ones(5)) == pytest.approx((0.0, 0.0, 3.6888794541139363 / 5))


def test_welch_and_holm_by_hand():
    a, b = [1.0, 2.0, 3.0], [4.0, 5.0, 6.0, 7.0]
    # t = (2 - 5.5) / sqrt(1/3 + (5/3)/4); Welch-Satterthwaite degrees of freedom.
    va, vb = 1.0 / 3, (5.0 / 3) / 4
    t = (2 - 5.5) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / 2 + vb**2 / 3)
    from scipy import stats

    assert welch_p(a, b) == pytest.approx(2 * stats.t.sf(abs(t), df))
    assert math.isnan(welch_p([1.0], [2.0, 3.0]))  # one seed: no test
    assert welch_p([1.0, 1.0], [1.0, 1.0]) == 1.0
    assert welch_p([1.0, 1.0], [2.0, 2.0]) == 0.0
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.001]) == pytest.approx([0.5, 0.002])
    adjusted = holm([0.01, math.nan, 0.04])  # an untested pair neither counts nor gets a p-value
    assert adjusted[0] == pytest.approx(0.02) and math.isnan(adjusted[1]) and adjusted[2] == pytest.approx(0.04)


def test_each_evaluation_metric_gets_its_own_interval_by_hand():
    """``summarize``'s wiring: Student t for means, Wilson for the rates, the delta method for collisions per
    distance, on 4 episodes at 2 steps a second (distances 100, 110, 200 and 400 m)."""
    from safedrive.analysis.evaluation import summarize

    episodes = {
        "env_return": np.array([1.0, 2.0, 3.0, 6.0]),
        "episode_length": np.array([10.0, 10.0, 20.0, 40.0]),
        "collisions": np.array([0.0, 1.0, 0.0, 2.0]),
        "deviations": np.array([0.0, 0.0, 0.0, 1.0]),
        "speed_sum": np.array([200.0, 220.0, 400.0, 800.0]),
    }
    got = summarize(episodes, policy_frequency=2.0)
    t3 = 3.182446305284263  # t(0.975, 3 degrees of freedom)
    # env return: mean 3, sample sd sqrt(14 / 3); half-width t3 * sd / 2.
    half = t3 * (14 / 3) ** 0.5 / 2
    assert got["env_return"] == pytest.approx((3.0, 3.0 - half, 3.0 + half))
    # mean speed: [20, 22, 20, 20] m/s, sd 1; distance: mean 202.5 m, sd sqrt(58075 / 3).
    assert got["mean_speed"] == pytest.approx((20.5, 20.5 - t3 * 0.5, 20.5 + t3 * 0.5))
    assert got["distance"] == pytest.approx(
        (202.5, 202.5 - t3 * (58075 / 3) ** 0.5 / 2, 202.5 + t3 * (58075 / 3) ** 0.5 / 2)
    )
    # Wilson, z = 1.96: 2 of 4 episodes collide -> [0.1500, 0.8500]; 1 of 4 deviates -> [0.0456, 0.6994].
    assert got["collision_rate"] == pytest.approx((0.5, 0.15004, 0.84996), abs=1e-5)
    assert got["deviation_rate"] == pytest.approx((0.25, 0.04558, 0.69936), abs=1e-5)
    # Delta method: 3 collisions over 810 m, 370.37 per 100 km; residuals c - r d (d in 100 km units).
    rate = 3 / 810e-5
    residuals = np.array([0.0, 1.0, 0.0, 2.0]) - rate * np.array([100.0, 110.0, 200.0, 400.0]) * 1e-5
    se = residuals.std(ddof=1) / (2 * 202.5e-5)
    assert got["collisions_per_100km"] == pytest.approx((rate, max(0.0, rate - t3 * se), rate + t3 * se))

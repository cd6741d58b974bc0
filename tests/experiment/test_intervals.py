"""Medians over seeds and their bootstrap intervals, where the right answer is known."""

from __future__ import annotations

import math

import pytest

from app.experiment.intervals import Interval, fmt, median_interval, ratio_interval


def test_median_interval_brackets_the_median_and_stays_within_the_values():
    iv = median_interval([5_000, 6_000, 7_000, 8_000, 30_000])
    assert iv.median == 7_000 and iv.n == 5
    assert 5_000 <= iv.low <= 7_000 <= iv.high <= 30_000
    # five seeds: a resample's median is the lowest (or the highest) value with p = 0.058,
    # more than the 2.5% tail, so the 95% interval is the seeds' range
    assert (iv.low, iv.high) == (5_000, 30_000)
    nine = median_interval([5_000, 5_500, 6_000, 6_500, 7_000, 7_500, 8_000, 8_500, 30_000])
    assert 5_000 < nine.low <= 7_000 <= nine.high < 30_000  # more seeds: the outlier drops out
    assert median_interval([3.0] * 5) == Interval(3.0, 3.0, 3.0, 5)
    assert median_interval([]) is None


def test_never_reached_seeds_count_as_infinity():
    most = median_interval([5_000, math.inf, math.inf, math.inf, 6_000])
    assert math.isinf(most.median) and math.isinf(most.high) and most.low >= 5_000
    some = median_interval([5_000, 5_500, 6_000, 6_500, math.inf])
    assert some.median == 6_000 and math.isinf(some.high)
    assert fmt(most) == f"not reached ({most.low:,.0f} to never)"


def test_ratio_of_medians_and_overlap():
    fast = [3_000, 3_200, 3_500, 3_600, 4_000]
    slow = [15_000, 16_000, 17_000, 18_000, 20_000]
    r = ratio_interval(fast, slow)
    assert r.median == pytest.approx(3_500 / 17_000)
    assert r.low < r.median < r.high and r.high < 0.3
    a, b = median_interval(fast), median_interval(slow)
    assert not a.overlaps(b) and a.overlaps(median_interval([3_400, 3_900, 10_000, 16_000, 17_000]))
    never = ratio_interval([math.inf] * 5, slow)
    assert math.isinf(never.median) and math.isinf(never.low)
    # ddpg's own median never reached: the ratio is undefined, not 0
    undefined = ratio_interval(fast, [math.inf, math.inf, math.inf, 15_000, 16_000])
    assert math.isnan(undefined.median) and math.isinf(undefined.high)
    assert fmt(undefined, 2).startswith("undefined (")

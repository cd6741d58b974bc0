"""Medians over seeds with 95% bootstrap intervals, so that a results page can say when two
methods are not distinguishable.

At 3 seeds the same command twice moved ddpgfd's steps ratio from 0.36 to 0.59
(docs/results/history/README.md, section 3b): a single figure per method cannot tell methods apart.
Each figure here is a median over seeds, with the percentile interval of that median over
seed resamples (Efron's bootstrap; 10,000 resamples, a fixed generator so a page is
reproducible). A seed that never got there counts as infinity: the median is then "not
reached" when most seeds did not, and an interval's upper end is unbounded when enough of
them did not. With 5 seeds the 95% interval of a median is the range of the seeds, lowest to
highest (a resample's median is the lowest value with probability 0.058, more than the 2.5%
tail; the distribution-free interval of order statistics 1 and 5 covers 93.75%): wide, and
honest about how little 5 seeds say. A ratio of two such medians spans about
min(a)/max(b) to max(a)/min(b).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

RESAMPLES = 10_000
LEVEL = 0.95


@dataclass(frozen=True)
class Interval:
    median: float
    low: float
    high: float
    n: int
    """Seeds behind the figure."""

    def overlaps(self, other: Interval) -> bool:
        return self.low <= other.high and other.low <= self.high


def _resampled_medians(values: Sequence[float], rng: np.random.Generator) -> np.ndarray:
    x = np.asarray(values, dtype=float)
    picks = rng.integers(0, len(x), size=(RESAMPLES, len(x)))
    return np.median(x[picks], axis=1)


def _bounds(samples: np.ndarray) -> tuple[float, float]:
    tail = (1 - LEVEL) / 2
    # no interpolation between resamples: an infinite one must not turn the bound into NaN
    return (
        float(np.quantile(samples, tail, method="lower")),
        float(np.quantile(samples, 1 - tail, method="higher")),
    )


def median_interval(values: Sequence[float], seed: int = 0) -> Interval | None:
    """The median of ``values`` (one per seed; ``inf`` for never) and its 95% interval."""
    if not values:
        return None
    samples = _resampled_medians(values, np.random.default_rng(seed))
    low, high = _bounds(samples)
    return Interval(float(np.median(np.asarray(values, dtype=float))), low, high, len(values))


def ratio_interval(
    numerator: Sequence[float], denominator: Sequence[float], seed: int = 0
) -> Interval | None:
    """median(numerator) / median(denominator), the two resampled independently (the methods'
    seeds are separate runs). A resample whose denominator median is infinite (ddpg did not
    get there) says nothing about the ratio and counts as infinite, so it widens the interval
    rather than pulling it to 0; the point itself is then NaN (undefined)."""
    if not numerator or not denominator:
        return None
    rng = np.random.default_rng(seed)
    num, den = _resampled_medians(numerator, rng), _resampled_medians(denominator, rng)
    with np.errstate(invalid="ignore", divide="ignore"):
        samples = np.where(np.isinf(den) | np.isinf(num), math.inf, num / den)
    top, bottom = float(np.median(numerator)), float(np.median(denominator))
    point = math.nan if math.isinf(bottom) else math.inf if math.isinf(top) else top / bottom
    low, high = _bounds(samples)
    return Interval(point, low, high, len(numerator))


def fmt(interval: Interval | None, digits: int = 0, percent: bool = False) -> str:
    """``median (low-high)``; never-reached values read as such."""
    if interval is None:
        return "n/a"

    def one(v: float) -> str:
        if math.isinf(v):
            return "never"
        if percent:
            return f"{100 * v:.{digits}f}%"
        return f"{v:,.{digits}f}"

    if math.isnan(interval.median):
        head = "undefined"  # e.g. a ratio to a median that was never reached
    elif math.isinf(interval.median):
        head = "not reached"
    else:
        head = one(interval.median)
    return f"{head} ({one(interval.low)} to {one(interval.high)})"

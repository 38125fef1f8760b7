"""Spread over seeds: a percentile bootstrap of the mean (for the report of
``nsjax.reproduce``; the thesis reports single means of five runs, section 8.3, without
intervals).

``bootstrap_mean(values)`` resamples the seeds with replacement, a fixed number of times with a
fixed RNG seed (the same values give the same interval on every machine), and returns the mean
with the 2.5 and 97.5 percentiles of the resampled means.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Interval(NamedTuple):
    """A mean over seeds with its bootstrap interval; ``n`` values went in (NaN: none)."""

    mean: float
    low: float
    high: float
    n: int


def bootstrap_mean(values, level: float = 0.95, resamples: int = 10_000, seed: int = 0) -> Interval:
    """The mean of ``values`` ``[n]`` (None and NaN left out) and its percentile bootstrap
    interval at ``level``: ``resamples`` means of n values drawn with replacement
    (``numpy.random.default_rng(seed)``). One value: an interval of width 0; none: NaNs."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    x = np.asarray([v for v in values if v is not None], dtype=np.float64)
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return Interval(float("nan"), float("nan"), float("nan"), 0)
    mean = float(x.mean())
    if n == 1:
        return Interval(mean, mean, mean, 1)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, n, size=(resamples, n))].mean(axis=1)  # [resamples]
    tail = (1.0 - level) / 2.0 * 100.0
    low, high = np.percentile(means, [tail, 100.0 - tail])
    return Interval(mean, float(low), float(high), n)

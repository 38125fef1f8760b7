"""Spread over seeds: the mean of a per-seed figure with a 95% percentile bootstrap interval.

docs/RESULTS.md and the report of ``nsjax.reproduce`` give every figure of a run of several
seeds (a Table 12 count, a success rate, a best return) as a mean over the seeds with a
percentile bootstrap interval: resample the seeds with replacement a fixed number of times with
a fixed RNG seed (the same values give the same interval on every machine), take the mean of
each resample, and read the 2.5% and 97.5% quantiles. The thesis reports single means of five
runs, without intervals.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class MeanCI(NamedTuple):
    """A mean over seeds and its bootstrap interval; ``n`` values went in (0: all NaN)."""

    mean: float
    low: float
    high: float
    n: int

    def __str__(self) -> str:
        return f"{self.mean:.2f} [{self.low:.2f}, {self.high:.2f}]"


Interval = MeanCI  # the report's name for it


def bootstrap_mean(values, level: float = 0.95, resamples: int = 10_000, seed: int = 0) -> MeanCI:
    """The mean of ``values [n]`` (one per seed; None and NaN left out) with its percentile
    bootstrap interval at ``level``: ``resamples`` means of n values drawn with replacement
    (``numpy.random.default_rng(seed)``). One value: an interval of width 0; none: NaNs and
    ``n = 0``."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    x = np.asarray([v for v in np.ravel(np.asarray(values, dtype=object)) if v is not None])
    x = x.astype(np.float64)
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return MeanCI(float("nan"), float("nan"), float("nan"), 0)
    mean = float(x.mean())
    if n == 1:
        return MeanCI(mean, mean, mean, 1)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, n, size=(resamples, n))].mean(axis=1)  # [resamples]
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return MeanCI(mean, float(low), float(high), n)


def as_dict(ci: MeanCI) -> dict[str, float | int]:
    """``{"mean", "low", "high", "n"}`` for JSON."""
    return ci._asdict()

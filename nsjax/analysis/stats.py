"""Spread over seeds: the mean of a per-seed figure with a 95% bootstrap interval.

docs/RESULTS.md reports every figure of a run of several seeds (a Table 12 count, a success
rate) as a mean over the seeds with a percentile bootstrap interval: resample the seeds with
replacement, take the mean of each resample, and read the 2.5% and 97.5% quantiles.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class MeanCI(NamedTuple):
    """A mean over seeds and its bootstrap interval."""

    mean: float
    low: float
    high: float
    n: int  # seeds

    def __str__(self) -> str:
        return f"{self.mean:.2f} [{self.low:.2f}, {self.high:.2f}]"


def bootstrap_mean(values, level: float = 0.95, n_boot: int = 10_000, seed: int = 0) -> MeanCI:
    """The mean of ``values [S]`` (one per seed; NaN left out) with a percentile bootstrap
    interval at ``level`` from ``n_boot`` resamples of the seeds (a fixed ``seed``, so a
    figure reads the same every time). One value gives the interval ``[v, v]``; none raises
    ``ValueError``."""
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[~np.isnan(v)]
    if v.size == 0:
        raise ValueError("bootstrap_mean needs at least one value")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(n_boot, v.size))].mean(axis=1)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return MeanCI(float(v.mean()), float(low), float(high), int(v.size))


def as_dict(ci: MeanCI) -> dict[str, float | int]:
    """``{"mean", "low", "high", "n"}`` for JSON."""
    return ci._asdict()

"""Spread over seeds: exact binomial intervals for rates, bootstrap intervals for means.

docs/RESULTS.md, the evaluation and the report of ``nsjax.reproduce`` give every figure of a run
of several seeds with a 95% interval over the seeds. The thesis reports single means of five
runs, without intervals. Two kinds of figure, two intervals, both from ``scipy.stats``:

* a **rate** (each seed 0 or 1: solved, reached the goal, found both paths): the exact
  (Clopper-Pearson) binomial interval of k successes in n seeds, ``rate_ci``. Five of five is
  ``1.00 [0.48, 1.00]``, not the ``[1.00, 1.00]`` a bootstrap of five ones gives.
* a **mean** (a count or a return per seed): ``scipy.stats.bootstrap``'s BCa interval of the
  mean over the seeds, ``mean_ci``, with a fixed RNG seed (the same values give the same
  interval on every machine). Where BCa is undefined (every seed the same value, or two seeds)
  it falls back to the percentile interval; one seed gives an interval of width 0.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np

LEVEL = 0.95
RESAMPLES = 10_000


class MeanCI(NamedTuple):
    """A figure over seeds and its interval; ``n`` values went in (0: all None or NaN)."""

    mean: float
    low: float
    high: float
    n: int

    def __str__(self) -> str:
        return f"{self.mean:.2f} [{self.low:.2f}, {self.high:.2f}]"


Interval = MeanCI  # the report's name for it


def _values(values) -> np.ndarray:
    """``values`` as finite float64 (None and NaN left out), ``[n]``."""
    x = np.asarray([v for v in np.ravel(np.asarray(values, dtype=object)) if v is not None])
    x = x.astype(np.float64)
    return x[np.isfinite(x)]


def _check_level(level: float) -> None:
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")


def rate_ci(values, level: float = LEVEL) -> MeanCI:
    """The rate of ``values [n]`` (one 0 or 1 per seed; None and NaN left out) with its exact
    Clopper-Pearson binomial interval at ``level`` (``scipy.stats.binomtest``). A value that is
    not 0 or 1 raises ``ValueError``: a count is a mean (``mean_ci``), not a rate."""
    from scipy.stats import binomtest

    _check_level(level)
    x = _values(values)
    n = int(x.size)
    if n == 0:
        return MeanCI(float("nan"), float("nan"), float("nan"), 0)
    if not np.all((x == 0.0) | (x == 1.0)):
        raise ValueError(f"a rate takes 0 or 1 per seed, got {sorted(set(x.tolist()))}")
    k = int(x.sum())
    ci = binomtest(k, n).proportion_ci(confidence_level=level, method="exact")
    return MeanCI(k / n, float(ci.low), float(ci.high), n)


def median_ci(values, level: float = LEVEL, resamples: int = RESAMPLES, seed: int = 0) -> MeanCI:
    """The median of ``values [n]`` (None and NaN left out) with the percentile bootstrap
    interval of the median (``scipy.stats.bootstrap``; BCa is ill-suited to a median's
    discreteness); as ``mean_ci`` otherwise. ``mean`` holds the median."""
    return _bootstrap(values, np.median, ("percentile",), level, resamples, seed)


def mean_ci(values, level: float = LEVEL, resamples: int = RESAMPLES, seed: int = 0) -> MeanCI:
    """The mean of ``values [n]`` (one per seed; None and NaN left out) with the BCa bootstrap
    interval at ``level`` (``scipy.stats.bootstrap``, ``resamples`` resamples,
    ``numpy.random.default_rng(seed)``); the percentile interval where BCa is undefined. One
    value: an interval of width 0; none: NaNs and ``n = 0``."""
    return _bootstrap(values, np.mean, ("BCa", "percentile"), level, resamples, seed)


def _bootstrap(values, statistic, methods, level, resamples, seed) -> MeanCI:
    from scipy.stats import bootstrap

    _check_level(level)
    x = _values(values)
    n = int(x.size)
    if n == 0:
        return MeanCI(float("nan"), float("nan"), float("nan"), 0)
    mean = float(statistic(x))
    if n == 1 or np.all(x == x[0]):
        return MeanCI(mean, mean, mean, n)
    interval = None
    for method in methods:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # BCa's degenerate-sample warning: we fall back
            res = bootstrap(
                (x,),
                statistic,
                confidence_level=level,
                n_resamples=resamples,
                method=method,
                rng=np.random.default_rng(seed),
            )
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if np.isfinite(low) and np.isfinite(high):
            interval = (min(low, mean), max(high, mean))
            break
    assert interval is not None  # the percentile interval of finite values is finite
    return MeanCI(mean, interval[0], interval[1], n)


def as_dict(ci: MeanCI) -> dict[str, float | int]:
    """``{"mean", "low", "high", "n"}`` for JSON."""
    return ci._asdict()

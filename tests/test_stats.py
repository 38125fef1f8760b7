"""Intervals over seeds (nsjax.analysis.stats): exact binomial for rates, bootstrap for means,
against hand-worked values."""

import numpy as np
import pytest

from nsjax.analysis import stats


def test_rate_exact_binomial_hand_values():
    # Clopper-Pearson: k = n gives [(alpha/2)^(1/n), 1]; 5 of 5 -> 0.025 ** 0.2 = 0.4782
    five = stats.rate_ci([1, 1, 1, 1, 1])
    assert five.mean == 1.0 and five.n == 5 and five.high == 1.0
    assert five.low == pytest.approx(0.025**0.2, abs=1e-6)
    assert str(five) == "1.00 [0.48, 1.00]"
    none = stats.rate_ci([0, 0, 0, 0, 0, None])  # k = 0 mirrors it; None left out
    assert none.n == 5 and none.low == 0.0
    assert none.high == pytest.approx(1 - 0.025**0.2, abs=1e-6)
    # 3 of 10: the textbook interval [0.0667, 0.6525]
    three = stats.rate_ci([1, 1, 1] + [0] * 7)
    assert (round(three.low, 4), round(three.high, 4)) == (0.0667, 0.6525)
    assert stats.rate_ci([np.nan]).n == 0
    with pytest.raises(ValueError, match="0 or 1"):
        stats.rate_ci([0, 2])  # a count is not a rate


def test_mean_bootstrap_interval():
    ci = stats.mean_ci([0, 1] * 5)
    assert ci.mean == 0.5 and ci.n == 10
    # the mean of 10 coin flips: sd 0.158, so the 95% interval is about 0.5 +- 0.31
    assert 0.1 <= ci.low <= 0.3 and 0.7 <= ci.high <= 0.9
    assert stats.mean_ci([0, 1] * 5) == ci  # a fixed resampling seed
    wide = stats.mean_ci([0, 1] * 5, level=0.99)
    assert wide.low <= ci.low and wide.high >= ci.high
    skew = stats.mean_ci([0, 0, 0, 0, 10])
    assert skew.low <= skew.mean <= skew.high and skew.high <= 10
    assert tuple(stats.mean_ci([2.0, 2.0, np.nan])) == (2.0, 2.0, 2.0, 2)
    assert str(stats.mean_ci([1.0])) == "1.00 [1.00, 1.00]"
    assert stats.as_dict(ci)["high"] == ci.high
    empty = stats.mean_ci([np.nan])  # no value: NaNs, n = 0 (a report shows a dash)
    assert empty.n == 0 and np.isnan(empty.mean)
    with pytest.raises(ValueError, match="level"):
        stats.mean_ci([1.0], level=1.0)

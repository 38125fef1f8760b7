"""The bootstrap interval of a mean over seeds (nsjax.analysis.stats)."""

import numpy as np
import pytest

from nsjax.analysis import stats


def test_bootstrap_mean_interval():
    ci = stats.bootstrap_mean([0, 1] * 5)
    assert ci.mean == 0.5 and ci.n == 10
    # the mean of 10 coin flips: sd 0.158, so the 95% interval is about 0.5 +- 0.31
    assert 0.1 <= ci.low <= 0.3 and 0.7 <= ci.high <= 0.9
    assert stats.bootstrap_mean([0, 1] * 5) == ci  # a fixed resampling seed
    wide = stats.bootstrap_mean([0, 1] * 5, level=0.99)
    assert wide.low <= ci.low and wide.high >= ci.high
    assert tuple(stats.bootstrap_mean([2.0, 2.0, np.nan])) == (2.0, 2.0, 2.0, 2)
    assert str(stats.bootstrap_mean([1.0])) == "1.00 [1.00, 1.00]"
    assert stats.as_dict(ci)["high"] == ci.high
    empty = stats.bootstrap_mean([np.nan])  # no value: NaNs, n = 0 (a report shows a dash)
    assert empty.n == 0 and np.isnan(empty.mean)
    with pytest.raises(ValueError, match="level"):
        stats.bootstrap_mean([1.0], level=1.0)

"""mean +- sd over seeds is the sample sd (ddof=1) in every experiment's tables and plots."""

import math

import numpy as np
import pytest

from morphsym.experiments.com.plots import aggregate
from morphsym.rl.experiment import summarize
from morphsym.stats import mean_sd, sample_sd


def test_sample_sd_is_ddof_one():
    assert sample_sd([1.0, 2.0, 3.0]) == pytest.approx(1.0)  # ddof=0 would give sqrt(2/3)
    assert mean_sd([2.0, 4.0]) == pytest.approx((3.0, math.sqrt(2.0)))
    assert sample_sd([5.0]) == 0.0
    np.testing.assert_allclose(sample_sd(np.array([[1.0, 0.0], [3.0, 0.0]]), axis=0), [math.sqrt(2.0), 0.0])
    np.testing.assert_array_equal(sample_sd(np.ones((1, 3)), axis=0), np.zeros(3))


@pytest.mark.parametrize("fn", [sample_sd, mean_sd])
def test_no_values_refused(fn):
    with pytest.raises(ValueError, match="no values"):
        fn([])


def test_com_aggregate_uses_sample_sd():
    rows = [{"model": "emlp", "aug": "random", "group": "K4", "hidden": 128, "n_train": 100, "test_mse": v,
             "stopped": "patience"} for v in (1.0, 2.0, 3.0)]
    (mean, sd, n), = aggregate(rows).values()
    assert (mean, n) == (2.0, 3) and sd == pytest.approx(1.0)


def test_rl_summary_uses_sample_sd():
    rows = [{"method": "plain", "return": v, "episode_length": 10.0, "symmetry_index": 0.0, "contact_asymmetry": 0.0,
             "wall_s": 1.0} for v in (1.0, 2.0, 3.0)]
    assert "2 +- 1 " in summarize(rows) + " "

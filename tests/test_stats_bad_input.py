"""Bad input to morphsym.stats: non-finite, huge or non-numeric values and bad axes."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from morphsym.stats import mean_sd, sample_sd

pytestmark = pytest.mark.light  # needs only the light core (numpy, torch, pyyaml)


# --- stats: a non-finite run gives a NaN sd; values near the float range do not overflow; non-numbers, nested
# lists, scalars and bad axes are refused.
@pytest.mark.parametrize("values", [[math.nan], [math.inf], [1.0, math.inf], [2.0, math.nan, 3.0]])
def test_non_finite_value_gives_a_nan_sd_never_zero_or_a_warning(values):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mean, sd = mean_sd(values)
        assert math.isnan(sd) and math.isnan(sample_sd(values))
    assert not math.isfinite(mean)  # the diverged run shows in the table
    sd_cols = sample_sd(np.array([[1.0, 5.0], [3.0, math.nan]]), axis=0)
    assert sd_cols[0] == pytest.approx(math.sqrt(2.0)) and math.isnan(sd_cols[1])
    assert math.isnan(sample_sd(np.array([[1.0, math.nan]]), axis=0)[1])


def test_finite_values_near_the_float_range_do_not_overflow():
    big = [1e308, 1e308, -1e308]
    exact = [v / 1e308 for v in big]  # the same numbers scaled: mean and sd scale back linearly
    m, s = np.mean(exact), np.std(exact, ddof=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mean, sd = mean_sd(big)
    assert mean == pytest.approx(m * 1e308) and sd == pytest.approx(s * 1e308)
    assert sample_sd(np.array([[1e308, 1.0], [-1e308, 3.0]]), axis=0) == pytest.approx([math.sqrt(2) * 1e308,
                                                                                        math.sqrt(2)])


@pytest.mark.parametrize("values,match", [
    ("12", "not a str"), ({1.0: 2.0, 3.0: 4.0}, "not a dict"), (["1", "2"], "strings"), ([True, False], "booleans"),
    ([1 + 2j, 3.0], "complex"), ([1.0, None], "object"), (3.0, "not a float"), (np.array(3.0), "0-d"),
    (None, "NoneType"),
])
def test_values_that_are_not_a_sequence_of_real_numbers_are_refused(values, match):
    for fn in (mean_sd, sample_sd):
        with pytest.raises(ValueError, match=match):
            fn(values)


def test_mean_sd_refuses_nested_lists_and_sample_sd_refuses_bad_axes():
    with pytest.raises(ValueError, match=r"flat sequence.*\(2, 2\)"):
        mean_sd([[1.0, 2.0], [3.0, 4.0]])
    for axis, match in ((2, "out of range"), (-3, "out of range"), (1.5, "integer"), (True, "integer")):
        with pytest.raises(ValueError, match=match):
            sample_sd(np.ones((2, 3)), axis=axis)
    np.testing.assert_array_equal(sample_sd(np.ones((2, 3)), axis=-1), np.zeros(2))


def test_a_huge_sized_input_is_refused_before_it_is_copied(monkeypatch):
    monkeypatch.setenv("MORPHSYM_AVAILABLE_MEMORY", "1M")
    with pytest.raises(ValueError, match="10,000,000 values needs"):
        mean_sd(range(10_000_000))  # list(range) + the float copy: 240 MB
    assert mean_sd(range(1000)) == pytest.approx((499.5, np.std(np.arange(1000.0), ddof=1)))

"""The partition-based percentiles and median against numpy's own, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from stereotrack.depth.quantiles import median_inplace, percentile_inplace, percentiles_inplace

# disparities on SGBM's 1/16 px grid (many ties) and arbitrary finite float32 values
_grid = st.integers(-64, 64).map(lambda k: k / 16.0)
_any = st.floats(-1e6, 1e6, width=32, allow_nan=False, allow_infinity=False)
# (+0.0 for -0.0: equal values whose sign either partition may pick, numpy's own as well)
_values = arrays(np.float32, st.integers(1, 5000), elements=st.one_of(_grid, _any).map(lambda x: x + 0.0))
_q = st.floats(0, 49.99, allow_nan=False)


def _bits(x: float | np.ndarray) -> bytes:
    return np.asarray(x, np.float64).tobytes()


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(_values, _q)
def test_two_sided_percentiles_equal_numpys(a: np.ndarray, q: float) -> None:
    want = np.percentile(a, [q, 100 - q])
    got = percentiles_inplace(a.copy(), [q, 100 - q])
    assert got.dtype == want.dtype
    assert _bits(got) == _bits(want)


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(_values, st.floats(0, 100, allow_nan=False))
def test_scalar_percentile_equals_numpys(a: np.ndarray, q: float) -> None:
    assert _bits(percentile_inplace(a.copy(), q)) == _bits(float(np.percentile(a, q)))


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(_values)
def test_median_equals_numpys(a: np.ndarray) -> None:
    assert _bits(median_inplace(a.copy())) == _bits(float(np.median(a)))


def test_ties_and_edges() -> None:
    a = np.array([2.5, 2.5, 2.5, -1.0, 7.0625], np.float32)
    for q in (0.0, 1.0, 25.0, 50.0, 99.0, 100.0):
        assert _bits(percentile_inplace(a.copy(), q)) == _bits(float(np.percentile(a, q)))
    one = np.array([3.0], np.float32)
    assert percentiles_inplace(one.copy(), [1.0, 99.0]).tolist() == [3.0, 3.0]
    assert median_inplace(a.copy()) == 2.5

"""formats.encode_depth (in-place float64 passes) gives the uint16 units of its reference definition."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from stereotrack.formats import decode_depth, encode_depth


def _reference(depth: np.ndarray, depth_scale: float) -> np.ndarray:
    """The definition (what encode_depth computed before): round to units, 0 = unknown, saturate."""
    units = np.asarray(depth, dtype=np.float64) / depth_scale
    units = np.where(np.isfinite(units) & (units > 0), np.rint(units), 0)
    return np.clip(units, 0, 65535).astype(np.uint16)


@settings(max_examples=200, deadline=None)
@given(
    arrays(
        st.sampled_from([np.float32, np.float64]),
        st.tuples(st.integers(1, 6), st.integers(1, 6)),
        elements=st.floats(allow_nan=True, allow_infinity=True, width=32)
        | st.floats(-100.0, 100.0, width=32),
    ),
    st.sampled_from([0.001, 0.0001, 0.00025, 1.0]),
)
def test_encode_depth_equals_its_definition(depth: np.ndarray, depth_scale: float) -> None:
    np.testing.assert_array_equal(encode_depth(depth, depth_scale), _reference(depth, depth_scale))


def test_encode_depth_edges_and_a_720p_map() -> None:
    edges = np.array([[np.nan, np.inf, -np.inf, -0.2, 0.0, 0.0004, 0.0005, 0.0015, 65.5345, 65.5355, 1e9]])
    np.testing.assert_array_equal(encode_depth(edges), [[0, 0, 0, 0, 0, 0, 0, 2, 65534, 65535, 65535]])
    rng = np.random.default_rng(0)
    depth = (0.3 + 3 * rng.random((720, 1280))).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = np.nan
    units = encode_depth(depth)
    np.testing.assert_array_equal(units, _reference(depth, 0.001))
    back = decode_depth(units)
    assert np.nanmax(np.abs(back - depth)) <= 0.0005 + 1e-6

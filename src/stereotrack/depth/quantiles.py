"""Percentiles and medians of a box's disparities, bit-identical to numpy's but cheaper.

One job: ``np.percentile`` ('linear') and ``np.median`` of a 1-D NaN-free array at the cost of one
``partition`` on just the order statistics they interpolate. numpy's own adds the first and last
index to its partition's kth (a NaN check) and its Python dispatch costs about as much again on the
10k-value boxes sgbm-roi reads each frame (720p fruit-1: 0.11 -> 0.04 ms per two-sided band). The
arithmetic below is numpy 2's (``_quantile``/``_lerp``, ``_median``), dtypes included, so the results
carry the same bits (``tests/depth/test_quantiles.py`` checks against numpy on random arrays), except
that of equal values -0.0 and +0.0 either may be picked (as numpy's own pick depends on its kth set;
SGBM's disparities are never -0.0).
"""

from __future__ import annotations

import numpy as np

__all__ = ["median_inplace", "percentile_inplace", "percentiles_inplace"]


def _order_pair(a: np.ndarray, vi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """numpy's neighbouring indices of the virtual indices ``vi`` (``_get_indexes``): floor and
    floor + 1, both the last index at or above it; ``a`` partitioned on them in place."""
    n = a.shape[0]
    prev = np.floor(vi)
    nxt = prev + 1
    above = vi >= n - 1
    prev[above] = -1
    nxt[above] = -1
    prev_i, next_i = prev.astype(np.intp), nxt.astype(np.intp)
    a.partition(np.unique(np.concatenate((prev_i % n, next_i % n))))
    return prev_i, next_i, vi - prev_i


def _lerp(a: np.ndarray, b: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """numpy's ``_lerp`` (a + (b - a) t, or b - (b - a)(1 - t) where t >= 0.5), its dtypes."""
    diff = b - a
    out = np.add(a, diff * t, out=...)  # (an array also for scalars, as numpy's)
    np.subtract(b, diff * (1 - t), out=out, where=np.asarray(t) >= 0.5, casting="unsafe", dtype=out.dtype)
    return out


def percentiles_inplace(a: np.ndarray, q: list[float]) -> np.ndarray:
    """``np.percentile(a, q)`` for a list ``q`` (float64 result, as numpy's); ``a`` (1-D, no NaN,
    not empty) is partitioned in place."""
    qq = np.true_divide(np.asarray(q, np.float64), 100)
    prev, nxt, gamma = _order_pair(a, (a.shape[0] - 1) * qq)
    return _lerp(a[prev], a[nxt], gamma)


def percentile_inplace(a: np.ndarray, q: float) -> float:
    """``float(np.percentile(a, q))`` for a scalar ``q`` (numpy then interpolates in ``a``'s dtype);
    ``a`` (1-D, no NaN, not empty) is partitioned in place."""
    qq = np.true_divide(np.float64(q), 100)
    prev, nxt, gamma = _order_pair(a, np.atleast_1d((a.shape[0] - 1) * qq))
    return float(_lerp(a[prev[0]], a[nxt[0]], float(gamma[0])))


def median_inplace(a: np.ndarray) -> float:
    """``float(np.median(a))``; ``a`` (1-D, no NaN, not empty) is partitioned in place."""
    n = a.shape[0]
    h = n // 2
    if n % 2:
        a.partition(h)
        return float(np.mean(a[h : h + 1]))
    a.partition([h - 1, h])
    return float(np.mean(a[h - 1 : h + 1]))

"""Bounded running statistics for long runs: count, mean, variance (Welford) and a fixed-size
reservoir sample for percentiles, so a day-long run keeps O(1) memory per stage."""

from __future__ import annotations

import math
import random

import numpy as np

RESERVOIR_SIZE = 2048
"""Samples kept per statistic for percentiles (reservoir sampling: a uniform sample of all values)."""


class RunningStat:
    """Streaming count / mean / std / min / max, and percentiles from a uniform reservoir sample."""

    def __init__(self, reservoir: int = RESERVOIR_SIZE, seed: int = 0) -> None:
        self.n = 0
        self.mean = 0.0
        self._m2 = 0.0
        self.min = math.inf
        self.max = -math.inf
        self._cap = reservoir
        self._buf = np.empty(reservoir)  # allocated once: memory is flat from the first value on
        self._rng = random.Random(seed)

    def add(self, x: float) -> None:
        x = float(x)
        if not math.isfinite(x):
            return
        self.n += 1
        delta = x - self.mean
        self.mean += delta / self.n
        self._m2 += delta * (x - self.mean)
        self.min, self.max = min(self.min, x), max(self.max, x)
        if self.n <= self._cap:
            self._buf[self.n - 1] = x
        else:  # Algorithm R: keep each of the n values with probability cap / n
            j = self._rng.randrange(self.n)
            if j < self._cap:
                self._buf[j] = x

    @property
    def std(self) -> float:
        return math.sqrt(self._m2 / (self.n - 1)) if self.n > 1 else math.nan

    @property
    def sample(self) -> np.ndarray:
        """The reservoir: every value while n <= its size, then a uniform sample of them."""
        return self._buf[: min(self.n, self._cap)]

    def percentile(self, q: float) -> float:
        return float(np.percentile(self.sample, q)) if self.n else math.nan

    def as_dict(self, digits: int = 3) -> dict[str, float | int | None]:
        def r(v: float) -> float | None:
            return round(v, digits) if math.isfinite(v) else None

        return {
            "n": self.n,
            "mean": r(self.mean) if self.n else None,
            "std": r(self.std),
            "min": r(self.min),
            "p50": r(self.percentile(50)),
            "p95": r(self.percentile(95)),
            "max": r(self.max),
        }

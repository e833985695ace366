"""The compiled checks of the real-time paths against numpy's own answer."""

from __future__ import annotations

import math

import numpy as np

from cdpr.arguments import all_finite, all_within


def test_all_within_is_the_closed_interval_and_false_for_nan() -> None:
    rng = np.random.default_rng(3)
    for _ in range(300):
        a = rng.uniform(-2.0, 2.0, rng.integers(1, 10))
        if rng.random() < 0.2:
            a[rng.integers(a.size)] = rng.choice([np.nan, np.inf, -np.inf])
        lo, hi = sorted(rng.uniform(-2.5, 2.5, 2))
        want = bool(np.all((a >= lo) & (a <= hi)))
        assert all_within(a, lo, hi) is want
        assert all_finite(a) is bool(np.isfinite(a).all())
    a = np.array([1.0, 2.0])
    assert all_within(a, 1.0, 2.0) and not all_within(a, 1.0, math.nextafter(2.0, 0.0))
    assert all_within(np.empty(0), 1.0, 0.0)  # nothing outside: vacuously true
    assert all_finite(np.array([np.finfo(float).max, -np.finfo(float).max]))
    assert all_within(np.array([1.0, 3.0, 5.0])[::2], 0.0, 6.0)  # a strided view

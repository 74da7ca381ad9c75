"""Memoisation on values (teleop_drake.common.memo): a memoised function is its plain self."""

from __future__ import annotations

import numpy as np
import pytest

from teleop_drake.common.memo import memoize_on_values
from teleop_drake.maths import command_limits, polygon


def test_memoised_polygon_functions_equal_their_uncached_selves():
    """On random convex polygons (each asked for twice, and a moved copy in between), the
    memoised half-planes, centroid and shrunk polygon equal the uncached functions' exactly, and
    what they return is read-only (shared between calls)."""
    rng = np.random.default_rng(2)
    for _ in range(50):
        angles = np.sort(rng.uniform(0.0, 2.0 * np.pi, int(rng.integers(3, 9))))
        V = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(0.05, 0.3)
        if polygon.polygon_area(V) <= 1e-6:
            continue
        margin = float(rng.uniform(0.0, 0.05))
        for vertices in (V, V + 0.01, V.copy()):
            normals, offsets = polygon.polygon_edges(vertices)
            ref_normals, ref_offsets = polygon._polygon_edges.uncached(vertices)
            np.testing.assert_array_equal(normals, ref_normals)
            np.testing.assert_array_equal(offsets, ref_offsets)
            np.testing.assert_array_equal(
                polygon.polygon_centroid(vertices), polygon._polygon_centroid.uncached(vertices)
            )
            shrunk = command_limits.shrink_polygon(vertices, margin)
            reference = command_limits._shrink_polygon.uncached(vertices, margin)
            assert (shrunk is None) == (reference is None)
            if shrunk is not None:
                np.testing.assert_array_equal(shrunk, reference)
                assert not shrunk.flags.writeable
            assert not normals.flags.writeable


def test_memo_keys_on_values_and_keeps_only_the_most_recent():
    """Equal values hit (a copy of an array too), another value misses, the cache keeps
    ``maxsize`` entries, and an exception is not remembered."""
    calls = []

    @memoize_on_values(maxsize=2)
    def double(x: np.ndarray, k: float) -> np.ndarray:
        calls.append(k)
        if k < 0:
            raise ValueError("negative")
        return x * k

    x = np.arange(3.0)
    double(x, 2.0)
    double(x.copy(), 2.0)
    assert calls == [2.0]
    double(x, 3.0)
    double(x, 4.0)  # evicts k = 2
    double(x, 2.0)
    assert calls == [2.0, 3.0, 4.0, 2.0]
    for _ in range(2):
        with pytest.raises(ValueError):
            double(x, -1.0)
    assert calls[-2:] == [-1.0, -1.0]

"""The stitcher's compiled cut is the index NumPy's whole-array formula gives, on plans that
loop back, tie, hold NaN or lie far off, in UTM-sized coordinates and small ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lattune_core.io.projection import START_TOLERANCE_M
from lattune_core.io.ros2.nearest import first_nearest


def numpy_first_nearest(points: np.ndarray, at: np.ndarray) -> int:
    """The formula the stitcher used before it was compiled (NumPy, whole arrays)."""
    offset = points - at
    dist2 = np.einsum("ij,ij->i", offset, offset)
    reach = math.sqrt(float(dist2.min())) + START_TOLERANCE_M
    near = dist2 <= reach * reach
    start = int(near.argmax())
    length = int(near[start:].argmin())
    stop = start + length if length else len(near)
    return start + int(dist2[start:stop].argmin())


def plans(rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Plans of 1 to 300 points with an ego near, on or far from them."""
    out = []
    for scale, origin in ((1.0, (0.0, 0.0)), (0.05, (691_234.5, 5_334_567.25))):
        for n in (1, 2, 7, 200, 300):
            walk = np.cumsum(rng.normal(scale=scale * 2, size=(n, 2)), axis=0) + origin
            phi = np.linspace(0.0, 2.2 * np.pi, n)  # a loop passing its start again
            loop = np.column_stack([20 * np.sin(phi), 20 - 19.5 * np.cos(phi)]) + origin
            for points in (walk, loop, np.round(walk)):  # rounding: ties
                for k in (0, n // 2, n - 1):
                    out.append((points, points[k] + rng.normal(scale=scale, size=2)))
                out.append((points, points[0] + 1e4))  # far off: everything near
    return out


def test_the_compiled_cut_is_numpys() -> None:
    rng = np.random.default_rng(31)
    cases = plans(rng)
    for points, at in cases:
        ours = first_nearest(points, float(at[0]), float(at[1]), START_TOLERANCE_M)
        assert ours == numpy_first_nearest(points, at)
    assert len({numpy_first_nearest(p, a) for p, a in cases}) > 20  # the cases differ


@pytest.mark.parametrize("where", [0, 3, 9])
def test_a_nan_is_cut_at_as_numpy_cuts(where: int) -> None:
    points = np.column_stack([np.arange(10.0), np.zeros(10)])
    points[where, 1] = np.nan
    at = np.array([5.2, 0.1])
    assert first_nearest(points, 5.2, 0.1, START_TOLERANCE_M) == numpy_first_nearest(points, at)
    assert numpy_first_nearest(points, at) == where
    assert first_nearest(points, math.nan, 0.1, START_TOLERANCE_M) == 0

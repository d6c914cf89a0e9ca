"""The stitcher's cut: the nearest point of the first stretch nearly as near as the nearest.

Twice a snapshot, on 200 points, NumPy's eight whole-array calls cost 9 µs where the
loop compiled by numba costs 1 µs. The same operations on the same float64 values
in the same order (dx² + dy², its square root plus the tolerance, squared), so the
index is NumPy's: with a NaN distance, the first NaN's, as ``argmin`` gives.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def first_nearest(
    points: np.ndarray, ax: float, ay: float, tolerance: float
) -> int:  # pragma: no cover - compiled
    """Of ``points`` (n×2, n ≥ 1), the nearest to (ax, ay) within the first stretch of
    points within ``tolerance`` (> 0, so the nearest is in one) of the nearest distance."""
    n = points.shape[0]
    dist2 = np.empty(n)
    least = np.inf
    for i in range(n):
        dx = points[i, 0] - ax
        dy = points[i, 1] - ay
        d = dx * dx + dy * dy
        if d != d:  # NaN: NumPy's min is NaN, nothing is near, and argmin finds this one
            return i
        dist2[i] = d
        least = min(least, d)
    reach = math.sqrt(least) + tolerance
    reach2 = reach * reach
    start = 0
    while not dist2[start] <= reach2:
        start += 1
    best = start
    k = start + 1
    while k < n and dist2[k] <= reach2:
        if dist2[k] < dist2[best]:
            best = k
        k += 1
    return best

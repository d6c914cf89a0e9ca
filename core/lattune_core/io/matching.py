"""The projection's per-pose loop compiled: each pose's match near the previous one, its foot.

:func:`~.projection.project` searched a window along s with NumPy (six whole-array calls
on a hundred points) and refined each foot point in Python floats, about 20 µs a pose,
a tenth of a ROS 2 import; compiled, the same arithmetic in the same order costs about
1 µs. A pose whose window holds no point within ``recover_m`` goes back to the caller,
whose global search finds it again.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def foot(
    x: np.ndarray,
    y: np.ndarray,
    s: np.ndarray,
    theta: np.ndarray,
    kappa: np.ndarray,
    i: int,
    px: float,
    py: float,
    end_tolerance: float,
) -> tuple[float, float, int]:  # pragma: no cover - compiled
    """Arc length, signed offset and side (-1, 0, +1 beyond an end) of the foot point near i.

    The foot is found on the chords either side of point i, then refined on the
    arc the chord stands for (heading interpolated along it, bulge κ t (1 - t) ℓ² / 2),
    so that the polyline's corners cost no accuracy on a curve. A pose recorded where the
    reference ends (its last snapshot's last point) is a sample the lattune layout keeps,
    with s at the end: it counts as beyond only ahead of the end's normal by more than
    ``end_tolerance`` (its position noise, and d times the end heading's error, put it a
    few mm either side).
    """
    n = s.shape[0]
    found = False
    best_dist, best_arc, best_signed, best_side = np.inf, 0.0, 0.0, 0
    for j in (i - 1, i):
        if j < 0 or j + 1 >= n:
            continue
        ax, ay = x[j], y[j]
        ex, ey = x[j + 1] - ax, y[j + 1] - ay
        s0, seg = s[j], s[j + 1] - s[j]
        chord = math.hypot(ex, ey)
        t = ((px - ax) * ex + (py - ay) * ey) / (chord * chord)
        side = -1 if t < 0 and j == 0 else (1 if t > 1 and j + 1 == n - 1 else 0)
        if side != 0:
            b = j + 1 if side > 0 else j
            along = (px - x[b]) * math.cos(theta[b]) + (py - y[b]) * math.sin(theta[b])
            if side * along <= end_tolerance:
                side = 0
        if side != 0:  # beyond an end: along the straight extension of the end chord
            signed = (ex * (py - ay) - ey * (px - ax)) / chord
            dist = abs(signed) + abs(t - min(max(t, 0.0), 1.0)) * chord
            arc = s0 + t * seg
        else:
            curvature = (kappa[j] + kappa[j + 1]) / 2
            theta0 = theta[j]
            turn = theta[j + 1] - theta0
            cx, cy, tx, ty = ax, ay, 1.0, 0.0
            for _ in range(3):
                t = min(max(t, 0.0), 1.0)
                bulge = -curvature * t * (1 - t) * seg * seg / 2  # along the chord's left normal
                cx = ax + t * ex - bulge * ey / chord
                cy = ay + t * ey + bulge * ex / chord
                tx, ty = math.cos(theta0 + t * turn), math.sin(theta0 + t * turn)
                t += ((px - cx) * tx + (py - cy) * ty) / seg
            t = min(max(t, 0.0), 1.0)
            signed = tx * (py - cy) - ty * (px - cx)
            dist = math.hypot(px - cx, py - cy)
            arc = s0 + t * seg
        if not found or dist < best_dist:
            found = True
            best_dist, best_arc, best_signed, best_side = dist, arc, signed, side
    return best_arc, best_signed, best_side


@njit(cache=True)
def track(
    path: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    px: np.ndarray,
    py: np.ndarray,
    yaw: np.ndarray,
    k: int,
    i: int,
    search: tuple[float, float, float, float, float],
    out_s: np.ndarray,
    out_d: np.ndarray,
    out_beyond: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Poses k, k+1, … matched in order, pose k−1 at point i of ``path`` (x, y, s, θ_r, κ_r):
    each within a window along s around the previous match (``search``: its half-width in m,
    plus twice the distance moved; the point spacing; the heading gate; ``recover_m``; the
    end tolerance of :func:`foot`), at
    the nearest point whose heading is within the gate, then its foot into the outputs.
    Returns the first pose whose window holds no such point within ``recover_m`` (len(px)
    when every pose is matched)."""
    x, y, s, theta, kappa = path
    window_m, step, gate, recover_m, end_tolerance = search
    n, points = px.shape[0], s.shape[0]
    while k < n:
        moved = math.hypot(px[k] - px[k - 1], py[k] - py[k - 1])
        half = int((window_m + 2 * moved) / step) + 1
        lo, hi = max(i - half, 0), min(i + half + 1, points)
        best, nearest = lo, np.inf
        for q in range(lo, hi):  # np.argmin of the gated distances: the first least one
            heading = (theta[q] - yaw[k] + np.pi) % (2 * np.pi) - np.pi
            dist = np.inf if abs(heading) > gate else math.hypot(x[q] - px[k], y[q] - py[k])
            if dist < nearest:
                best, nearest = q, dist
        if nearest > recover_m:
            return k
        i = best
        out_s[k], out_d[k], out_beyond[k] = foot(
            x, y, s, theta, kappa, i, px[k], py[k], end_tolerance
        )
        k += 1
    return n

"""Geometry of the ROS 2 import, on plain arrays: a reference polyline and poses projected on it.

A recorded reference is a list of map points (a ``nav_msgs/Path``, stitched
trajectory snapshots, a CSV centre line, a grid planner's staircase).
:func:`path_geometry` drops repeated points, averages dense ones, fits the rest
with a smoothing spline in chord length and resamples it by arc length;
heading θ_r(s) and curvature κ_r(s) both come from the spline's derivatives, so
that map noise does not become curvature noise and dθ_r/ds = κ_r.
:func:`geometry_notes` says where the result still turns or changes curvature
faster than a road. :func:`project` then gives each pose its arc length s,
signed lateral offset d (left positive) and heading error, searching near the
previous match (a window along s and a heading gate) so that a route that
crosses or revisits itself, or a closed track whose centre line overlaps its
start, never makes s jump. Coordinates are taken relative to an origin, so map
coordinates of 10⁶ m (UTM) keep their millimetres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

DUPLICATE_M = 1e-6  # points closer than this to the previous one are the same point
MIN_DISTINCT_POINTS = 3
STEP_M = 0.1  # arc-length spacing of the resampled polyline
THIN_M = 0.5  # points closer together than this are averaged into one
HEADING_GATE = np.pi / 2  # a match must point within this of the pose's heading
WINDOW_M = 5.0  # the search window's half-width along s, plus twice the distance moved
START_TOLERANCE_M = 1.0  # a start candidate this much farther than the nearest still counts
END_TOLERANCE_M = STEP_M / 2  # a pose this little past an end of the path is at the end


class GeometryError(ValueError):
    """A reference that cannot be a path (too few distinct points, not finite)."""


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles into [-π, π)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class Fit:
    """How the spline was fitted: points given, after averaging, their spacing, residuals."""

    points: int
    fitted: int
    spacing: float  # m, median chord between the fitted points
    smoothing: float  # m, the wavelength asked for; 0: chosen by cross-validation
    rms: float  # m, distance of the fitted points from the spline
    max: float  # m

    def note(self) -> str:
        averaged = (
            f"{self.points} points averaged to {self.fitted}"
            if self.fitted < self.points
            else f"{self.points} points"
        )
        how = f"{self.smoothing:g} m wavelength" if self.smoothing > 0 else "cross-validation"
        return (
            f"{averaged} ({self.spacing:.2f} m apart) fitted by a smoothing spline ({how}): "
            f"{self.rms * 1000:.1f} mm rms, {self.max * 1000:.1f} mm at most from them"
        )


@dataclass(frozen=True, eq=False)
class PathGeometry:
    """A reference resampled by arc length: points relative to ``origin``, θ_r, κ_r.

    ``s`` starts at 0 at the reference's first point and is uniform (``STEP_M``)
    but for the last interval.
    """

    origin: tuple[float, float]
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    fit: Fit | None = None

    @property
    def length(self) -> float:
        return float(self.s[-1])


def distinct_points(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points with each repetition of the previous point dropped."""
    keep = np.ones(len(x), dtype=bool)
    keep[1:] = np.hypot(np.diff(x), np.diff(y)) > DUPLICATE_M
    return x[keep], y[keep]


def thinned(x: np.ndarray, y: np.ndarray, spacing: float = THIN_M) -> tuple[np.ndarray, np.ndarray]:
    """Points closer together than ``spacing`` averaged, a stretch of ``spacing`` m of chord each.

    A grid planner's path (a point every 5 cm, each on the costmap's grid) is a
    staircase whose chord runs up to 41 % longer than the road and whose every
    step is a turn; the mean of a metre of it is the road to a few millimetres.
    A path not denser than ``spacing / 2`` (median) is kept as it is, point for point.
    """
    steps = np.hypot(np.diff(x), np.diff(y))
    if np.median(steps) >= spacing / 2:
        return x, y
    chord = np.concatenate([[0.0], np.cumsum(steps)])
    start = np.flatnonzero(np.diff(np.floor(chord / spacing), prepend=-1.0))
    counts = np.diff(np.append(start, len(x)))
    return np.add.reduceat(x, start) / counts, np.add.reduceat(y, start) / counts


class _Curve:
    """The map curve u ↦ (x, y) of two splines in the chord parameter u, as CubicSpline's call."""

    def __init__(self, fx: Callable[..., np.ndarray], fy: Callable[..., np.ndarray]) -> None:
        self._fx, self._fy = fx, fy

    def __call__(self, u: np.ndarray, nu: int = 0) -> np.ndarray:
        return np.column_stack([self._fx(u, nu), self._fy(u, nu)])


def _smoothing_splines(
    u: np.ndarray, coordinates: tuple[np.ndarray, ...], smoothing: float
) -> list[Callable[..., np.ndarray]]:
    """A cubic smoothing spline of each of ``coordinates`` over ``u``; λ from ``smoothing`` or
    the data, the natural-spline basis built once for all (:class:`~.gcv.NaturalBasis`).

    ``smoothing`` > 0 is the wavelength (m) the spline passes at half amplitude:
    with points every h, Σ(yᵢ − f)² + λ∫f''² filters a wave of angular frequency ω
    by 1 / (1 + λhω⁴), so λ = (L / 2π)⁴ / h. ``smoothing`` = 0 leaves λ to
    generalised cross-validation on the data (SciPy's criterion, evaluated by
    :meth:`~lattune_core.io.gcv.NaturalBasis.gcv_lambda`), one λ a coordinate: a
    clean path is then interpolated, a noisy one smoothed as far as its noise asks.
    """
    if len(u) < _SPLINE_MIN_POINTS:
        return [CubicSpline(u, values) for values in coordinates]
    from .gcv import NaturalBasis  # numba: loaded with the first spline fitted

    basis = NaturalBasis(u)
    if smoothing > 0:
        spacing = float(np.median(np.diff(u)))
        lam = (smoothing / (2 * np.pi)) ** 4 / spacing
        return [basis.spline(values, lam) for values in coordinates]
    return [basis.spline(values, basis.gcv_lambda(values)) for values in coordinates]


_SPLINE_MIN_POINTS = 5  # make_smoothing_spline needs five; fewer are interpolated


def path_geometry(
    x: np.ndarray,
    y: np.ndarray,
    *,
    origin: tuple[float, float] | None = None,
    step: float = STEP_M,
    smoothing: float = 0.0,
) -> PathGeometry:
    """The reference through map points ``x``, ``y`` (float64, any size), resampled by arc length.

    ``origin`` (default: the first point) is subtracted before anything else.
    Points denser than ``THIN_M`` are averaged (:func:`thinned`), the rest fitted
    by a smoothing spline per coordinate in chord length (``smoothing``: see
    :func:`_smoothing_splines`). θ_r is the spline's tangent angle and κ_r its
    curvature: one curve's, so that dθ_r/ds = κ_r as the planner's model assumes
    (no smoothing of κ_r alone, which made the two disagree). Raises GeometryError for fewer
    than 3 distinct points or non-finite values.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise GeometryError("has a point that is not finite")
    if len(x) == 0:
        raise GeometryError("has no points")
    ox, oy = origin if origin is not None else (float(x[0]), float(y[0]))
    px, py = distinct_points(x - ox, y - oy)
    if len(px) < MIN_DISTINCT_POINTS:
        raise GeometryError(
            f"has {len(px)} distinct point(s) of {len(x)}; a reference needs at least "
            f"{MIN_DISTINCT_POINTS}"
        )
    tx, ty = thinned(px, py)
    if len(tx) < MIN_DISTINCT_POINTS:  # a path shorter than three stretches: keep its points
        tx, ty = px, py
    chord = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(tx), np.diff(ty)))])
    spline = _Curve(*_smoothing_splines(chord, (tx, ty), smoothing))
    s, u = _arc_length_grid(
        spline, float(chord[-1]), max(4 * int(chord[-1] / step), 8 * len(tx)), step
    )
    # Position, heading and curvature a block at a time: a long route's geometry needs
    # memory for its five columns, not for the spline's three derivatives (nor
    # np.unwrap's temporaries) at every point. Each block is unwrapped from the last
    # heading before it, then offset by the turns unwrapped so far.
    n = len(u)
    gx, gy, theta, kappa = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    last: tuple[float, float] | None = None  # the previous block's last raw and unwrapped heading
    for lo in range(0, n, _BLOCK):
        part = slice(lo, min(lo + _BLOCK, n))
        points, first, second = spline(u[part]), spline(u[part], 1), spline(u[part], 2)
        gx[part], gy[part] = points[:, 0], points[:, 1]
        heading = np.arctan2(first[:, 1], first[:, 0])
        if last is None:
            theta[part] = np.unwrap(heading)
        else:
            raw, unwrapped = last
            theta[part] = np.unwrap(np.concatenate([[raw], heading]))[1:] + (unwrapped - raw)
        last = float(heading[-1]), float(theta[part.stop - 1])
        cross = first[:, 0] * second[:, 1] - first[:, 1] * second[:, 0]
        kappa[part] = cross / np.hypot(first[:, 0], first[:, 1]) ** 3
    residual = np.hypot(*(spline(chord) - np.column_stack([tx, ty])).T)
    fit = Fit(
        len(px),
        len(tx),
        float(np.median(np.diff(chord))),
        smoothing,
        float(np.sqrt(np.mean(residual**2))),
        float(residual.max()),
    )
    return PathGeometry((ox, oy), s, gx, gy, theta, kappa, fit)


def extended(path: PathGeometry, length: float) -> PathGeometry:
    """``path`` going on straight along its end tangent for ``length`` m (whole ``STEP_M`` steps).

    A recorded reference samples the road every few metres, so its last point can fall up to
    one spacing short of where the driver went; the planner extends the reference straight
    past its end, and so does this (θ_r held, κ_r = 0: the spline's natural end is straight).
    """
    steps = int(np.ceil(length / STEP_M - 1e-9))
    if steps <= 0:
        return path
    along = STEP_M * np.arange(1, steps + 1)
    heading = float(path.theta[-1])
    return PathGeometry(
        path.origin,
        np.concatenate([path.s, path.s[-1] + along]),
        np.concatenate([path.x, path.x[-1] + along * np.cos(heading)]),
        np.concatenate([path.y, path.y[-1] + along * np.sin(heading)]),
        np.concatenate([path.theta, np.full(steps, heading)]),
        np.concatenate([path.kappa, np.zeros(steps)]),
        path.fit,
    )


ROAD_MAX_KAPPA = 0.2  # 1/m: a radius of 5 m, a hairpin's inside
ROAD_MAX_KAPPA_RATE = 0.05  # 1/m²: into R 7 m within 3 m, quicker than any road's clothoid
UNSMOOTH_SHARE = 0.1  # of a path beyond the curvature limit: no road, but a tangle


def geometry_notes(path: PathGeometry, limit: float = 1.0) -> list[str]:
    """What the smoothed reference does that a road does not, with where; refused beyond ``limit``.

    A curvature beyond ``limit`` (1/m) after smoothing over more than
    ``UNSMOOTH_SHARE`` of the path is a path no smoothing makes a road of (a
    zig-zag, points out of order): GeometryError. Curvature or its rate along s
    beyond a road's (``ROAD_MAX_KAPPA``, ``ROAD_MAX_KAPPA_RATE``) elsewhere, a cusp
    where a robot turned on the spot say, is noted with the first place, for the
    user to check the map or the smoothing; poses turning that tight are left out.
    """
    notes = []
    ox, oy = path.origin

    def where(i: int) -> str:
        return f"s={path.s[i]:.1f} m (map x={path.x[i] + ox:.2f}, y={path.y[i] + oy:.2f})"

    kappa = np.abs(path.kappa)
    worst = int(kappa.argmax())
    beyond = kappa > limit
    if np.count_nonzero(beyond) > UNSMOOTH_SHARE * len(kappa):
        first = int(np.flatnonzero(beyond)[0])
        raise GeometryError(
            f"cannot be made smooth: after smoothing its curvature is still beyond {limit:g} 1/m "
            f"(a radius under {1 / limit:g} m) over {100 * beyond.mean():.0f} % of its "
            f"{path.length:.1f} m, first at {where(first)}, up to {kappa[worst]:.3g} 1/m: "
            "points out of order, or a zig-zag? (try a larger [import] smoothing)"
        )
    tight = np.flatnonzero(kappa > ROAD_MAX_KAPPA)
    if tight.size:
        notes.append(
            f"its curvature exceeds {ROAD_MAX_KAPPA:g} 1/m (a radius under "
            f"{1 / ROAD_MAX_KAPPA:g} m) over {tight.size * STEP_M:.1f} m, first at "
            f"{where(int(tight[0]))}, up to {kappa[worst]:.3g} 1/m at {where(worst)}"
        )
    rate = np.abs(np.diff(path.kappa) / np.diff(path.s))
    quick = np.flatnonzero(rate > ROAD_MAX_KAPPA_RATE)
    if quick.size:
        notes.append(
            f"its curvature changes faster than {ROAD_MAX_KAPPA_RATE:g} 1/m² (a road's "
            f"transition) over {quick.size * STEP_M:.1f} m, first at {where(int(quick[0]))}, "
            f"up to {rate.max():.3g} 1/m²"
        )
    return notes


_BLOCK = 1 << 13  # spline evaluations at a time: their temporaries stay ~1 MB


def _arc_length_grid(
    spline: Callable[..., np.ndarray], total_u: float, n_fine: int, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """Arc lengths s every ``step`` from 0 (the last interval ≥ step / 2, then the end) and
    the spline parameter u at each.

    The length is measured on ``n_fine`` chords of the spline, evaluated a block at a
    time, so a long route's geometry needs memory for its grid, not for the fine chords.
    """
    s_parts, u_parts = [], []
    offset, k = 0.0, 0
    for lo in range(0, n_fine, _BLOCK):
        fine_u = total_u * np.arange(lo, min(lo + _BLOCK, n_fine) + 1) / n_fine
        fine = spline(fine_u)
        fine_s = offset + np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(fine, axis=0).T))])
        stop = int(fine_s[-1] // step) + 1  # grid points k·step ≤ the block's end
        targets = step * np.arange(k, stop)
        s_parts.append(targets)
        u_parts.append(np.interp(targets, fine_s, fine_u))
        offset, k = float(fine_s[-1]), stop
    s, u = np.concatenate(s_parts), np.concatenate(u_parts)
    keep = s < offset - step / 2 if len(s) > 1 else s < offset  # the end is appended below
    keep[0] = True
    return np.append(s[keep], offset), np.append(u[keep], total_u)


@dataclass(frozen=True, eq=False)
class Projection:
    """Per pose: arc length, signed offset (left positive), heading error, where it lies.

    ``beyond`` is -1 for a pose before the reference's start, +1 past its end, 0 on
    it; ``theta`` is the pose's heading in the reference's heading frame
    (θ_r(s) + heading error), ``recovered`` marks poses found by a new global search.
    """

    s: np.ndarray
    d: np.ndarray
    heading_error: np.ndarray
    theta: np.ndarray
    beyond: np.ndarray
    recovered: np.ndarray


def _candidates(
    path: PathGeometry, lo: int, hi: int, px: float, py: float, yaw: float
) -> np.ndarray:
    """Distances from the pose to points lo..hi-1, with points failing the heading gate at inf."""
    dist = np.hypot(path.x[lo:hi] - px, path.y[lo:hi] - py)
    gate = np.abs(wrap(path.theta[lo:hi] - yaw)) > HEADING_GATE
    return np.where(gate, np.inf, dist)


def _global(path: PathGeometry, px: float, py: float, yaw: float) -> int:
    """The first point along s among those nearly as near as the nearest, heading-gated."""
    dist = _candidates(path, 0, len(path.s), px, py, yaw)
    if not np.isfinite(dist).any():
        dist = np.hypot(path.x - px, path.y - py)
    near = np.flatnonzero(dist <= dist.min() + START_TOLERANCE_M)
    # Of several stretches that pass near (a closed track's overlap), the first one along s.
    breaks = np.flatnonzero(np.diff(near) > 1)
    run = near[: breaks[0] + 1] if breaks.size else near
    return int(run[np.argmin(dist[run])])


def project(
    path: PathGeometry,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    *,
    recover_m: float = 10.0,
) -> Projection:
    """Project poses (map x, y and heading yaw, in the path's frame) onto ``path`` in order.

    The first pose is found by a global search; each next one within a window
    along s around the previous match (``WINDOW_M`` plus twice the distance
    moved), among points whose heading is within ``HEADING_GATE`` of the pose's.
    When the window has no such point within ``recover_m``, a global search
    starts again (marked in ``recovered``).
    """
    ox, oy = path.origin
    px_all = np.asarray(x, dtype=np.float64) - ox
    py_all = np.asarray(y, dtype=np.float64) - oy
    yaw = np.asarray(yaw, dtype=np.float64)
    n = len(px_all)
    s = np.empty(n)
    d = np.empty(n)
    beyond = np.zeros(n, dtype=np.int8)
    recovered = np.zeros(n, dtype=bool)
    from .matching import foot, track  # numba: loaded with the first projection

    step = float(path.s[1] - path.s[0]) if len(path.s) > 1 else STEP_M
    arrays = (path.x, path.y, path.s, path.theta, path.kappa)
    search = (WINDOW_M, step, HEADING_GATE, float(recover_m), END_TOLERANCE_M)
    k = 0
    while k < n:  # a global search for the first pose and each one lost, then the window's
        px, py = float(px_all[k]), float(py_all[k])
        i = _global(path, px, py, float(yaw[k]))
        recovered[k] = k > 0
        s[k], d[k], beyond[k] = foot(*arrays, i, px, py, END_TOLERANCE_M)
        k = track(arrays, px_all, py_all, yaw, k + 1, i, search, s, d, beyond)
    theta_r = np.interp(s, path.s, path.theta)
    heading_error = wrap(yaw - theta_r)
    return Projection(s, d, heading_error, theta_r + heading_error, beyond, recovered)

"""Autoware's reference trajectory for its lateral MPC, prepared as the node prepares it.

Ported from autoware.universe ``control/autoware_mpc_lateral_controller`` (b8ce82e):
``MPC::setReferenceTrajectory`` (mpc.cpp 199-277: resampling by distance, the optional
moving-average path filter, yaw from x, y, the two three-point curvatures, vx = 0 at the
last point and one more point 100 s later), ``MPC::applyVelocityDynamicsFilter`` (410-433),
``getData``'s nearest pose, ``getPredictionDeltaTime`` (698-730),
``resampleMPCTrajectoryByTime`` and ``updateStateForDelayCompensation``'s look-ups, with
the helpers of mpc_utils.cpp (``resampleMPCTrajectoryByDistance``,
``calcTrajectoryYawFromXY``, ``calcTrajectoryCurvature``, ``calcMPCTrajectoryTime``,
``dynamicSmoothingVelocity``, ``calcStopDistance``), lowpass_filter.cpp's
``MoveAverageFilter::filt_vector``, autoware_utils' ``calc_curvature`` (Menger curvature)
and ``normalize_radian``, and autoware_interpolation's ``spline`` (natural cubic, solved
by the Thomas algorithm as there) and ``lerp``.

What the node's trajectory is here: the drive's :class:`~lattune_core.reference.ReferencePath`
(its knots, x and y integrated exactly from its piecewise-linear heading θ_r(s)) with the
planned speed at each knot, which a drive does not record: it is the speed the car had
when it first reached the knot (the recorded speed, the last one past the recording's end).
The node re-prepares the trajectory at every control step from the ego's position, so
this does too, in a window around the ego wide enough that every value the MPC reads is
the one the whole trajectory gives (the spans of the filter and of the curvature, and the
horizon's reach, are inside it). Choices where the node's answer turns on rounding:

- the ego sits on a resampled point (the resampling starts there); its nearest segment,
  which Autoware picks by the sign of a zero offset, is the one ahead (the velocity
  filter's start), and its nearest pose is that point;
- the ego's station on the trajectory is its recorded arc length, projected on the chord
  of its segment (the projection of its lateral offset, at most d·κ·0.5 m, is not added).

The lateral error is then exactly ``c·d + e`` (d the plant's offset from the drive's
path, ``c`` the cosine of the two headings, ``e`` the resampled trajectory's offset from
it at the ego), the heading error θ − ψ with ψ the nearest pose's yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .filtering import MIN_SPEED, TrajectoryFilteringParam

MIN_DT = 1.0e-4  # s, calcMPCTrajectoryTime's floor between two points
EXTRA_TIME = 100.0  # s, the point added at the end "to make the mpc stable"
_EPS = 2.220446049250313e-16  # std::numeric_limits<double>::epsilon()
_FAR = 1 << 40  # a trajectory end outside the window: no end rule reaches the used points


class CurvatureError(ValueError):
    """calc_curvature's "points are too close for curvature calculation"."""


# -- the helpers, one Autoware function each ------------------------------------------


@nb.njit(cache=True)
def _menger(x1, y1, x2, y2, x3, y3):
    """calc_curvature, and whether it is defined (Autoware throws below 1e-10)."""
    denominator = math.hypot(x1 - x2, y1 - y2) * math.hypot(x2 - x3, y2 - y3)
    denominator *= math.hypot(x3 - x1, y3 - y1)
    if abs(denominator) < 1e-10:
        return 0.0, False
    return 2.0 * ((x2 - x1) * (y3 - y1) - (y2 - y1) * (x3 - x1)) / denominator, True


def menger_curvature(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> float:
    """autoware_utils::calc_curvature: 2 (p2 − p1) × (p3 − p1) / (|p1p2| |p2p3| |p3p1|).

    Positive to the left; :class:`CurvatureError` where Autoware throws.
    """
    x1, y1, x2, y2, x3, y3 = (float(v) for v in (p1[0], p1[1], p2[0], p2[1], p3[0], p3[1]))
    value, ok = _menger(x1, y1, x2, y2, x3, y3)
    if not ok:
        raise CurvatureError("points are too close for curvature calculation")
    return value


@nb.njit(cache=True)
def _curvature_at(x, y, i, span, first, last):
    """calcTrajectoryCurvature's value at ``i``: p(i − L), p(i), p(i + L), the ends copied.

    ``first``/``last``: the trajectory's end indices (beyond the arrays when the window
    does not reach them); too-close points give 0, as Autoware catches its throw.
    """
    c = min(max(i, first + span), last - span)
    value, ok = _menger(x[c - span], y[c - span], x[c], y[c], x[c + span], y[c + span])
    return value if ok else 0.0


def trajectory_curvature(x: np.ndarray, y: np.ndarray, num: int) -> np.ndarray:
    """calcTrajectoryCurvature over a whole trajectory: L = min(num, ⌊(n − 1)/2⌋)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    n = len(x)
    span = min(num, math.floor(0.5 * (n - 1)))
    return np.array([_curvature_at(x, y, i, span, 0, n - 1) for i in range(n)])


@nb.njit(cache=True)
def _average_at(u, i, num, first, last):
    """MoveAverageFilter::filt_vector at ``i``: the mean of ±num, shrinking at the ends."""
    half = num
    if i - num < first or i + num > last:
        half = min(i - first, last - i)
    total = 0.0
    count = 0.0
    for j in range(-half, half + 1):
        total += u[i + j]
        count += 1.0
    return total / count


def move_average(num: int, u: np.ndarray) -> np.ndarray | None:
    """MoveAverageFilter::filt_vector; None where it returns false (fewer values than num)."""
    u = np.asarray(u, float)
    if len(u) < num:
        return None
    return np.array([_average_at(u, i, num, 0, len(u) - 1) for i in range(len(u))])


@nb.njit(cache=True)
def _yaw_at(x, y, i, first, last):
    """calcTrajectoryYawFromXY (forward): atan2 of the central difference, the ends copied."""
    c = min(max(i, first + 1), last - 1)
    return math.atan2(y[c + 1] - y[c - 1], x[c + 1] - x[c - 1])


def yaw_from_xy(x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """calcTrajectoryYawFromXY over a trajectory; fewer than three points keep their yaw."""
    yaw = np.asarray(yaw, float).copy()
    if len(yaw) < 3:
        return yaw
    x, y = np.asarray(x, float), np.asarray(y, float)
    return np.array([_yaw_at(x, y, i, 0, len(x) - 1) for i in range(len(x))])


def normalize_radian(value: float) -> float:
    """autoware_utils::normalize_radian: into [−π, π)."""
    folded = math.fmod(value, 2.0 * math.pi)
    if -math.pi <= folded < math.pi:
        return folded
    return folded - math.copysign(2.0 * math.pi, folded)


def monotonic_angle(angle: np.ndarray) -> np.ndarray:
    """convertEulerAngleToMonotonic: each step normalised, then accumulated."""
    out = np.asarray(angle, float).copy()
    for i in range(1, len(out)):
        out[i] = out[i - 1] + normalize_radian(out[i] - out[i - 1])
    return out


@nb.njit(cache=True)
def _thomas(a, b, c, d):
    """autoware_interpolation's solve_tridiagonal_matrix_algorithm."""
    n = d.shape[0]
    if n == 1:
        return d / b
    c_prime = np.zeros(n)
    d_prime = np.zeros(n)
    x = np.zeros(n)
    c_prime[0] = c[0] / b[0]
    d_prime[0] = d[0] / b[0]
    for i in range(1, n):
        m = 1.0 / (b[i] - a[i - 1] * c_prime[i - 1])
        c_prime[i] = c[i] * m if i < n - 1 else 0.0
        d_prime[i] = (d[i] - a[i - 1] * d_prime[i - 1]) * m
    x[n - 1] = d_prime[n - 1]
    for i in range(n - 2, -1, -1):
        x[i] = d_prime[i] - c_prime[i] * x[i + 1]
    return x


@nb.njit(cache=True)
def spline_coefficients(keys, values):
    """SplineInterpolation::calcSplineCoefficients: natural cubic, (4, n − 1) as a, b, c, d."""
    n = keys.shape[0]
    out = np.zeros((4, n - 1))
    if n == 2:
        out[2, 0] = (values[1] - values[0]) / (keys[1] - keys[0])
        out[3, 0] = values[0]
        return out
    h = keys[1:] - keys[:-1]
    y_diff = values[1:] - values[:-1]
    v = np.zeros(n)
    rhs = 6.0 * (y_diff[1:] / h[1:] - y_diff[:-1] / h[:-1])
    # a and c are h[1:n-2] (the padding of c is never read)
    v[1 : n - 1] = _thomas(h[1 : n - 1], 2.0 * (h[:-1] + h[1:]), np.append(h[1 : n - 1], 0.0), rhs)
    for i in range(n - 1):
        out[0, i] = (v[i + 1] - v[i]) / 6.0 / h[i]
        out[1, i] = v[i] / 2.0
        out[2, i] = y_diff[i] / h[i] - h[i] * (2.0 * v[i] + v[i + 1]) / 6.0
        out[3, i] = values[i]
    return out


@nb.njit(cache=True)
def _spline_at(keys, coef, query):
    """getSplineInterpolatedValue: the segment lower_bound − 1, clamped."""
    i = min(max(np.searchsorted(keys, query) - 1, 0), keys.shape[0] - 2)
    dx = query - keys[i]
    return coef[0, i] * dx * dx * dx + coef[1, i] * dx * dx + coef[2, i] * dx + coef[3, i]


def spline(keys: np.ndarray, values: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """autoware::interpolation::spline (queries inside the keys, as it requires)."""
    keys, values = np.asarray(keys, float), np.asarray(values, float)
    coef = spline_coefficients(keys, values)
    lo, hi = keys[0], keys[-1]
    return np.array([_spline_at(keys, coef, min(max(float(q), lo), hi)) for q in queries])


@nb.njit(cache=True)
def _lerp_at(keys, values, query, count):
    """autoware::interpolation::lerp over the first ``count`` keys (the query cropped)."""
    query = min(max(query, keys[0]), keys[count - 1])
    i = min(max(np.searchsorted(keys[:count], query) - 1, 0), count - 2)
    ratio = (query - keys[i]) / (keys[i + 1] - keys[i])
    return values[i] + (values[i + 1] - values[i]) * ratio


@nb.njit(cache=True)
def _resample(arc, xc, yc, rvx, pos, count, x, y, vx):
    """x, y by spline and vx by lerp at the increasing arc lengths ``pos``: the segment of
    each is get_index's and lerp's (lower_bound − 1, clamped), found by walking on."""
    last = arc.shape[0] - 2
    i = min(max(np.searchsorted(arc, pos[0]) - 1, 0), last)
    for w in range(count):
        q = pos[w]
        while i < last and arc[i + 1] < q:
            i += 1
        dx = q - arc[i]
        x[w] = xc[0, i] * dx * dx * dx + xc[1, i] * dx * dx + xc[2, i] * dx + xc[3, i]
        y[w] = yc[0, i] * dx * dx * dx + yc[1, i] * dx * dx + yc[2, i] * dx + yc[3, i]
        v = min(max(q, arc[0]), arc[last + 1])
        ratio = (v - arc[i]) / (arc[i + 1] - arc[i])
        vx[w] = rvx[i] + (rvx[i + 1] - rvx[i]) * ratio


@nb.njit(cache=True)
def _lerp_curvature(tt, count, when, x, y, jb, span, first, last, cache):
    """lerp of a curvature at time ``when`` from the ego's point on; the two points it reads
    are computed into ``cache`` (NaN: not yet). The two points past the last (its copy and
    the one 100 s on) have the last one's curvature."""
    when = min(max(when, tt[0]), tt[count - 1])
    i = min(max(np.searchsorted(tt[:count], when) - 1, 0), count - 2)
    ends = np.empty(2)
    for e in range(2):
        w = min(jb + i + e, cache.shape[0] - 1)
        if math.isnan(cache[w]):
            cache[w] = _curvature_at(x, y, w, span, first, last)
        ends[e] = cache[w]
    ratio = (when - tt[i]) / (tt[i + 1] - tt[i])
    return ends[0] + (ends[1] - ends[0]) * ratio


@nb.njit(cache=True)
def _times(x, y, vx, start, stop, t):
    """calcMPCTrajectoryTime from ``start`` (t[start] given) to ``stop``."""
    for i in range(start, stop - 1):
        dist = math.hypot(x[i] - x[i + 1], y[i] - y[i + 1])
        t[i + 1] = t[i] + max(dist / max(abs(vx[i]), MIN_SPEED), MIN_DT)


def trajectory_time(x: np.ndarray, y: np.ndarray, vx: np.ndarray) -> np.ndarray:
    """calcMPCTrajectoryTime: t_{i+1} = t_i + max(|p_i p_{i+1}| / max(|vx_i|, 0.1), 1e-4)."""
    x, y, vx = (np.asarray(a, float) for a in (x, y, vx))
    t = np.zeros(len(x))
    _times(x, y, vx, 0, len(x), t)
    return t


@nb.njit(cache=True)
def _smooth(x, y, vx, start, stop, v0, acc_lim, tau):
    """dynamicSmoothingVelocity on [start, stop): the ego's speed on the segment's ends,
    then a first-order lag of τ, |dv| ≤ acc_lim dt."""
    curr = v0
    vx[start] = v0
    if stop - start > 1:
        vx[start + 1] = v0
    for i in range(start + 2, stop):
        ds = math.hypot(x[i] - x[i - 1], y[i] - y[i - 1])
        dt = ds / max(abs(curr), _EPS)
        a = tau / max(tau + dt, _EPS)
        updated = a * curr + (1.0 - a) * vx[i]
        dv = max(-acc_lim * dt, min(acc_lim * dt, updated - curr))
        curr = curr + dv
        vx[i] = curr


def smooth_velocity(
    x: np.ndarray,
    y: np.ndarray,
    vx: np.ndarray,
    start_seg: int,
    v0: float,
    acc_lim: float,
    tau: float,
) -> tuple[np.ndarray, np.ndarray]:
    """dynamicSmoothingVelocity then calcMPCTrajectoryTime: (vx, relative_time)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    v = np.asarray(vx, float).copy()
    _smooth(x, y, v, start_seg, len(v), v0, acc_lim, tau)
    return v, trajectory_time(x, y, v)


def stop_distance(x: np.ndarray, y: np.ndarray, vx: np.ndarray, origin: int) -> float:
    """calcStopDistance: the distance from point ``origin`` to the first stop ahead.

    At a stopped origin, minus the distance back over the stopped points before it; the
    speeds are float32 in the message and "stopped" is below float32's epsilon. The node
    at b8ce82e no longer calls it (isStoppedState's note: the stop-line distance was
    dropped); it is the function Autoware's test_mpc_utils.cpp checks.
    """
    zero = float(np.finfo(np.float32).eps)
    v = np.asarray(vx, np.float32)
    total = 0.0
    if abs(float(v[origin])) > zero:
        for i in range(origin + 1, len(v) - 1):
            total += math.hypot(x[i] - x[i - 1], y[i] - y[i - 1])
            if abs(float(v[i])) < zero:
                break
        return total
    for i in range(origin - 1, 0, -1):
        if abs(float(v[i])) > zero:
            break
        total -= math.hypot(x[i] - x[i + 1], y[i] - y[i + 1])
    return total


# -- the trajectory the node's MPC reads at each control step ------------------------


@dataclass(frozen=True, eq=False)
class RawTrajectory:
    """The trajectory as the node receives it: points, planned speed, a spline of x and y."""

    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    arc: np.ndarray  # calcMPCTrajectoryArcLength: cumulative chord length
    x_coef: np.ndarray
    y_coef: np.ndarray


def path_points(s: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x, y of a path whose heading is linear in s between knots, exactly (from 0, 0)."""
    ds = np.diff(s)
    turn = np.diff(theta)
    mean = 0.5 * (theta[1:] + theta[:-1])
    chord = ds * np.sinc(turn / (2.0 * np.pi))  # ∫cos(θ0 + a u) du over a linear θ
    x = np.concatenate([[0.0], np.cumsum(chord * np.cos(mean))])
    y = np.concatenate([[0.0], np.cumsum(chord * np.sin(mean))])
    return x, y


def raw_trajectory(s: np.ndarray, theta: np.ndarray, vx: np.ndarray) -> RawTrajectory:
    """The node's input trajectory at the path's knots (convertToMPCTrajectory); the
    planned speed is a float32 in the message (longitudinal_velocity_mps)."""
    x, y = path_points(np.asarray(s, float), np.asarray(theta, float))
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    planned = np.asarray(vx, np.float32).astype(float)
    return RawTrajectory(
        x, y, planned, arc, spline_coefficients(arc, x), spline_coefficients(arc, y)
    )


def ego_on_path(
    s: np.ndarray, theta: np.ndarray, raw: RawTrajectory, s_ego: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The ego's point on the path (x, y), its heading θ_r and its station on the chords.

    The station is calcLongitudinalOffsetToSegment's: the arc length of its segment's start
    plus the point's projection on the segment.
    """
    seg = np.clip(np.searchsorted(s, s_ego, side="right") - 1, 0, len(s) - 2)
    part = np.clip(s_ego - s[seg], 0.0, None)
    rate = (theta[seg + 1] - theta[seg]) / (s[seg + 1] - s[seg])
    heading = theta[seg] + rate * part
    mean = theta[seg] + 0.5 * rate * part
    chord = part * np.sinc(rate * part / (2.0 * np.pi))
    # past the path's end the point goes on straight (its last heading), as the path does
    beyond = s_ego > s[-1]
    heading = np.where(beyond, theta[-1], heading)
    ex = raw.x[seg] + chord * np.cos(mean)
    ey = raw.y[seg] + chord * np.sin(mean)
    sx, sy = raw.x[seg + 1] - raw.x[seg], raw.y[seg + 1] - raw.y[seg]
    length = np.hypot(sx, sy)
    station = raw.arc[seg] + ((ex - raw.x[seg]) * sx + (ey - raw.y[seg]) * sy) / length
    return ex, ey, heading, station


@nb.njit(cache=True)
def _prepare_tick(station, v_ego, ex, ey, heading, rvx, arc, xc, yc, vmax, ip, fp, out):
    """One control step's reference; False where the node's MPC would find none.

    ``out`` rows: [dt], vx (N), k (N), smooth_k (N), delay v (nd), delay k (nd),
    [ψ, c, e]. iparams: smoothing, num, L_traj, L_ref, N, nd; fparams: Δ, acc_lim, τ_v,
    prediction_dt, input_delay, min_prediction_length, ctrl_period.
    """
    smoothing, num, l_traj, l_ref, n_h, nd = ip[0] != 0, ip[1], ip[2], ip[3], ip[4], ip[5]
    step, acc_lim, tau_v, dt_min, delay, min_len, cp = (
        fp[0],
        fp[1],
        fp[2],
        fp[3],
        fp[4],
        fp[5],
        fp[6],
    )
    total = arc[-1]
    span = max(l_traj, l_ref)
    num_eff = num if smoothing else 0
    margin = 2 * num_eff + span + 3
    # the points behind the ego: Autoware's loop, from the ego back (the nearest ones)
    s_back = min(max(station, 0.0), total - 1e-6)
    back = np.empty(margin + 1)
    kb = 0
    first_true = False
    s = s_back
    while True:
        if s < 0.0:  # Autoware loops while 0 <= s
            first_true = True
            break
        if kb > margin:
            break
        back[kb] = s
        kb += 1
        s -= step
    # the horizon reaches min_prediction_length or its N − 1 steps of prediction_dt past the
    # delay, at a speed the filter keeps below the planned maximum and v_ego + acc_lim t
    span_t = delay + (n_h - 1) * dt_min + cp
    speed = abs(v_ego)
    reach = max(min_len, min(max(speed, vmax) * span_t, (speed + 0.5 * acc_lim * span_t) * span_t))
    reach += 2.0
    while True:
        ahead = int(reach / step) + margin + 4
        pos = np.empty(kb + ahead + 2)
        for i in range(kb):
            pos[i] = back[kb - 1 - i]
        n_w = kb
        s = max(station, 0.0) + step
        last_true = False
        while True:
            if not s < total:
                last_true = True
                break
            if n_w - kb >= ahead:
                break
            pos[n_w] = s
            n_w += 1
            s += step
        jb = kb - 1
        first = 0 if first_true else -_FAR
        last = n_w - 1 if last_true else _FAR
        size = last - first + 1
        x = np.empty(n_w + 1)
        y = np.empty(n_w + 1)
        vx = np.empty(n_w + 1)
        _resample(arc, xc, yc, rvx, pos, n_w, x, y, vx)
        if smoothing and size > 2 * num:
            fx, fy, fv = np.empty(n_w + 1), np.empty(n_w + 1), np.empty(n_w + 1)
            for i in range(n_w):
                half = num
                if i - num < first or i + num > last:
                    half = min(i - first, last - i)
                if i - half < 0 or i + half > n_w - 1:  # outside the part the MPC reads
                    fx[i] = fy[i] = fv[i] = np.nan
                    continue
                fx[i] = _average_at(x, i, num, first, last)
                fy[i] = _average_at(y, i, num, first, last)
                fv[i] = _average_at(vx, i, num, first, last)
            x, y, vx = fx, fy, fv
        valid_end = n_w - 1 if last_true else n_w - 1 - (num_eff + span + 2)
        if jb + 1 > valid_end:
            if last_true:
                return False
            reach *= 2.0
            continue
        # the curvatures, the last point's stop and its copy (setReferenceTrajectory)
        sizes = min(size - 1, _FAR)
        lt = min(l_traj, sizes // 2)
        lr = min(l_ref, sizes // 2)
        # the curvatures (computed where the look-ups read them), the last point's stop
        # and its copy (setReferenceTrajectory)
        k = np.full(n_w, np.nan)
        sk = np.full(n_w, np.nan)
        stop = valid_end + 1
        if last_true:
            vx[n_w - 1] = 0.0
            x[n_w] = x[n_w - 1]
            y[n_w] = y[n_w - 1]
            vx[n_w] = 0.0
            stop = n_w + 1
        # applyVelocityDynamicsFilter: from the ego's segment, then the time
        _smooth(x, y, vx, jb, stop, v_ego, acc_lim, tau_v)
        t = np.empty(stop + 1)
        t[jb] = 0.0
        _times(x, y, vx, jb, stop, t)
        count = stop - jb
        if last_true:  # the point 100 s on, vx = 0
            t[stop] = t[stop - 1] + EXTRA_TIME
            vx_f = np.append(vx[jb:stop], 0.0)
            count += 1
        else:
            vx_f = vx[jb:stop].copy()
        tt = t[jb : jb + count].copy()
        xx = np.append(x[jb:stop], x[stop - 1])
        yy = np.append(y[jb:stop], y[stop - 1])
        # getPredictionDeltaTime's target: min_prediction_length past the nearest point
        target = np.nan
        sum_dist = 0.0
        for i in range(1, count):
            segment = math.hypot(xx[i] - xx[i - 1], yy[i] - yy[i - 1])
            sum_dist += segment
            if min_len < sum_dist:
                ratio = (min_len - (sum_dist - segment)) / segment
                at_i = tt[i] - EXTRA_TIME if (last_true and i == count - 1) else tt[i]
                target = tt[i - 1] + (at_i - tt[i - 1]) * ratio
                break
        if math.isnan(target):
            if not last_true:
                reach *= 2.0
                continue
            target = tt[count - 1] - EXTRA_TIME
        dt = max((target - delay) / (n_h - 1), dt_min)
        if not last_true and tt[count - 1] < delay + (n_h - 1) * dt:
            reach *= 2.0
            continue
        out[0] = dt
        for i in range(n_h):
            when = delay + i * dt
            out[1 + i] = _lerp_at(tt, vx_f, when, count)
            out[1 + n_h + i] = _lerp_curvature(tt, count, when, x, y, jb, lt, first, last, k)
            out[1 + 2 * n_h + i] = _lerp_curvature(tt, count, when, x, y, jb, lr, first, last, sk)
        when = 0.0
        base = 1 + 3 * n_h
        for m in range(nd):
            out[base + m] = _lerp_at(tt, vx_f, when, count)
            out[base + nd + m] = _lerp_curvature(tt, count, when, x, y, jb, lt, first, last, k)
            when += cp
        # the nearest pose: the ego's point, its yaw from x, y
        if size < 3:
            return False
        psi = _yaw_at(x, y, jb, first, last)
        psi += 2.0 * math.pi * round((heading - psi) / (2.0 * math.pi))
        base += 2 * nd
        out[base] = psi
        out[base + 1] = math.cos(psi - heading)
        out[base + 2] = -math.sin(psi) * (ex - x[jb]) + math.cos(psi) * (ey - y[jb])
        return True


@nb.njit(cache=True, nogil=True)
def _prepare_ticks(stations, speeds, ex, ey, heading, rvx, arc, xc, yc, vmax, ip, fp, out):
    failed = -1
    for j in range(stations.shape[0]):
        ok = _prepare_tick(
            stations[j], speeds[j], ex[j], ey[j], heading[j], rvx, arc, xc, yc, vmax, ip, fp, out[j]
        )
        if not ok and failed < 0:
            failed = j
    return failed


@dataclass(frozen=True, eq=False)
class StepTrajectories:
    """What every control step reads, one row a step (see :func:`prepare_steps`)."""

    dt: np.ndarray
    vx: np.ndarray
    k: np.ndarray
    smooth_k: np.ndarray
    delay_v: np.ndarray
    delay_k: np.ndarray
    heading: np.ndarray  # ψ, the nearest pose's yaw (near θ_r: the same turn)
    lat_c: np.ndarray  # lat_err = lat_c · d + lat_e
    lat_e: np.ndarray


def prepare_steps(
    raw: RawTrajectory,
    path_s: np.ndarray,
    path_theta: np.ndarray,
    s_ego: np.ndarray,
    v_ego: np.ndarray,
    param: TrajectoryFilteringParam,
    *,
    horizon: int,
    prediction_dt: float,
    input_delay: float,
    min_prediction_length: float,
    ctrl_period: float,
    delay_steps: int,
) -> StepTrajectories:
    """The node's reference at each control step, the ego at arc length ``s_ego`` (speed ``v_ego``).

    Raises ValueError where the node's MPC would have no trajectory (fewer than three
    points around the ego), naming the step.
    """
    ex, ey, heading, station = ego_on_path(path_s, path_theta, raw, np.asarray(s_ego, float))
    n, nd = horizon, delay_steps
    out = np.zeros((len(station), 1 + 3 * n + 2 * nd + 3))
    ip = np.array(
        [
            int(param.enable_path_smoothing),
            param.path_filter_moving_ave_num,
            param.curvature_smoothing_num_traj,
            param.curvature_smoothing_num_ref_steer,
            n,
            nd,
        ],
        dtype=np.int64,
    )
    fp = np.array(
        [
            param.traj_resample_dist,
            param.acceleration_limit,
            param.velocity_time_constant,
            prediction_dt,
            input_delay,
            min_prediction_length,
            ctrl_period,
        ]
    )
    vmax = float(np.max(np.abs(raw.vx))) if len(raw.vx) else 0.0
    failed = _prepare_ticks(
        station,
        np.asarray(v_ego, float),
        ex,
        ey,
        heading,
        raw.vx,
        raw.arc,
        raw.x_coef,
        raw.y_coef,
        vmax,
        ip,
        fp,
        out,
    )
    if failed >= 0:
        raise ValueError(f"control step {failed}: the trajectory has fewer than 3 points there")
    base = 1 + 3 * n
    return StepTrajectories(
        dt=out[:, 0].copy(),
        vx=out[:, 1 : 1 + n].copy(),
        k=out[:, 1 + n : 1 + 2 * n].copy(),
        smooth_k=out[:, 1 + 2 * n : base].copy(),
        delay_v=out[:, base : base + nd].copy(),
        delay_k=out[:, base + nd : base + 2 * nd].copy(),
        heading=out[:, base + 2 * nd].copy(),
        lat_c=out[:, base + 2 * nd + 1].copy(),
        lat_e=out[:, base + 2 * nd + 2].copy(),
    )


__all__ = [
    "EXTRA_TIME",
    "MIN_DT",
    "MIN_SPEED",
    "CurvatureError",
    "RawTrajectory",
    "StepTrajectories",
    "TrajectoryFilteringParam",
    "ego_on_path",
    "menger_curvature",
    "monotonic_angle",
    "move_average",
    "normalize_radian",
    "path_points",
    "prepare_steps",
    "raw_trajectory",
    "smooth_velocity",
    "spline",
    "spline_coefficients",
    "stop_distance",
    "trajectory_curvature",
    "trajectory_time",
    "yaw_from_xy",
]

"""Speed, yaw rate and curvature from poses, and the poses put on the planner's cycle."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def resample(t_ns: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices of the samples nearest a grid at ``rate_hz`` from the first: never more samples.

    The grid reaches as far as the recording covers it, half a sample interval past the
    last sample: a 30 Hz stream on whole nanoseconds ends 300 ns short of its last 10 Hz
    grid point, a jittered one a few ms short, and neither loses its last planner sample.
    """
    period = 1e9 / rate_hz
    half = float(np.median(np.diff(t_ns))) / 2 if len(t_ns) > 1 else 0.0
    grid = t_ns[0] + period * np.arange(int((t_ns[-1] - t_ns[0] + half) / period) + 1)
    right = np.clip(np.searchsorted(t_ns, grid), 1, len(t_ns) - 1)
    left = right - 1
    nearer = np.where(grid - t_ns[left] <= t_ns[right] - grid, left, right)
    return np.unique(nearer)


@dataclass(frozen=True)
class SmoothedCurvature:
    """The curvature readings through a smoothing spline: the curve, and the readings' scatter."""

    kappa: np.ndarray  # 1/m, the spline at the samples
    noise: float  # 1/m, rms of the readings about it


SMOOTHING_MIN_SAMPLES = 5  # the smoothing spline needs five; fewer keep their readings
# 1/m: readings scattered less than this about their smoothing spline are a yaw rate as a
# production stack records it (an EKF's: the sample Autoware bag's is 1.5e-5; lattune's
# test track gives its κ 1e-4 of white sensor noise), kept as recorded, so that such a bag
# and its lattune-layout twin stay the same drive; the spline's ends would move a clean start
# by more than its noise (3e-6 at a clean twin's first sample, ten times its scatter). The
# NGSIM conversions that diverged scatter by 0.0025-0.3 1/m.
KAPPA_NOISE_FLOOR = 1e-3


def smoothed_curvature(t: np.ndarray, kappa: np.ndarray) -> SmoothedCurvature | None:
    """κ readings (a recorded yaw rate over speed, one per sample) through a cubic smoothing
    spline in time, λ by generalised cross-validation, as the reference's geometry is fitted.

    Each reading is one pose's yaw rate over its speed. A twist differenced from noisy poses
    (NGSIM's positions converted to Odometry, heading and yaw rate by differences of their
    cm-level jitter) makes that ±0.05 1/m of noise at 8 m/s, and the re-simulation starts
    from the first sample's κ: a start beyond the planner's curvature bound that its bounded
    curvature rate cannot unwind within its corridor, so the run oscillates out of it. The
    spline smooths the readings as far as their noise asks. None with fewer than
    :data:`SMOOTHING_MIN_SAMPLES` samples, where the criterion cannot be evaluated, or where
    the readings lie within :data:`KAPPA_NOISE_FLOOR` of the curve (a clean yaw rate).
    """
    if len(t) < SMOOTHING_MIN_SAMPLES:
        return None
    from ..gcv import NaturalBasis  # numba: loaded with the reference's first spline

    try:
        basis = NaturalBasis(t)
        curve = basis.spline(kappa, basis.gcv_lambda(kappa))(t)
    except ValueError:
        return None
    noise = float(np.sqrt(np.mean((kappa - curve) ** 2)))
    return SmoothedCurvature(curve, noise) if noise > KAPPA_NOISE_FLOOR else None


def _curvature_from_yaw_rate(v: np.ndarray, w: np.ndarray, min_speed: float) -> np.ndarray:
    """ω / v where the vehicle moves at least ``min_speed``; interpolated across the rest."""
    moving = v >= min_speed
    if not moving.any():
        return np.zeros_like(v)
    kappa = np.zeros_like(v)
    kappa[moving] = w[moving] / v[moving]
    index = np.arange(len(v))
    return np.interp(index, index[moving], kappa[moving])


@dataclass(frozen=True)
class PoseKinematics:
    """What poses without a twist give: smoothed pose, signed forward speed, yaw rate, noise."""

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray  # m/s along the heading, negative when reversing
    yaw_rate: np.ndarray
    window: int  # poses in the Savitzky–Golay window
    position_noise: float  # m, the poses' scatter about the local fits
    yaw_noise: float  # rad
    centred: slice  # the poses whose window is centred on them


SG_ORDER = 2  # a quadratic: the least noise on the slope, no bias over a planner period
SG_MIN_HALF = 2  # poses either side at the least (a window of 5)


def pose_kinematics(
    t_ns: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, rate_hz: float
) -> PoseKinematics:
    """Speed, heading and yaw rate of poses by Savitzky–Golay fits over two planner periods.

    Differencing poses at their own rate makes noise of speed: at 50 Hz, 1 cm of
    position noise is 0.36 m/s. A quadratic fitted over the planner's period each
    side of a pose (SciPy's ``savgol_filter``, at the poses' median spacing) gives
    the pose and its rates with the noise averaged over the samples the planner
    would see anyway; the scatter about the fits, scaled by the smoother's own
    leverage, estimates the poses' noise. Only the poses whose window is centred on
    them are estimates (``centred``): the first and last half window's fit is one
    quadratic evaluated at its edge, whose slope is several times noisier (at 50 Hz
    with 0.1° of noise, 2.4e-3 1/m of curvature at the first pose against 5e-4 inside),
    and the closed loop starts from the first sample's state.
    """
    from scipy.signal import savgol_coeffs, savgol_filter

    t = (t_ns - t_ns[0]) / 1e9
    heading = np.unwrap(yaw)
    if len(t) < 2 * SG_MIN_HALF + 1:
        vx, vy = np.gradient(x, t), np.gradient(y, t)
        forward = vx * np.cos(heading) + vy * np.sin(heading)
        rate = np.gradient(heading, t)
        return PoseKinematics(x, y, heading, forward, rate, 1, 0.0, 0.0, slice(None))
    dt = float(np.median(np.diff(t)))
    half = max(SG_MIN_HALF, round(1.0 / (rate_hz * dt)))
    half = min(half, (len(t) - 1) // 2)
    window = 2 * half + 1

    def fit(values: np.ndarray, deriv: int = 0) -> np.ndarray:
        return savgol_filter(values, window, SG_ORDER, deriv=deriv, delta=dt, mode="interp")

    sx, sy, syaw = fit(x), fit(y), fit(heading)
    vx, vy, w = fit(x, 1), fit(y, 1), fit(heading, 1)
    forward = vx * np.cos(syaw) + vy * np.sin(syaw)
    leverage = float(savgol_coeffs(window, SG_ORDER)[half])
    scale = 1.0 / math.sqrt(1.0 - leverage)
    position_noise = scale * math.sqrt(float(np.mean(((x - sx) ** 2 + (y - sy) ** 2) / 2)))
    yaw_noise = scale * math.sqrt(float(np.mean((heading - syaw) ** 2)))
    centred = slice(half, len(t) - half) if len(t) - 2 * half >= 2 else slice(None)
    return PoseKinematics(sx, sy, syaw, forward, w, window, position_noise, yaw_noise, centred)

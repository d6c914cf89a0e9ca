"""Apollo's LQR in closed loop along a lattune drive: what the controller sees at 100 Hz.

A drive gives the reference path θ_r(s), κ_r(s) and the recorded motion s(t), v(t). The
re-simulation turns these into the messages ``LatController`` reads each control period ts:

- the planning trajectory: the reference path placed in the plane (x_r(s) = ∫ cos θ_r,
  y_r(s) = ∫ sin θ_r, exact for its piecewise-linear θ_r, straight past its ends), one
  point per control period at the arc length the recording reached then, from
  ``BACK_S`` before the tick to
  ``HORIZON_S`` after it, each with its relative time, the reference's heading and
  curvature and the recorded speed (past the recording's end the car goes on at its last
  speed). It is re-published every tick (Apollo's planning runs at 10 Hz and stitches;
  here every plan is the recorded path, so each tick's plan is the same path);
- the vehicle: the rear axle at (x_r(s), y_r(s)) + d n(s) for the replayed s and the
  plant's d, heading ψ as a yaw quaternion, yaw rate r, gear drive, automatic mode, the
  chassis speed the latest recorded sample's (a zero-order hold: the gains are then a
  function of the recorded speed samples), longitudinal acceleration 0 (it enters only a
  debug field), the steering in percent from the plant's wheel angle.

The plant is :class:`~lattune_core.plants.DynamicBicycle` with the conf's
cf, cr and masses behind the steering actuator; the command, ``steering_target`` in
percent, becomes the wheel angle target/100 · max_steer_angle / steer_ratio. The
controller starts engaged: its Butterworth filter and previous command hold the initial
steering (Apollo starts the filter at rest), and so does the actuator's dead-time buffer.

A run returns d, ψ, κ = r / v (v ≥ the plant's ``min_speed``) and the steering (percent)
at the recorded sample times, interpolated linearly on the control grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...drive import DriveLog
from ...plants import DynamicBicycle
from ...reference import ReferencePath
from .reference import COMPLETE_AUTO_DRIVE, GEAR_DRIVE, LatController, Trajectory, VehicleState
from .settings import LqrSettings
from .vehicle import plant_defaults

BACK_S = 0.1  # s of trajectory before the tick (Apollo's stitched past points)
HORIZON_S = 8.0  # s of trajectory after it


def steering_plant(settings: LqrSettings, dead_time: float | None = None, tau: float | None = None):
    """The conf's car behind the vehicle's steering latency: dead time, and a lag τ whose
    10–90 % rise is ``rise_time`` (τ = rise / ln 9)."""
    vehicle, latency = settings.vehicle, plant_defaults(settings)
    return DynamicBicycle(
        cf=settings.cf,
        cr=settings.cr,
        mass_front=settings.mass_front,
        mass_rear=settings.mass_rear,
        wheelbase=vehicle.wheel_base,
        dead_time=latency["delay_s"] if dead_time is None else dead_time,
        tau=latency["tau_s"] if tau is None else tau,
        max_steer=vehicle.max_steer_angle / vehicle.steer_ratio,
        min_speed=settings.minimum_speed_protection,
    )


def placed(path: ReferencePath, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The path in the plane at arc lengths ``s``: θ_r is linear between its breakpoints, so
    x = ∫ cos θ_r is exact piece by piece (h cos θ̄ sinc(Δθ/2)); straight beyond the ends."""
    grid = np.asarray(path.s, dtype=float)
    theta = np.asarray(path.theta, dtype=float)
    x0, y0 = _arc(np.diff(grid), theta[:-1], theta[1:])
    x = np.concatenate([[0.0], np.cumsum(x0)])
    y = np.concatenate([[0.0], np.cumsum(y0)])
    s = np.asarray(s, dtype=float)
    i = np.clip(np.searchsorted(grid, s, side="right") - 1, 0, len(grid) - 2)
    h = np.clip(s, grid[0], grid[-1]) - grid[i]
    slope = (theta[i + 1] - theta[i]) / (grid[i + 1] - grid[i])
    dx, dy = _arc(h, theta[i], theta[i] + slope * h)
    before, after = np.minimum(s - grid[0], 0.0), np.maximum(s - grid[-1], 0.0)
    px = x[i] + dx + before * math.cos(theta[0]) + after * math.cos(theta[-1])
    py = y[i] + dy + before * math.sin(theta[0]) + after * math.sin(theta[-1])
    return px, py


def _arc(h: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """∫ (cos θ, sin θ) over a length h on which θ goes linearly from a to b."""
    mid, half = 0.5 * (a + b), 0.5 * (b - a)
    chord = h * np.sinc(half / np.pi)
    return chord * np.cos(mid), chord * np.sin(mid)


def motion(drive: DriveLog, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Recorded arc length and speed at times ``tau``, on at the last speed past the end."""
    t, s, v = drive.t, drive.s, drive.v
    s_at = np.interp(tau, t, s) + np.where(tau > t[-1], (tau - t[-1]) * v[-1], 0.0)
    return s_at, np.interp(tau, t, v)


@dataclass(frozen=True, eq=False)
class LoopInputs:
    """Everything a run reads that does not depend on the parameters, one row per tick.

    The trajectory points of all ticks are concatenated (``px`` … ``pv``, each with its
    tick ``ptick``); tick j's trajectory is rows ``lo[j]:hi[j]``, relative time
    (ptick − j)·ts, in the plane of the path in effect at tick j.
    """

    ticks: np.ndarray  # (M,)
    v_ctrl: np.ndarray  # (M-1,) the chassis speed the controller reads (held sample)
    v_now: np.ndarray  # (M,) the replayed speed at each tick (κ = r / v)
    v_mid: np.ndarray  # (M-1,) half-way through each period (the plant's step)
    theta_mid: np.ndarray  # (M-1,) θ_r there
    base_x: np.ndarray  # (M-1,) the path's point at the car's s
    base_y: np.ndarray
    base_theta: np.ndarray
    px: np.ndarray
    py: np.ndarray
    ptheta: np.ndarray
    pkappa: np.ndarray
    pv: np.ndarray
    ptick: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def trajectory(self, j: int, ts: float) -> Trajectory:
        rows = slice(int(self.lo[j]), int(self.hi[j]))
        n = int(self.hi[j] - self.lo[j])
        zeros = np.zeros(n)
        return Trajectory(
            x=self.px[rows],
            y=self.py[rows],
            z=zeros,
            theta=self.ptheta[rows],
            kappa=self.pkappa[rows],
            s=zeros,
            v=self.pv[rows],
            a=zeros,
            relative_time=(self.ptick[rows] - j) * ts,
        )


def prepare(drive: DriveLog, ts: float) -> LoopInputs:
    """The drive as the controller's messages at every tick of ``ts`` (module docstring)."""
    n = math.floor((drive.t[-1] - drive.t[0]) / ts + 1e-9) + 2
    ticks = drive.t[0] + ts * np.arange(n)
    now = ticks[:-1]
    samples = np.clip(np.searchsorted(drive.t, now, side="right") - 1, 0, drive.n_samples - 1)
    s_now, _ = motion(drive, now)
    _, v_now = motion(drive, ticks)
    s_mid, v_mid = motion(drive, now + 0.5 * ts)
    paths = np.asarray(drive.reference_index)[samples]
    back, ahead = round(BACK_S / ts), round(HORIZON_S / ts)
    theta_mid = np.empty(n - 1)
    base = np.empty((3, n - 1))
    columns: list[list[np.ndarray]] = [[] for _ in range(6)]
    lo, hi = np.empty(n - 1, dtype=np.int64), np.empty(n - 1, dtype=np.int64)
    offset = 0
    for index in np.unique(paths):
        path = drive.references[int(index)]
        rows = np.flatnonzero(paths == index)
        first, last = int(rows[0]) - back, int(rows[-1]) + ahead
        point_ticks = np.arange(first, last + 1)
        s_points, v_points = motion(drive, drive.t[0] + ts * point_ticks)
        x, y = placed(path, s_points)
        theta, kappa, _ = path.sample(s_points)
        for column, values in zip(
            columns, (x, y, theta, kappa, v_points, point_ticks), strict=True
        ):
            column.append(values)
        lo[rows] = offset + rows - back - first
        hi[rows] = offset + rows + ahead - first + 1
        offset += len(point_ticks)
        theta_mid[rows] = path.sample(s_mid[rows])[0]
        bx, by = placed(path, s_now[rows])
        base[:, rows] = bx, by, path.sample(s_now[rows])[0]
    px, py, ptheta, pkappa, pv, ptick = (np.concatenate(c) for c in columns)
    return LoopInputs(
        ticks=ticks,
        v_ctrl=np.asarray(drive.v, dtype=float)[samples],
        v_now=v_now,
        v_mid=v_mid,
        theta_mid=theta_mid,
        base_x=base[0],
        base_y=base[1],
        base_theta=base[2],
        px=px,
        py=py,
        ptheta=ptheta,
        pkappa=pkappa,
        pv=pv,
        ptick=ptick.astype(np.int64),
        lo=lo,
        hi=hi,
    )


def initial_state(drive: DriveLog, plant: DynamicBicycle) -> tuple[np.ndarray, float]:
    """ξ₀ = [d₀, θ₀, 0, v₀ κ₀] and the wheel angle δ₀ = atan(L κ₀)."""
    xi = np.array([drive.d[0], drive.theta[0], 0.0, drive.v[0] * drive.kappa[0]], dtype=float)
    return xi, math.atan(plant.wheelbase * float(drive.kappa[0]))


def delayed(history: np.ndarray, j: int, dead_time: float, ts: float, first: float) -> float:
    """The command the actuator sees from tick j: the one sent ``dead_time`` earlier,
    linear between the two around it; before the first, ``first``."""
    lag = dead_time / ts
    m = math.floor(lag + 1e-9)
    alpha = max(lag - m, 0.0)
    newer = history[j - m] if j - m >= 0 else first
    older = history[j - m - 1] if j - m - 1 >= 0 else first
    return (1.0 - alpha) * newer + alpha * older


def prime(controller: LatController, percent: float) -> None:
    """The filter and the previous command at rest on ``percent`` (an engaged start)."""
    f = controller.digital_filter
    f.x_values = type(f.x_values)([percent] * len(f.x_values))
    f.y_values = type(f.y_values)([percent] * len(f.y_values))
    f.last = percent
    controller.pre_steer_angle = percent


@dataclass(frozen=True, eq=False)
class LoopTrace:
    """A run on the control grid: ξ = [d, ψ, v_y, r] and δ at each tick, the commands (%)."""

    ticks: np.ndarray
    xi: np.ndarray  # (M, 4)
    delta: np.ndarray  # (M,)
    commands: np.ndarray  # (M-1,) steering_target
    iterations: np.ndarray  # (M-1,) LQR iterations of each step


def percent_per_wheel_rad(settings: LqrSettings) -> float:
    vehicle = settings.vehicle
    return vehicle.steer_ratio / vehicle.max_steer_angle * 100


def reference_loop(
    drive: DriveLog,
    settings: LqrSettings,
    plant: DynamicBicycle | None = None,
    inputs: LoopInputs | None = None,
) -> LoopTrace:
    """The NumPy reference: ``LatController.compute`` at every tick along ``drive``."""
    plant = plant or steering_plant(settings)
    inputs = inputs or prepare(drive, settings.ts)
    ts, scale = settings.ts, percent_per_wheel_rad(settings)
    controller = LatController(settings)
    controller.reset()
    xi0, delta0 = initial_state(drive, plant)
    prime(controller, delta0 * scale)
    m = len(inputs.ticks)
    xi = np.empty((m, 4))
    delta = np.empty(m)
    xi[0], delta[0] = xi0, delta0
    commands = np.empty(m - 1)
    history = np.empty(m - 1)
    iterations = np.empty(m - 1, dtype=np.int64)
    for j in range(m - 1):
        d, psi = xi[j, 0], xi[j, 1]
        theta_r = inputs.base_theta[j]
        x = inputs.base_x[j] - d * math.sin(theta_r)
        y = inputs.base_y[j] + d * math.cos(theta_r)
        yaw = psi - math.pi / 2
        state = VehicleState(
            x=x,
            y=y,
            heading=psi,
            linear_velocity=float(inputs.v_ctrl[j]),
            angular_velocity=float(xi[j, 3]),
            gear=GEAR_DRIVE,
            driving_mode=COMPLETE_AUTO_DRIVE,
            steering_percentage=delta[j] * scale,
            orientation=(math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)),
        )
        out = controller.compute(state, inputs.trajectory(j, ts))
        commands[j] = out["steering_target"]
        iterations[j] = controller.iterations
        history[j] = commands[j] / scale
        command = delayed(history, j, plant.dead_time, ts, delta0)
        delta[j + 1] = plant.actuate(delta[j], command, ts)
        xi[j + 1] = plant.step(
            xi[j], delta[j], delta[j + 1], float(inputs.v_mid[j]), float(inputs.theta_mid[j]), ts
        )
    return LoopTrace(inputs.ticks, xi, delta, commands, iterations)


def at_samples(
    drive: DriveLog, trace: LoopTrace, settings: LqrSettings, inputs: LoopInputs
) -> np.ndarray:
    """[d, ψ, κ, steering %] at the recorded samples (n×4)."""
    floor = settings.minimum_speed_protection
    kappa = trace.xi[:, 3] / np.maximum(inputs.v_now, floor)
    grid = np.column_stack(
        [trace.xi[:, 0], trace.xi[:, 1], kappa, trace.delta * percent_per_wheel_rad(settings)]
    )
    return np.column_stack([np.interp(drive.t, trace.ticks, grid[:, c]) for c in range(4)])


def reference_run(
    drive: DriveLog, settings: LqrSettings, plant: DynamicBicycle | None = None
) -> np.ndarray:
    """The closed loop's [d, θ, κ, steering %] at the drive's samples (the reference)."""
    inputs = prepare(drive, settings.ts)
    trace = reference_loop(drive, settings, plant, inputs)
    return at_samples(drive, trace, settings, inputs)

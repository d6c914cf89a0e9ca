"""An Apollo cyber record of Apollo's LQR driving planted weights: the example, and the tests'.

Apollo's ``LatController`` (the NumPy reference, :func:`.loop.reference_loop`) with
``matrix_q`` and both gain schedulers planted away from the shipped conf drives a road that
weaves (bends of 1 m/s² at the speed driven, from a 0.4 m start offset) while the speed
climbs through the schedulers' knots (4, 8, 12, 20 and 25 m/s), on the
:class:`~lattune_core.plants.DynamicBicycle` of the conf's tyres and masses
behind the MKZ's steering latency (0.1 s dead time, 0.17 s rise). The record, written by
cyber_record's writer (:func:`lattune_core.io.apollo.record_writer.write_drive_record`),
has the three channels the import reads, with white sensor noise:

- ``/apollo/localization/pose``: position, heading, speed, yaw rate;
- ``/apollo/canbus/chassis``: ``speed_mps`` and ``steering_percentage``, the
  actuator's steering angle in percent;
- ``/apollo/planning``: snapshots of the road's points.

Apollo's modules publish the localization and the chassis at 100 Hz and plan at 10 Hz;
the example writes them at ``RECORD_HZ`` and ``PLANNING_HZ`` to stay at a few hundred kB
(the ``.proto`` descriptors a record carries take 290 kB of it, planning.proto's 250 kB);
the re-simulation still runs the controller at its 100 Hz between the samples. As in
:mod:`lattune_bench.samples_autoware`, the road's geometry is the one the import derives
from the snapshots' points, so the simulated drive and the imported one share their
reference. The same inputs give the same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from lattune_bench.samples import speed_profile

from ...drive import DriveLog
from ...io.apollo.record_writer import START_NS, write_drive_record
from ...io.projection import PathGeometry, path_geometry
from ...io.ros2 import drive_reference
from ...io.validate import drive_from_arrays
from ...plants import DynamicBicycle
from ...reference import ReferencePath
from .loop import LoopTrace, percent_per_wheel_rad, reference_loop, steering_plant
from .settings import LqrSettings

SAMPLE_NAME = "apollo_lqr.record"
UTM_ORIGIN = (587_123.5, 4_141_234.25)  # m east, north: the size of real UTM coordinates
ROAD_HEADING = 0.7  # rad, the road's first heading on the map
POINT_SPACING_M = 2.0  # between the planning snapshots' points
# 4 m/s, then up to each of the schedulers' knots in turn, held a while at each:
# (start s, duration s, new speed m/s) ramps
APOLLO_SPEED: tuple[float, tuple[tuple[float, float, float], ...]] = (
    4.0,
    ((3.0, 3.0, 8.0), (9.0, 3.0, 12.0), (15.0, 5.0, 20.0), (23.0, 3.0, 25.0)),
)
WEAVE_ACCELERATION = 1.0  # m/s², the road's peak lateral acceleration at the planned speed
WEAVE_PERIOD_S = 4.0  # s from one left bend to the next at the planned speed
DURATION_S = 32.0
START_S = 5.0  # m along the road where the car starts
START_OFFSET = 0.4  # m, the car's lateral offset at the start
# Planted away from the shipped conf (matrix_q 0.05, 0, 1, 0; lateral ratios 1, 0.6, 0.2, 0.1,
# 0.05; heading ratios 1, 0.6, 0.4, 0.2, 0.1), and softer: behind the MKZ's 0.1 s of dead
# time the shipped gains leave a lightly damped weave at 20–25 m/s and stiffer ones a limit
# cycle on the lateral-acceleration limit. The 4 m/s ratios stay 1: with matrix_q they are
# one product each, so a tuner holds one of the two.
PLANTED_MATRIX_Q = (0.03, 0.0, 0.8, 0.0)
PLANTED_LAT_ERR = ((4.0, 1.0), (8.0, 0.5), (12.0, 0.25), (20.0, 0.08), (25.0, 0.04))
PLANTED_HEADING_ERR = ((4.0, 1.0), (8.0, 0.7), (12.0, 0.5), (20.0, 0.25), (25.0, 0.12))
RECORD_HZ = 25.0
PLANNING_HZ = 1.0
BEHIND_M, AHEAD_M = 10.0, 60.0  # the planning snapshots' span about the car


@dataclass(frozen=True)
class SensorNoise:
    """White noise (1 σ) on what the record reports."""

    position: float = 0.01  # m, each of x and y
    heading: float = 0.0005  # rad
    speed: float = 0.01  # m/s, localization and chassis
    yaw_rate: float = 0.0005  # rad/s
    steering: float = 0.1  # % of the steering wheel's travel


NOISE = SensorNoise()
NOISE_SEED = 27


def planted_settings(base: LqrSettings | None = None) -> LqrSettings:
    """``base`` (the shipped conf) with the planted ``matrix_q`` and schedulers."""
    return replace(
        base or LqrSettings(),
        matrix_q=PLANTED_MATRIX_Q,
        lat_err_gain_scheduler=PLANTED_LAT_ERR,
        heading_err_gain_scheduler=PLANTED_HEADING_ERR,
    )


@dataclass(frozen=True)
class ApolloDrive:
    """The LQR's closed loop along the road, on the controller's grid and as recorded."""

    points: np.ndarray  # the road's map points (n×2, origin added), as the snapshots carry them
    geometry: PathGeometry
    seed: DriveLog  # the recorded motion (s, v) and the start, in the road's Frenet frame
    trace: LoopTrace
    settings: LqrSettings
    plant: DynamicBicycle


def motion_plan(duration_s: float, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t, the car's arc length s (from ``START_S``) and speed v at every control period."""
    t = np.arange(round(duration_s / ts) + 1) * ts
    v = speed_profile(t, *APOLLO_SPEED)
    s = START_S + np.concatenate([[0.0], np.cumsum(np.diff(t) * (v[1:] + v[:-1]) / 2)])
    return t, s, v


def weave_road(t: np.ndarray, s: np.ndarray, v: np.ndarray) -> ReferencePath:
    """A road that weaves at the speed it is driven: κ_r = a / v² · sin(2π t / T) at the
    time t the plan reaches each metre (``WEAVE_ACCELERATION``, ``WEAVE_PERIOD_S``),
    straight before the start, on at the last speed and ``AHEAD_M`` beyond the end."""
    grid = np.arange(0.0, s[-1] + AHEAD_M + 20.0, 1.0)
    at = np.interp(grid, s, t) + np.maximum(grid - s[-1], 0.0) / v[-1]
    speed = np.interp(grid, s, v)
    kappa = WEAVE_ACCELERATION / speed**2 * np.sin(2 * np.pi * np.maximum(at, 0.0) / WEAVE_PERIOD_S)
    kappa[grid < s[0]] = 0.0
    theta = np.concatenate([[0.0], np.cumsum(np.diff(grid) * (kappa[1:] + kappa[:-1]) / 2)])
    return ReferencePath(s=grid, theta=theta, kappa=kappa)


def road_points(reference: ReferencePath) -> np.ndarray:
    """The road's map points every ``POINT_SPACING_M``, from ``ROAD_HEADING``, at UTM size."""
    s = np.arange(0.0, reference.s[-1] + 1e-9, POINT_SPACING_M)
    theta = np.interp(s, reference.s, reference.theta) + ROAD_HEADING
    mid = 0.5 * (theta[1:] + theta[:-1])
    ds = np.diff(s)
    x = np.concatenate([[0.0], np.cumsum(ds * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(ds * np.sin(mid))])
    return np.column_stack([x, y]) + np.asarray(UTM_ORIGIN)


def simulate_apollo(
    points: np.ndarray,
    *,
    duration_s: float = DURATION_S,
    settings: LqrSettings | None = None,
    plant: DynamicBicycle | None = None,
) -> ApolloDrive:
    """Apollo's LQR with ``settings`` (default the planted ones) driving the road of ``points``."""
    settings = settings or planted_settings()
    plant = plant or steering_plant(settings)
    geometry = path_geometry(points[:, 0], points[:, 1])
    reference = drive_reference(geometry)
    t, s, v = motion_plan(duration_s, settings.ts)
    theta_r, kappa_r, _ = reference.sample(s)
    d = np.zeros_like(t)
    d[0] = START_OFFSET
    seed = drive_from_arrays(t, s, v, d, theta_r, kappa_r, reference)
    trace = reference_loop(seed, settings, plant)
    return ApolloDrive(points, geometry, seed, trace, settings, plant)


def write_apollo_record(
    path: str | Path,
    drive: ApolloDrive,
    *,
    record_hz: float = RECORD_HZ,
    planning_hz: float = PLANNING_HZ,
    noise: SensorNoise | None = NOISE,
    seed: int = NOISE_SEED,
) -> Path:
    """The drive as an Apollo record (see the module's docstring); same inputs, same bytes."""
    rng = np.random.default_rng(seed)
    g, trace, motion = drive.geometry, drive.trace, drive.seed
    tt = np.arange(0.0, motion.t[-1] - motion.t[0] + 1e-9, 1.0 / record_hz)
    s = np.interp(tt, motion.t, motion.s)
    v = np.interp(tt, motion.t, motion.v)
    d, heading, yaw_rate = (np.interp(tt, trace.ticks, trace.xi[:, i]) for i in (0, 1, 3))
    steering = np.interp(tt, trace.ticks, trace.delta) * percent_per_wheel_rad(drive.settings)
    theta_r = np.interp(s, g.s, g.theta)
    x = g.origin[0] + np.interp(s, g.s, g.x) - d * np.sin(theta_r)
    y = g.origin[1] + np.interp(s, g.s, g.y) + d * np.cos(theta_r)
    if noise is not None:
        n = len(tt)
        x = x + noise.position * rng.standard_normal(n)
        y = y + noise.position * rng.standard_normal(n)
        heading = heading + noise.heading * rng.standard_normal(n)
        v = v + noise.speed * rng.standard_normal(n)
        yaw_rate = yaw_rate + noise.yaw_rate * rng.standard_normal(n)
        steering = steering + noise.steering * rng.standard_normal(n)
    target = Path(path)
    write_drive_record(
        target,
        tt,
        x,
        y,
        heading,
        v,
        yaw_rate,
        steering,
        drive.points,
        start_ns=START_NS,
        planning_period_s=1.0 / planning_hz,
        behind_m=BEHIND_M,
        ahead_m=AHEAD_M,
    )
    return target


def write_apollo_sample(out_dir: str | Path, duration_s: float = DURATION_S) -> Path:
    """The example record ``apollo_lqr.record`` in ``out_dir``."""
    t, s, v = motion_plan(duration_s, LqrSettings().ts)
    drive = simulate_apollo(road_points(weave_road(t, s, v)), duration_s=duration_s)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return write_apollo_record(out / SAMPLE_NAME, drive)

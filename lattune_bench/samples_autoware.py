"""An Autoware-style bag of Autoware's lateral MPC driving planted weights, for tests and the bench.

Autoware's MPC (the NumPy reference, :func:`lattune_core.components.autoware_mpc.port.
reference_loop`) drives a town road at 8 to 11 m/s (the defaults are tuned "for under
40 km/h") through the ``delay_lag`` plant of Autoware's sample vehicle, with weights
planted away from the defaults. The bag has what an Autoware recording has for the
lateral controller, written by rosbags' rosbag2 writer:

- ``/localization/kinematic_state`` (Odometry, 30 Hz) with GNSS/INS-like noise,
- ``/planning/scenario_planning/trajectory`` snapshots (200 points, 10 Hz),
- ``/vehicle/status/steering_status`` (SteeringReport, 30 Hz) with sensor noise,
- ``/control/command/control_cmd`` (autoware_control_msgs Control) at the controller's
  ``ctrl_period``: the command it sent, so delay and τ can be identified.

As in :mod:`.samples_ros2`, the road's geometry is what the importer derives from the
snapshots' points, so the simulated drive and the imported one share their reference.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import get_types_from_msg

from lattune_bench.samples import clothoid_road, speed_profile
from lattune_bench.samples_ros2 import START_NS, UTM_ORIGIN, BagWriter, GnssInsNoise
from lattune_core.components.autoware_mpc.port import (
    PARAMETERS,
    STEER_RATE_LIM,
    DelayLagPlant,
    LoopTrace,
    MpcSettings,
    reference_loop,
)
from lattune_core.drive import DriveLog
from lattune_core.io import drive_from_arrays
from lattune_core.io.projection import PathGeometry, path_geometry
from lattune_core.io.ros2 import drive_reference
from lattune_core.reference import ReferencePath

# autoware_control_msgs as the package defines them (the bag's /control/command/control_cmd).
CONTROL_MSGS = {
    "autoware_control_msgs/msg/Lateral": """builtin_interfaces/Time stamp
builtin_interfaces/Time control_time
float32 steering_tire_angle
float32 steering_tire_rotation_rate
bool is_defined_steering_tire_rotation_rate
""",
    "autoware_control_msgs/msg/Longitudinal": """builtin_interfaces/Time stamp
builtin_interfaces/Time control_time
float32 velocity
float32 acceleration
float32 jerk
bool is_defined_acceleration
bool is_defined_jerk
""",
    "autoware_control_msgs/msg/Control": """builtin_interfaces/Time stamp
builtin_interfaces/Time control_time
autoware_control_msgs/Lateral lateral
autoware_control_msgs/Longitudinal longitudinal
""",
}
# A town road: straights, R 40 m left, R 30 m right, R 25 m left, clothoids between.
AUTOWARE_ROAD: tuple[tuple[float, float], ...] = (
    (40.0, 0.0),
    (20.0, 1.0 / 40.0),
    (50.0, 1.0 / 40.0),
    (20.0, 0.0),
    (30.0, 0.0),
    (20.0, -1.0 / 30.0),
    (40.0, -1.0 / 30.0),
    (20.0, 0.0),
    (60.0, 0.0),
    (15.0, 1.0 / 25.0),
    (30.0, 1.0 / 25.0),
    (15.0, 0.0),
    (200.0, 0.0),
)
AUTOWARE_SPEED: tuple[float, tuple[tuple[float, float, float], ...]] = (
    8.0,
    ((4.0, 6.0, 11.0), (24.0, 5.0, 9.0)),
)
# Away from the defaults in ratio (steering_input, the scale, is kept at 1).
PLANTED_AUTOWARE_WEIGHTS: dict[str, float] = {
    **{p.name: p.default for p in PARAMETERS},
    "lat_error": 0.3,
    "heading_error": 0.1,
    "heading_error_squared_vel": 0.8,
    "steering_input_squared_vel": 0.1,
    "lat_jerk": 0.4,
}
# Autoware's file as shipped (MpcSettings() is lateral_controller_defaults.param.yaml's
# settings): qp_solver_type osqp, OSQP itself at OSQPInterface's tolerance, as the car runs
# it; the fast backend that re-simulates it finds the QP's exact optimum, which OSQP at
# eps 1e-4 stops short of by up to a few mrad: a model difference the tuning must absorb.
PLANTED_SETTINGS = MpcSettings()
STEERING_NOISE = 0.0005  # rad, white, on the steering report
LOCALISATION_NOISE = GnssInsNoise()  # on the kinematic state, as in the other Autoware bag


@dataclass(frozen=True)
class AutowareDrive:
    """The MPC's closed loop along the road, on the controller's grid and as recorded."""

    points: np.ndarray  # the road's map points (n×2, origin added), as the snapshots carry them
    geometry: PathGeometry
    seed: DriveLog  # the recorded motion (s, v) and the start, in the road's Frenet frame
    trace: LoopTrace
    plant: DelayLagPlant


def road_points(reference: ReferencePath, heading: float = 0.4) -> np.ndarray:
    """Map points every metre of a road given by θ_r(s), turned by ``heading`` rad."""
    s = np.arange(0.0, reference.s[-1] + 0.5, 1.0)
    theta = np.interp(s, reference.s, reference.theta) + heading
    ds = np.diff(s)
    mid = 0.5 * (theta[1:] + theta[:-1])
    x = np.concatenate([[0.0], np.cumsum(ds * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(ds * np.sin(mid))])
    return np.column_stack([x, y])


def simulate_autoware(
    points: np.ndarray,
    *,
    duration_s: float,
    weights: dict[str, float] | None = None,
    settings: MpcSettings = PLANTED_SETTINGS,
    plant: DelayLagPlant | None = None,
    rate_hz: float = 30.0,
    start_s: float = 5.0,
    start_offset: float = 0.6,
) -> AutowareDrive:
    """Autoware's MPC with ``weights`` (default the planted ones) driving the road of ``points``."""
    plant = plant or DelayLagPlant(rate_limit=STEER_RATE_LIM)  # the sample vehicle
    geometry = path_geometry(points[:, 0], points[:, 1])
    reference = drive_reference(geometry)
    t = np.arange(round(duration_s * rate_hz) + 1) / rate_hz
    v = speed_profile(t, *AUTOWARE_SPEED)
    s = start_s + np.concatenate([[0.0], np.cumsum(np.diff(t) * (v[1:] + v[:-1]) / 2)])
    theta_r, kappa_r, _ = reference.sample(s)
    d = np.zeros_like(t)
    d[0] = start_offset
    seed = drive_from_arrays(t, s, v, d, theta_r, kappa_r, reference)
    trace = reference_loop(seed, settings, weights or PLANTED_AUTOWARE_WEIGHTS, plant)
    if trace.failures:
        raise RuntimeError(f"Autoware sample: the MPC's QP failed at t = {trace.failures[0]} s")
    return AutowareDrive(points, geometry, seed, trace, plant)


def _time(bag: BagWriter, log_ns: int) -> Any:
    return bag.types["builtin_interfaces/msg/Time"](
        sec=int(log_ns // 10**9), nanosec=int(log_ns % 10**9)
    )


def write_autoware_mpc_bag(
    directory: Path,
    drive: AutowareDrive,
    *,
    odometry_hz: float = 30.0,
    snapshot_hz: float = 10.0,
    snapshot_points: int = 200,
    behind_m: float = 10.0,
    noise: GnssInsNoise | None = LOCALISATION_NOISE,
    steering_noise: float = STEERING_NOISE,
    seed: int = 11,
) -> Path:
    """The drive as an Autoware recording (see the module's docstring); same inputs, same bytes."""
    rng = np.random.default_rng(seed)
    g, trace, motion = drive.geometry, drive.trace, drive.seed
    span = motion.t[-1] - motion.t[0]
    tt = np.arange(0.0, span + 1e-9, 1.0 / odometry_hz)
    t_ns = START_NS + np.rint(tt * 1e9).astype(np.int64)
    s = np.interp(tt, motion.t, motion.s)
    v = np.interp(tt, motion.t, motion.v)
    d, yaw, steer = (np.interp(tt, trace.ticks, trace.grid[:, i]) for i in range(3))
    heading = np.interp(s, g.s, g.theta)
    x = g.origin[0] + np.interp(s, g.s, g.x) - d * np.sin(heading)
    y = g.origin[1] + np.interp(s, g.s, g.y) + d * np.cos(heading)
    w = v * np.tan(steer) / drive.plant.wheelbase
    if noise is not None:
        n = len(t_ns)
        decay = np.exp(-1 / (odometry_hz * noise.drift_time))
        drift = np.zeros((n, 2))
        kick = rng.standard_normal((n, 2)) * noise.position_drift * np.sqrt(1 - decay**2)
        for k in range(1, n):
            drift[k] = decay * drift[k - 1] + kick[k]
        x = x + drift[:, 0] + noise.position * rng.standard_normal(n)
        y = y + drift[:, 1] + noise.position * rng.standard_normal(n)
        yaw = yaw + noise.yaw * rng.standard_normal(n)
        v = v + noise.speed * rng.standard_normal(n)
        w = w + noise.yaw_rate * rng.standard_normal(n)
    measured_steer = steer + steering_noise * rng.standard_normal(len(t_ns))
    every = round(odometry_hz / snapshot_hz)
    command_ns = START_NS + np.rint((trace.ticks[:-1] - trace.ticks[0]) * 1e9).astype(np.int64)
    with BagWriter(directory) as bag:
        types: dict[str, Any] = {}
        for name, text in CONTROL_MSGS.items():
            types.update(get_types_from_msg(text, name))
        bag.store.register(types)
        for key, value in autoware_sample_metadata(drive).items():
            bag.writer.set_custom_data(f"lattune.{key}", value)  # in metadata.yaml
        T = bag.types
        odom = bag.topic("/localization/kinematic_state", "nav_msgs/msg/Odometry")
        plan = bag.topic(
            "/planning/scenario_planning/trajectory", "autoware_planning_msgs/msg/Trajectory"
        )
        steering = bag.topic(
            "/vehicle/status/steering_status", "autoware_vehicle_msgs/msg/SteeringReport"
        )
        control = bag.topic("/control/command/control_cmd", "autoware_control_msgs/msg/Control")
        c = 0
        for k in range(len(t_ns)):
            log_ns = int(t_ns[k])
            while c < len(command_ns) and command_ns[c] <= log_ns:
                stamp = _time(bag, int(command_ns[c]))
                lateral = T["autoware_control_msgs/msg/Lateral"](
                    stamp=stamp,
                    control_time=stamp,
                    steering_tire_angle=float(trace.commands[c]),
                    steering_tire_rotation_rate=0.0,
                    is_defined_steering_tire_rotation_rate=False,
                )
                longitudinal = T["autoware_control_msgs/msg/Longitudinal"](
                    stamp=stamp,
                    control_time=stamp,
                    velocity=float(np.interp(trace.ticks[c], motion.t, motion.v)),
                    acceleration=0.0,
                    jerk=0.0,
                    is_defined_acceleration=False,
                    is_defined_jerk=False,
                )
                message = T["autoware_control_msgs/msg/Control"](
                    stamp=stamp, control_time=stamp, lateral=lateral, longitudinal=longitudinal
                )
                bag.write(control, int(command_ns[c]), message)
                c += 1
            if k % every == 0:
                along = s[k] - behind_m + np.arange(snapshot_points, dtype=np.float64)
                along = along[(along >= 0) & (along <= g.length)]
                xy = np.column_stack([np.interp(along, g.s, g.x), np.interp(along, g.s, g.y)])
                xy += np.asarray(g.origin)
                bag.write(plan, log_ns, bag.trajectory(log_ns, xy, float(v[k])))
            bag.write(odom, log_ns, bag.odometry(log_ns, x[k], y[k], yaw[k], v[k], w[k]))
            report = T["autoware_vehicle_msgs/msg/SteeringReport"](
                stamp=_time(bag, log_ns), steering_tire_angle=float(measured_steer[k])
            )
            bag.write(steering, log_ns, report)
    return bag.file


def autoware_sample_metadata(drive: AutowareDrive) -> dict[str, str]:
    """What was planted (the bag's metadata.yaml custom_data)."""
    plant = dataclasses.asdict(drive.plant)
    return {
        "driver": "Autoware's lateral MPC (lattune's NumPy reference), osqp as shipped",
        **{f"planted_{k}": repr(v) for k, v in PLANTED_AUTOWARE_WEIGHTS.items()},
        **{f"plant_{k}": repr(v) for k, v in plant.items()},
        "steering_noise_rad": repr(STEERING_NOISE),
    }


SHIPPED_S = 15.0  # seconds of sample_logs/autoware_mpc, the shipped bag (about 0.5 MB)


def write_autoware_sample(out_dir: str | Path, duration_s: float = 40.0) -> Path:
    """The example bag ``autoware_mpc`` (a rosbag2 directory) in ``out_dir``: 40 s for the
    bench and the README's example, :data:`SHIPPED_S` for the bag in ``sample_logs/``."""
    points = road_points(clothoid_road(AUTOWARE_ROAD)) + np.asarray(UTM_ORIGIN)
    drive = simulate_autoware(points, duration_s=duration_s)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return write_autoware_mpc_bag(out / "autoware_mpc", drive)

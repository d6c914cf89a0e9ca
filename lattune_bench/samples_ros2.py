"""ROS 2 bags of simulated drives, written by rosbags' rosbag2 writer, for tests and the bench.

A drive is simulated in Frenet coordinates along a real road (the planner itself
driving planted weights, as :func:`lattune_bench.samples.build_planted` does) and
written as a bag of global poses the way a stack records it: Nav2 style
(``/odom`` Odometry and a ``/plan`` Path) or Autoware style
(``/localization/kinematic_state`` Odometry at 30-50 Hz with GNSS/INS-like
noise, and ``/planning/scenario_planning/trajectory`` snapshots of 200 points at
10 Hz, in UTM-sized map coordinates). rosbags writes the QoS metadata and the
``ros2msg`` schemas as ``ros2 bag record -s mcap`` does; the Autoware message
types, which rosbags does not ship, are registered from their ``.msg`` text.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from lattune_bench.samples import PLANTED_WEIGHTS, PreviewDriver, SensorNoise, speed_profile
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import PlannerSettings
from lattune_core.drive import DriveLog
from lattune_core.io import drive_from_arrays
from lattune_core.io.projection import PathGeometry, path_geometry
from lattune_core.io.ros2 import drive_reference
from lattune_core.reference import ReferencePath

# The Autoware messages as their packages define them (field names and types).
AUTOWARE_MSGS = {
    "autoware_planning_msgs/msg/TrajectoryPoint": """builtin_interfaces/Duration time_from_start
geometry_msgs/Pose pose
float32 longitudinal_velocity_mps
float32 lateral_velocity_mps
float32 acceleration_mps2
float32 heading_rate_rps
float32 front_wheel_angle_rad
float32 rear_wheel_angle_rad
""",
    "autoware_planning_msgs/msg/Trajectory": """std_msgs/Header header
autoware_planning_msgs/TrajectoryPoint[] points
""",
    "autoware_vehicle_msgs/msg/SteeringReport": """builtin_interfaces/Time stamp
float32 steering_tire_angle
""",
}
# The older autoware_auto_* packages define the same fields under their own names.
AUTOWARE_MSGS["autoware_auto_planning_msgs/msg/TrajectoryPoint"] = AUTOWARE_MSGS[
    "autoware_planning_msgs/msg/TrajectoryPoint"
]
AUTOWARE_MSGS["autoware_auto_planning_msgs/msg/Trajectory"] = """std_msgs/Header header
autoware_auto_planning_msgs/TrajectoryPoint[] points
"""
UTM_ORIGIN = (691_234.5, 5_334_567.25)  # m east, north: the size of real UTM coordinates
START_NS = 1_700_000_000_000_000_000


def typestore() -> Typestore:
    """ROS 2 Humble's types plus the Autoware messages above."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in AUTOWARE_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def track_points(csv_path: str | os.PathLike[str], length_m: float, start_m: float = 0.0):
    """Map points (n×2) of a racetrack centre line from ``start_m`` on, ``length_m`` long.

    The CSVs are closed loops; the points are taken round the loop as often as needed.
    """
    loop = np.loadtxt(csv_path, delimiter=",", comments="#", usecols=(0, 1))
    steps = np.hypot(*np.diff(np.vstack([loop, loop[:1]]), axis=0).T)
    lap = float(steps.sum())
    laps = int(np.ceil((start_m + length_m) / lap)) + 1
    points = np.vstack([loop] * laps)
    s = np.concatenate([[0.0], np.cumsum(np.tile(steps, laps))[:-1]])
    keep = (s >= start_m) & (s <= start_m + length_m)
    return points[keep]


@dataclass(frozen=True)
class SimulatedDrive:
    """A drive in Frenet coordinates along ``geometry`` and its global poses at ``t_ns``."""

    points: np.ndarray  # the road's map points (n×2), as a Path or a CSV would give them
    geometry: PathGeometry
    frenet: DriveLog  # the twin: the same drive as a lattune-layout drive
    t_ns: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    yaw_rate: np.ndarray


def simulate(
    points: np.ndarray,
    *,
    rate_hz: float,
    duration_s: float,
    origin: tuple[float, float] = (0.0, 0.0),
    start_offset: float = 0.5,
    start_s: float = 2.0,
    seed: int = 1,
) -> SimulatedDrive:
    """The planner driving :data:`PLANTED_WEIGHTS` along the road through ``points``.

    The road's geometry is what the importer derives from those points; the drive
    is simulated at ``rate_hz``, its state read off as poses (rear axle on the
    road at s, offset d along the normal, heading θ, yaw rate v κ).
    """
    rng = np.random.default_rng(seed)
    xy = points + np.asarray(origin)
    geometry = path_geometry(xy[:, 0], xy[:, 1])
    reference = drive_reference(geometry)
    n = round(duration_s * rate_hz) + 1
    t = np.arange(n) / rate_hz
    v = speed_profile(t, 16.0, ((5.0, 8.0, 22.0), (duration_s * 0.6, 6.0, 17.0)))
    v = v + 0.05 * np.sin(0.7 * t + rng.uniform(0, 6))
    s = start_s + np.concatenate([[0.0], np.cumsum(np.diff(t) * (v[1:] + v[:-1]) / 2)])
    theta_r, kappa_r, _ = reference.sample(s)
    start = np.column_stack([np.zeros(n), theta_r, kappa_r])
    start[0, 0] = start_offset
    seed_drive = drive_from_arrays(t, s, v, *start.T, reference)
    run = closed_loop(seed_drive, PlannerSettings(), PLANTED_WEIGHTS, backend="fast")
    if run.failure is not None:
        raise RuntimeError(f"simulated drive: the planner failed at {run.failure}")
    d, theta, kappa = run.states[:, 0], run.states[:, 1], run.states[:, 2]
    frenet = drive_from_arrays(
        t, s, v, d, theta, kappa, reference, start_time_ns=START_NS, source="<twin>"
    )
    cx = np.interp(s, geometry.s, geometry.x)
    cy = np.interp(s, geometry.s, geometry.y)
    heading = np.interp(s, geometry.s, geometry.theta)
    x = geometry.origin[0] + cx - d * np.sin(heading)
    y = geometry.origin[1] + cy + d * np.cos(heading)
    t_ns = START_NS + np.rint(t * 1e9).astype(np.int64)
    return SimulatedDrive(xy, geometry, frenet, t_ns, x, y, theta, v, v * kappa)


class BagWriter:
    """A rosbag2 (MCAP storage, zstd) written by rosbags, with the ROS 2 types it needs."""

    def __init__(self, directory: Path) -> None:
        self.store = typestore()
        self.types = self.store.types
        if directory.exists():
            shutil.rmtree(directory)
        self.writer = Writer(directory, version=9, storage_plugin=StoragePlugin.MCAP)
        self.file = directory / f"{directory.name}.mcap"

    def __enter__(self) -> BagWriter:
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.writer.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.writer.close()

    def topic(self, name: str, msgtype: str) -> Any:
        return self.writer.add_connection(name, msgtype, typestore=self.store)

    def write(self, connection: Any, log_ns: int, message: Any) -> None:
        data = self.store.serialize_cdr(message, connection.msgtype)
        self.writer.write(connection, int(log_ns), data)

    def raw(self, connection: Any, log_ns: int, data: bytes) -> None:
        self.writer.write(connection, int(log_ns), data)

    # message builders --------------------------------------------------------------

    def header(self, log_ns: int, frame: str) -> Any:
        T = self.types
        stamp = T["builtin_interfaces/msg/Time"](
            sec=int(log_ns // 10**9), nanosec=int(log_ns % 10**9)
        )
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def pose(self, x: float, y: float, yaw: float) -> Any:
        T = self.types
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
            ),
        )

    def odometry(self, log_ns: int, x, y, yaw, v, yaw_rate, frame: str = "map") -> Any:
        T = self.types
        covariance = np.zeros(36)
        return T["nav_msgs/msg/Odometry"](
            header=self.header(log_ns, frame),
            child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(x, y, yaw), covariance=covariance
            ),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](
                    linear=T["geometry_msgs/msg/Vector3"](x=float(v), y=0.0, z=0.0),
                    angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=float(yaw_rate)),
                ),
                covariance=covariance,
            ),
        )

    def pose_stamped(self, log_ns: int, x, y, yaw, frame: str = "map") -> Any:
        return self.types["geometry_msgs/msg/PoseStamped"](
            header=self.header(log_ns, frame), pose=self.pose(x, y, yaw)
        )

    def pose_with_covariance(self, log_ns: int, x, y, yaw, frame: str = "map") -> Any:
        T = self.types
        return T["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=self.header(log_ns, frame),
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(x, y, yaw), covariance=np.diag([0.01, 0.01, 0, 0, 0, 0.001]).ravel()
            ),
        )

    def path(self, log_ns: int, xy: np.ndarray, frame: str = "map") -> Any:
        heading = _headings(xy)
        poses = [
            self.pose_stamped(log_ns, px, py, h, frame)
            for (px, py), h in zip(xy, heading, strict=True)
        ]
        return self.types["nav_msgs/msg/Path"](header=self.header(log_ns, frame), poses=poses)

    def trajectory(
        self,
        log_ns: int,
        xy: np.ndarray,
        speed: float,
        frame: str = "map",
        package: str = "autoware_planning_msgs",
    ) -> Any:
        T = self.types
        heading = _headings(xy)
        point = T[f"{package}/msg/TrajectoryPoint"]
        duration = T["builtin_interfaces/msg/Duration"]
        points = [
            point(
                time_from_start=duration(sec=0, nanosec=0),
                pose=self.pose(px, py, h),
                longitudinal_velocity_mps=float(speed),
                lateral_velocity_mps=0.0,
                acceleration_mps2=0.0,
                heading_rate_rps=0.0,
                front_wheel_angle_rad=0.0,
                rear_wheel_angle_rad=0.0,
            )
            for (px, py), h in zip(xy, heading, strict=True)
        ]
        return T[f"{package}/msg/Trajectory"](header=self.header(log_ns, frame), points=points)


def _headings(xy: np.ndarray) -> np.ndarray:
    step = np.diff(xy, axis=0, append=xy[-1:] + (xy[-1:] - xy[-2:-1]))
    return np.arctan2(step[:, 1], step[:, 0])


def write_nav2_bag(directory: Path, drive: SimulatedDrive) -> Path:
    """``/odom`` at the drive's rate and one ``/plan`` Path of the road's points, Nav2 style."""
    xy = drive.points
    with BagWriter(directory) as bag:
        odom = bag.topic("/odom", "nav_msgs/msg/Odometry")
        plan = bag.topic("/plan", "nav_msgs/msg/Path")
        bag.write(plan, drive.t_ns[0] - 1_000_000, bag.path(drive.t_ns[0], xy))
        for log_ns, x, y, yaw, v, w in _rows(drive):
            bag.write(odom, log_ns, bag.odometry(log_ns, x, y, yaw, v, w, "odom"))
    return bag.file


def _rows(drive: SimulatedDrive) -> Iterator[tuple[int, float, float, float, float, float]]:
    for k in range(len(drive.t_ns)):
        yield (
            int(drive.t_ns[k]),
            float(drive.x[k]),
            float(drive.y[k]),
            float(drive.yaw[k]),
            float(drive.v[k]),
            float(drive.yaw_rate[k]),
        )


@dataclass(frozen=True)
class GnssInsNoise:
    """Localisation error of a GNSS/INS: white plus slowly drifting position, heading, rates."""

    position: float = 0.01  # m, white
    position_drift: float = 0.01  # m, AR(1) over drift_time
    yaw: float = 0.0005  # rad
    speed: float = 0.01  # m/s
    yaw_rate: float = 0.0005  # rad/s
    drift_time: float = 5.0  # s


def write_autoware_bag(
    directory: Path,
    drive: SimulatedDrive,
    *,
    odometry_hz: float = 30.0,
    snapshot_points: int = 200,
    snapshot_hz: float = 10.0,
    behind_m: float = 10.0,
    noise: GnssInsNoise | None = GnssInsNoise(),
    seed: int = 7,
) -> Path:
    """Autoware-style topics: noisy kinematic state at ``odometry_hz``, trajectory snapshots.

    The simulated drive (its own rate) is interpolated to the odometry rate; each
    snapshot is ``snapshot_points`` points at 1 m along the road from ``behind_m``
    behind the ego's arc length.
    """
    rng = np.random.default_rng(seed)
    g = drive.geometry
    t0, t1 = int(drive.t_ns[0]), int(drive.t_ns[-1])
    t_ns = t0 + np.arange(0, t1 - t0 + 1, round(1e9 / odometry_hz), dtype=np.int64)
    frenet = drive.frenet
    tt = (t_ns - t0) / 1e9
    s = np.interp(tt, frenet.t, frenet.s)
    state = {
        name: np.interp(tt, frenet.t, getattr(frenet, name))
        for name in ("v", "d", "theta", "kappa")
    }
    heading = np.interp(s, g.s, g.theta)
    x = g.origin[0] + np.interp(s, g.s, g.x) - state["d"] * np.sin(heading)
    y = g.origin[1] + np.interp(s, g.s, g.y) + state["d"] * np.cos(heading)
    yaw, v = state["theta"].copy(), state["v"].copy()
    w = v * state["kappa"]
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
    every = round(odometry_hz / snapshot_hz)
    with BagWriter(directory) as bag:
        odom = bag.topic("/localization/kinematic_state", "nav_msgs/msg/Odometry")
        plan = bag.topic(
            "/planning/scenario_planning/trajectory", "autoware_planning_msgs/msg/Trajectory"
        )
        for k in range(len(t_ns)):
            log_ns = int(t_ns[k])
            if k % every == 0:
                along = s[k] - behind_m + np.arange(snapshot_points, dtype=np.float64)
                along = along[(along >= 0) & (along <= g.length)]
                xy = np.column_stack([np.interp(along, g.s, g.x), np.interp(along, g.s, g.y)])
                xy += np.asarray(g.origin)
                bag.write(plan, log_ns, bag.trajectory(log_ns, xy, float(v[k])))
            bag.write(odom, log_ns, bag.odometry(log_ns, x[k], y[k], yaw[k], v[k], w[k]))
    return bag.file


def _nav2_twin(out: Path, tracks: Path) -> tuple[Path, SimulatedDrive]:
    """``nav2_twin``: 30 s along Monza, /odom + /plan, into ``out``; the bag and its drive."""
    twin = simulate(track_points(tracks / "Monza.csv", 1200.0, 100.0), rate_hz=10, duration_s=30)
    return write_nav2_bag(out / "nav2_twin", twin), twin


def write_nav2_sample(out_dir: str | os.PathLike[str], tracks: str | os.PathLike[str]) -> Path:
    """The Nav2 bag of :func:`write_sample_bags` alone (``sample_logs/nav2_twin``, 34 kB),
    with the racetrack database's licence beside it: the bag's road is Monza's."""
    out, tracks = Path(out_dir), Path(tracks)
    out.mkdir(parents=True, exist_ok=True)
    (out / TRACK_LICENCE).write_bytes((tracks.parent / "LICENSE").read_bytes())
    return _nav2_twin(out, tracks)[0]


TRACK_LICENCE = "LICENSE.racetrack-database.LGPL-3.0"  # TUMFTM's racetrack-database


def write_sample_bags(
    out_dir: str | os.PathLike[str], tracks: str | os.PathLike[str]
) -> list[Path]:
    """The example bags (and the Frenet twin) on the circuits in ``tracks``, into ``out_dir``.

    ``nav2_twin``: Monza, /odom + /plan, with ``nav2_twin_frenet.mcap`` the same
    drive as a lattune-layout log; ``autoware``: Silverstone in UTM coordinates,
    noisy 30 Hz odometry and 200-point trajectory snapshots at 10 Hz.
    """
    from lattune_core.io import write_drive_log

    out, tracks = Path(out_dir), Path(tracks)
    out.mkdir(parents=True, exist_ok=True)
    nav2, twin = _nav2_twin(out, tracks)
    write_drive_log(out / "nav2_twin_frenet.mcap", twin.frenet)
    drive = simulate(
        track_points(tracks / "Silverstone.csv", 1000.0),
        rate_hz=10,
        duration_s=30,
        origin=UTM_ORIGIN,
        start_offset=1.0,
    )
    autoware = write_autoware_bag(out / "autoware", drive)
    return [nav2, out / "nav2_twin_frenet.mcap", autoware]


# --------------------------------------------------------------------------- noisy recordings


def laid_out(
    reference: ReferencePath,
    *,
    origin: tuple[float, float] = UTM_ORIGIN,
    heading: float = 2.5,
    step: float = 0.1,
) -> PathGeometry:
    """The road of ``reference`` (its κ_r(s)) in map coordinates: the truth a bag's points sample.

    κ is interpolated every ``step`` m, θ = ∫κ ds and x, y = ∫(cos θ, sin θ) ds by the
    trapezoid rule from ``heading`` at ``origin``, so position, heading and curvature
    agree to ~1e-7 m over a kilometre.
    """
    s = np.arange(0.0, reference.s[-1] + step / 2, step)
    kappa = np.interp(s, reference.s, reference.kappa)
    theta = heading + np.concatenate([[0.0], np.cumsum(step * (kappa[1:] + kappa[:-1]) / 2)])

    def integral(values: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(step * (values[1:] + values[:-1]) / 2)])

    return PathGeometry(origin, s, integral(np.cos(theta)), integral(np.sin(theta)), theta, kappa)


@dataclass(frozen=True)
class RecordedDrive:
    """A drive along ``geometry``: its true motion on a fine grid and its lattune-layout twin.

    ``fine_t`` (s from the start), ``fine_s``, ``fine_v`` and ``fine_states``
    ([d, θ, κ, κ̇]) are the motion itself at ``FINE_HZ``; ``twin`` is the drive as
    a lattune-layout log at ``TWIN_HZ``, with a production sensor's noise, on the
    road's exact reference.
    """

    geometry: PathGeometry
    twin: DriveLog
    fine_t: np.ndarray
    fine_s: np.ndarray
    fine_v: np.ndarray
    fine_states: np.ndarray

    def poses(self, rate_hz: float) -> tuple[np.ndarray, ...]:
        """Times (ns), map x, y, yaw, speed and yaw rate of the true motion at ``rate_hz``."""
        every = round(FINE_HZ / rate_hz)
        pick = slice(None, None, every)
        t, s, v, states = (
            self.fine_t[pick],
            self.fine_s[pick],
            self.fine_v[pick],
            self.fine_states[pick],
        )
        return (
            START_NS + np.rint(t * 1e9).astype(np.int64),
            *self.map_poses(s, states),
            v,
            v * states[:, 2],
        )

    def map_poses(
        self, s: np.ndarray, states: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Map x, y and yaw of the rear axle at arc length s, offset d, heading θ."""
        g = self.geometry
        heading = np.interp(s, g.s, g.theta)
        x = g.origin[0] + np.interp(s, g.s, g.x) - states[:, 0] * np.sin(heading)
        y = g.origin[1] + np.interp(s, g.s, g.y) + states[:, 0] * np.cos(heading)
        return x, y, states[:, 1]

    def points(self, spacing: float) -> np.ndarray:
        """Map points of the road every ``spacing`` m, as a clean planner's Path has them."""
        g = self.geometry
        along = np.arange(0.0, g.length, spacing)
        xy = np.column_stack([np.interp(along, g.s, g.x), np.interp(along, g.s, g.y)])
        return xy + np.asarray(g.origin)


FINE_HZ = 50.0
TWIN_HZ = 10.0
# A production sensor's slow error (an AR(1) bias over a second): it survives any smoothing
# of the poses, so the twin and a bag of the same drive share it.
RECORDING_NOISE = SensorNoise(white=(0.0, 0.0, 0.0), drift=(0.005, 0.0003, 2e-5))


def recorded_drive(
    reference: ReferencePath,
    *,
    duration_s: float = 60.0,
    seed: int = 17,
    driver: PreviewDriver | None = None,
    weights: np.ndarray = PLANTED_WEIGHTS,
    noise: SensorNoise = RECORDING_NOISE,
    speeds: tuple[float, tuple[tuple[float, float, float], ...]] | None = None,
) -> RecordedDrive:
    """A drive along the road of ``reference`` (:func:`laid_out`), recorded with ``noise``.

    The driver is ``driver`` (a human-like preview driver), or else the planner with
    ``weights`` re-planning at ``FINE_HZ``; from 1 m left of the road, at ``speeds``
    (:func:`~lattune_bench.samples.speed_profile`'s v₀ and ramps; by default 20 m/s slowing
    to 15 and back). The motion and its recording error are at ``FINE_HZ``; the twin
    is every ``FINE_HZ / TWIN_HZ``-th recorded state.
    """
    rng = np.random.default_rng(seed)
    geometry = laid_out(reference)
    exact = drive_reference(geometry)
    t = np.arange(round(duration_s * FINE_HZ) + 1) / FINE_HZ
    v0, ramps = speeds or (20.0, ((duration_s * 0.3, 6.0, 15.0), (duration_s * 0.6, 8.0, 20.0)))
    v = speed_profile(t, v0, ramps)
    s = 2.0 + np.concatenate([[0.0], np.cumsum(np.diff(t) * (v[1:] + v[:-1]) / 2)])
    if driver is not None:
        states = driver.drive(exact, t, s, v, rng)
    else:
        theta_r, kappa_r, _ = exact.sample(s)
        start = np.column_stack([np.zeros_like(t), theta_r, kappa_r])
        start[0, 0] = 1.0
        run = closed_loop(drive_from_arrays(t, s, v, *start.T, exact), PlannerSettings(), weights)
        if run.failure is not None:
            raise RuntimeError(f"recorded drive: the planner failed at {run.failure}")
        states = run.states.copy()
    states[:, :3] += noise.sample(t, rng)
    pick = slice(None, None, round(FINE_HZ / TWIN_HZ))
    twin = drive_from_arrays(
        t[pick],
        s[pick],
        v[pick],
        *states[pick, :3].T,
        exact,
        start_time_ns=START_NS,
        source="<twin>",
    )
    return RecordedDrive(geometry, twin, t, s, v, states)


def write_twin_odometry_bag(directory: Path, drive: RecordedDrive, plan: np.ndarray) -> Path:
    """``/odom`` at 10 Hz as the twin records it (pose, speed, yaw rate v κ) and ``/plan``."""
    twin = drive.twin
    states = np.column_stack([twin.d, twin.theta])
    x, y, yaw = drive.map_poses(twin.s, states)
    t_ns = twin.start_time_ns + np.rint(twin.t * 1e9).astype(np.int64)
    with BagWriter(directory) as bag:
        odom = bag.topic("/odom", "nav_msgs/msg/Odometry")
        topic = bag.topic("/plan", "nav_msgs/msg/Path")
        bag.write(topic, int(t_ns[0]) - 1_000_000, bag.path(int(t_ns[0]), plan))
        for k, log_ns in enumerate(t_ns.tolist()):
            w = twin.v[k] * twin.kappa[k]
            bag.write(odom, log_ns, bag.odometry(log_ns, x[k], y[k], yaw[k], twin.v[k], w, "map"))
    return bag.file


def grid_plan(drive: RecordedDrive, cell: float = 0.05) -> np.ndarray:
    """A grid planner's path (NavFn, Smac on a ``cell`` m costmap): a point every cell, on the grid.

    Consecutive points that round to the same cell are one point, so the path is a
    staircase of cell-sized steps.
    """
    points = np.round(drive.points(cell) / cell) * cell
    keep = np.concatenate([[True], np.any(np.diff(points, axis=0) != 0, axis=1)])
    return points[keep]


def write_noisy_pose_bag(
    directory: Path,
    drive: RecordedDrive,
    *,
    rate_hz: float = 50.0,
    position: float = 0.01,
    yaw: float = np.deg2rad(0.1),
    plan_spacing: float = 1.0,
    seed: int = 5,
) -> Path:
    """AMCL-style ``/amcl_pose`` (PoseWithCovarianceStamped, no twist) at ``rate_hz`` with white
    noise of ``position`` m and ``yaw`` rad on the true motion, and a clean ``/plan``."""
    rng = np.random.default_rng(seed)
    t_ns, x, y, heading, _, _ = drive.poses(rate_hz)
    n = len(t_ns)
    x = x + position * rng.standard_normal(n)
    y = y + position * rng.standard_normal(n)
    heading = heading + yaw * rng.standard_normal(n)
    with BagWriter(directory) as bag:
        pose = bag.topic("/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped")
        topic = bag.topic("/plan", "nav_msgs/msg/Path")
        bag.write(
            topic, int(t_ns[0]) - 1_000_000, bag.path(int(t_ns[0]), drive.points(plan_spacing))
        )
        for k, log_ns in enumerate(t_ns.tolist()):
            bag.write(pose, log_ns, bag.pose_with_covariance(log_ns, x[k], y[k], heading[k]))
    return bag.file

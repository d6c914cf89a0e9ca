"""Import a drive from a ROS 2 bag: the ego's poses projected onto a recorded reference path.

A bag recorded by ``ros2 bag record -s mcap`` holds CDR messages with their
``ros2msg`` schemas. The importer picks the topics by message type (or as the
user says), decodes only those with rosbags' CDR deserializer from the schema
text embedded in the bag, and turns them into the engine's ordinary drive:

- pose: ``nav_msgs/msg/Odometry`` (speed and yaw rate as recorded), or
  ``geometry_msgs/msg/PoseStamped`` / ``PoseWithCovarianceStamped`` (speed and yaw
  rate by differences of the poses);
- reference: ``nav_msgs/msg/Path`` or ``autoware_planning_msgs/msg/Trajectory``
  (also ``autoware_auto_planning_msgs``), published once or as receding snapshots,
  stitched into one path so that the reference at a pose is the latest snapshot
  at or before it; or a CSV file of map points;
- curvature: yaw rate / speed (gated below ``min_speed``), or tan(δ)/L from an
  ``autoware_vehicle_msgs/msg/SteeringReport`` with a wheelbase.

The poses are put on the planner's cycle (``rate_hz``, never upsampled),
projected onto the reference (:mod:`.projection`), and split at gaps and
standstills exactly as lattune-layout logs are. Every refusal is one line.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
from array import array
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import numpy as np
from mcap.records import Channel, Schema

from ...drive import DriveLog
from ...errors import DamagedLogError, DriveLogError
from ...reference import ReferencePath
from ...repair import split_drive
from ..actuator import ActuatorFit, fit_delay_lag
from ..import_settings import CONTROL, ODOMETRY, PATH, POSE_STAMPED, ImportSettings
from ..mcap_container import (
    LoadLimits,
    Scan,
    bag_folder_files,
    scan_log,
    shown,
    summary_hint,
)
from ..projection import (
    GeometryError,
    PathGeometry,
    Projection,
    distinct_points,
    extended,
    geometry_notes,
    path_geometry,
    project,
)
from ..validate import MAX_ABS_KAPPA, build_drive
from .decode import _collector_paused, _Decoder
from .kinematics import _curvature_from_yaw_rate, pose_kinematics, resample, smoothed_curvature
from .roles import Roles, _check_roles, _chosen, _hint_topics, bag_topics, detect_roles
from .stitch import Stitcher

REFERENCE_STEP_M = 1.0  # arc-length spacing of the drive's reference path
REVERSING_SPEED = 0.1  # m/s backwards beyond which a pose counts as reversing


_POSE_BATCH = 256  # poses decoded together, as columns (a few hundred kB of messages held)


class _Poses:
    """Decoded poses: log_time, header.stamp, x, y, yaw and, from Odometry, speed and yaw rate.

    Held as packed columns (8 bytes a value), so a long recording's poses stay small.
    The messages are decoded _POSE_BATCH at a time, as NumPy columns where they share
    one layout (:meth:`.decode._Reading.columns`; an Odometry topic's all do), one by one
    otherwise; :meth:`flush` decodes those still held.
    """

    def __init__(self, decoder: _Decoder) -> None:
        self.log_ns = array("q")
        self.stamp_ns = array("q")
        self.columns = tuple(array("d") for _ in range(5))  # x, y, yaw, v, yaw rate
        self.frame: str | None = None
        pose = "pose" if decoder.type == POSE_STAMPED else "pose.pose"
        fields = ["header.frame_id", "header.stamp.sec", "header.stamp.nanosec"]
        fields += [f"{pose}.position.{a}" for a in "xy"]
        fields += [f"{pose}.orientation.{a}" for a in "xyzw"]
        self._twist = decoder.type == ODOMETRY
        if self._twist:
            fields += ["twist.twist.linear.x", "twist.twist.angular.z"]
        self._read = decoder.reader(*fields)
        self._held: list[bytes] = []
        self._held_ns: list[int] = []

    def __len__(self) -> int:
        return len(self.log_ns)

    def __call__(self, log_time: int, data: bytes) -> None:
        self._held.append(data)
        self._held_ns.append(log_time)
        if len(self._held) >= _POSE_BATCH:
            self.flush()

    def flush(self) -> None:
        """Decode the messages held, in their order (a message that does not decode says so
        here, as it would have on arrival: whatever arrived after it is not decoded yet)."""
        datas, times = self._held, self._held_ns
        if not datas:
            return
        self._held, self._held_ns = [], []
        columns = self._read.columns(datas)
        if columns is None:
            for log_time, data in zip(times, datas, strict=True):
                self._one(log_time, data)
            return
        frame, sec, nanosec, x, y, qx, qy, qz, qw, *twist = columns
        if self.frame is None:
            self.frame = frame
        v, w = twist if self._twist else (np.full(len(x), math.nan),) * 2
        yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        stamp = sec.astype(np.int64) * 1_000_000_000 + nanosec.astype(np.int64)
        self.log_ns.frombytes(np.array(times, dtype=np.int64).tobytes())
        self.stamp_ns.frombytes(stamp.tobytes())
        for column, values in zip(self.columns, (x, y, yaw, v, w), strict=True):
            column.frombytes(values.astype(np.float64).tobytes())

    def _one(self, log_time: int, data: bytes) -> None:
        if self._twist:
            frame, sec, nanosec, x, y, qx, qy, qz, qw, v, w = self._read(log_time, data)
        else:
            frame, sec, nanosec, x, y, qx, qy, qz, qw = self._read(log_time, data)
            v = w = math.nan
        if self.frame is None:
            self.frame = frame
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        self.log_ns.append(log_time)
        self.stamp_ns.append(sec * 1_000_000_000 + nanosec)
        columns = self.columns
        columns[0].append(x)
        columns[1].append(y)
        columns[2].append(yaw)
        columns[3].append(v)
        columns[4].append(w)

    def latest(self) -> tuple[float, float] | None:
        """x, y of the latest pose: of the last one held, if its layout is known, without
        decoding the rest yet."""
        if self._held:
            values = self._read.peek(self._held[-1])
            if values is not None:
                return values[3], values[4]
            self.flush()
        return (self.columns[0][-1], self.columns[1][-1]) if self.log_ns else None

    def arrays(self) -> tuple[np.ndarray, ...]:
        """log_ns and header stamps (int64 ns), then the five columns (float64), by log time."""
        self.flush()
        log_ns = np.frombuffer(self.log_ns, dtype=np.int64)
        order = np.argsort(log_ns, kind="stable")
        stamp_ns = np.frombuffer(self.stamp_ns, dtype=np.int64)
        columns = (np.frombuffer(c, dtype=np.float64)[order] for c in self.columns)
        return (log_ns[order], stamp_ns[order], *columns)


_TAIL_BYTES = 64  # a snapshot's last bytes: its last points, which a new plan changes


class _References:
    """Decoded Path or Trajectory messages, stitched; the first header.frame_id.

    A snapshot republished unchanged (a planner at standstill sending its last
    trajectory again) differs from the previous one only in its header, so when
    the bytes after the header are the same it is counted without being decoded.
    (A Nav2 Path's poses carry stamps of their own, so its copies rarely match.)
    Only a message as long as the previous one, ending in the same bytes, can be
    such a copy; for any other the header is not even looked at.
    """

    def __init__(self, decoder: _Decoder, poses: _Poses) -> None:
        self.decode = decoder
        self.poses = poses
        self.stitcher = Stitcher()
        self.frame: str | None = None
        self._previous: bytes | None = None
        self._previous_rest: tuple[bytes, int, bytes] | None = None
        self._frame = decoder.getter("header.frame_id")
        self._items = decoder.getter("poses" if decoder.type == PATH else "points")

    def __call__(self, log_time: int, data: bytes) -> None:
        previous = self._previous
        if (
            previous is not None
            and len(previous) == len(data)
            and previous[-_TAIL_BYTES:] == data[-_TAIL_BYTES:]
        ):
            if self._previous_rest is None:
                self._previous_rest = self.decode.after_header(previous)
            rest = self.decode.after_header(data)
            if rest is not None and rest == self._previous_rest:
                self.decode.skip()
                self.stitcher.unchanged()
                return
            self._previous_rest = rest
        else:
            self._previous_rest = None  # found when needed
        self._previous = data
        msg = self.decode(log_time, data)
        if self.frame is None:
            self.frame = self._frame(msg)
        items = self._items(msg)
        points = np.empty((len(items), 2))
        points[:, 0] = self.decode.values(items, "pose.position.x")
        points[:, 1] = self.decode.values(items, "pose.position.y")
        self.stitcher.add(points, self.poses.latest())


class _Steering:
    """Steering angles with their log time and their own ``stamp`` (the report has no header)."""

    def __init__(self, decoder: _Decoder) -> None:
        self.rows: list[tuple[int, int, float]] = []
        self._read = decoder.reader("stamp.sec", "stamp.nanosec", "steering_tire_angle")

    def __call__(self, log_time: int, data: bytes) -> None:
        sec, nanosec, angle = self._read(log_time, data)
        self.rows.append((log_time, sec * 1_000_000_000 + nanosec, float(angle)))


class _Commands:
    """The commanded steering angle (Control's lateral part) at its log time."""

    def __init__(self, decoder: _Decoder, topic: str) -> None:
        self.topic = topic
        self.rows: list[tuple[int, float]] = []
        self._read = decoder.reader("lateral.steering_tire_angle")

    def __call__(self, log_time: int, data: bytes) -> None:
        (angle,) = self._read(log_time, data)
        self.rows.append((log_time, float(angle)))


def _actuator_fit(commands: _Commands | None, steering: _Steering | None) -> ActuatorFit | None:
    """Dead time and lag from the commanded to the reported steering, on the log's clock."""
    if commands is None or steering is None or not commands.rows or not steering.rows:
        return None
    command = np.array(sorted(commands.rows))
    report = np.array(sorted((row[0], row[2]) for row in steering.rows))
    t0 = min(command[0, 0], report[0, 0])
    return fit_delay_lag(
        (command[:, 0] - t0) / 1e9, command[:, 1], (report[:, 0] - t0) / 1e9, report[:, 1]
    )


def _stamp_problem(stamps: np.ndarray) -> str | None:
    """Why header stamps (in log-time order) cannot time the messages; None if they can.

    They can when every one is set (non-zero) and none goes back in time
    (repeats are repeated measurements, dropped like repeated log times).
    """
    zero = int(np.count_nonzero(stamps == 0))
    if zero:
        return f"{zero} of {len(stamps)} are zero"
    back = np.flatnonzero(np.diff(stamps) < 0)
    if back.size:
        k = int(back[0]) + 1
        return (
            f"they go back in time at {back.size} message(s), first at message {k} "
            f"(by {(stamps[k - 1] - stamps[k]) / 1e6:.3f} ms)"
        )
    return None


# --------------------------------------------------------------------------- CSV reference


def read_reference_csv(path: str | os.PathLike[str]) -> np.ndarray:
    """Map points (n×2) from a CSV: ``x,y`` columns (or ``x_m,y_m``), more allowed, ``#`` comments.

    Without a header line naming x and y, the first two columns are x and y.
    """
    where = str(path)
    try:
        with open(path, newline="", encoding="utf-8") as stream:
            rows = [
                (n, row)
                for n, row in enumerate(csv.reader(stream), 1)
                if row and not row[0].lstrip().startswith("#") and any(c.strip() for c in row)
            ]
    except OSError as exc:
        raise DriveLogError(
            f"{where}: cannot read the reference CSV: {exc.strerror or exc}"
        ) from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise DriveLogError(f"{where}: not a CSV text file ({exc})") from None
    columns = (0, 1)
    if rows and not _numeric(rows[0][1][0]):
        names = [c.strip().lower() for c in rows[0][1]]
        found = [_column(names, ("x", "x_m")), _column(names, ("y", "y_m"))]
        if None in found:
            raise DriveLogError(
                f"{where}: line {rows[0][0]}: the header names no x and y columns "
                f"(it has {', '.join(shown(n) for n in names)})"
            )
        columns = (found[0], found[1])  # type: ignore[assignment]
        rows = rows[1:]
    points = np.empty((len(rows), 2))
    for k, (line, row) in enumerate(rows):
        for c, column in enumerate(columns):
            if column >= len(row) or not _numeric(row[column]):
                value = shown(row[column].strip()) if column < len(row) else "nothing"
                raise DriveLogError(
                    f"{where}: line {line}: column {column + 1} holds {value}, not a number"
                )
            points[k, c] = float(row[column])
    if not np.all(np.isfinite(points)):
        line = rows[int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])][0]
        raise DriveLogError(f"{where}: line {line}: a coordinate is not finite")
    return points


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _column(names: list[str], wanted: tuple[str, ...]) -> int | None:
    return next((i for i, name in enumerate(names) if name in wanted), None)


# --------------------------------------------------------------------------- the import


def import_bag(
    path: str | os.PathLike[str],
    settings: ImportSettings | None = None,
    *,
    use_intact: bool = False,
    limits: LoadLimits | None = None,
    progress: Callable[[float], None] | None = None,
) -> list[DriveLog]:
    """The bag's drive as segments, split at gaps and standstills as any log is."""
    drive = import_drive(path, settings, use_intact=use_intact, limits=limits, progress=progress)
    return split_drive(drive)[0]


def import_drive(
    path: str | os.PathLike[str],
    settings: ImportSettings | None = None,
    *,
    use_intact: bool = False,
    limits: LoadLimits | None = None,
    progress: Callable[[float], None] | None = None,
) -> DriveLog:
    """The bag's whole drive, a validated DriveLog with provenance and notes, not yet split."""
    settings = settings or ImportSettings()
    source = str(path)
    done = [0.0]

    def report(fraction: float) -> None:  # never backwards, even when read again
        if progress is not None and fraction >= done[0]:
            done[0] = fraction
            progress(fraction)

    # The roles from the summary section, if the file has one, so that the data is read
    # once; the data section read then has the last word: if its topics choose otherwise,
    # or the reading fails (a stale summary can name a wrong type), the bag is imported
    # the long way, roles from a first read, and a refusal comes from that one.
    read: tuple[Scan, _Poses, _References | None, _Steering | None, _Commands | None] | None
    read = None
    hint = summary_hint(path, limits) if bag_folder_files(path) is None else None
    if hint is not None:
        with contextlib.suppress(DriveLogError):
            roles = detect_roles(source, _hint_topics(hint), settings)
            _check_roles(source, roles, settings)
            read = _read(
                source, path, roles, hint.channels, hint.schemas, settings, limits, report, 0.0
            )
            scan = read[0]
            actual = detect_roles(source, bag_topics(scan), settings)
            if actual.problems or _chosen(actual, scan.channels, scan.schemas) != _chosen(
                roles, hint.channels, hint.schemas
            ):
                read = None
            roles = actual  # the message counts as read
    if read is None:
        first = scan_log(path, {}, limits, progress=lambda f: report(0.3 * f))
        roles = detect_roles(source, bag_topics(first), settings)
        _check_roles(source, roles, settings)
        read = _read(
            source, path, roles, first.channels, first.schemas, settings, limits, report, 0.3
        )
        if read[0].sha256 != first.sha256:
            raise DriveLogError(f"{source}: the file changed while it was being imported")
    scan, poses, references, steering, commands = read
    if scan.damage and not use_intact:
        damage = scan.damage[0]
        raise DamagedLogError(
            f"{source}: {damage.what} is damaged: {damage.reason}; refusing to tune on a damaged "
            "log",
            "use the intact parts with --use-intact (use_intact=True in Python)",
        )
    notes = [
        f"{source}: use_intact: {d.what} is damaged ({d.reason}); left out" for d in scan.damage
    ]
    if scan.truncation:
        notes.append(f"{source}: {scan.truncation}: imported the complete messages before it")
    for role in roles.detected:
        topic = roles.topics[role]
        if role != "steering" or settings.curvature == "steering":
            notes.append(f"{source}: {role}: {topic}, detected by its type")

    if references is not None:
        reference_points = references.stitcher.path()
        reference_frame = f"'{shown(references.frame or '')}'"
        reference_name = f"{roles.topics['reference'].name}"  # type: ignore[union-attr]
        if references.stitcher.snapshots > 1:
            notes.append(
                f"{source}: reference: {references.stitcher.snapshots} snapshots stitched into "
                "one path"
            )
    else:
        reference_points = read_reference_csv(settings.reference_csv)
        reference_frame = "the CSV file's (unnamed)"
        reference_name = settings.reference_csv
    spacing = references.stitcher.spacing() if references is not None else None
    drive = _drive(
        source, settings, poses, steering, reference_points, reference_frame, notes, spacing
    )
    metadata = {
        "imported_from": source,
        "imported_sha256": scan.sha256 or "",
        "importer": "lattune_core.io.ros2",
        "import_pose_topic": str(roles.topics["pose"]),
        "import_reference": (
            str(roles.topics["reference"]) if references is not None else reference_name
        ),
        "import_rate_hz": repr(float(settings.rate_hz)),
        "import_time": drive["time_base"],
        "import_farthest_m": repr(drive["farthest"]),
        "import_settings": json.dumps(asdict(settings), sort_keys=True),
    }
    if scan.files_sha256:  # a folder: what its sha256 is made of, file by file
        metadata["import_files_sha256"] = json.dumps(scan.files_sha256)
    if settings.curvature == "steering":
        metadata["import_steering_topic"] = str(roles.topics["steering"])
    fit = _actuator_fit(commands, steering)
    if fit is not None and commands is not None:
        drive["notes"].append(
            f"{source}: steering actuator from {commands.topic} to the steering report: "
            f"{fit.note()}"
        )
        metadata["import_actuator_fit"] = json.dumps(asdict(fit), sort_keys=True)
    report(1.0)
    return build_drive(
        source,
        drive["log_ns"],
        drive["columns"],
        [drive["reference"]],
        np.zeros(len(drive["log_ns"]), dtype=np.int64),
        metadata,
        tuple(drive["notes"]),
        sha256=scan.sha256,
        steer=drive["steer"],
    )


def _read(
    source: str,
    path: str | os.PathLike[str],
    roles: Roles,
    channels: dict[int, Channel],
    schemas: dict[int, Schema],
    settings: ImportSettings,
    limits: LoadLimits | None,
    report: Callable[[float], None],
    start: float,
) -> tuple[Scan, _Poses, _References | None, _Steering | None, _Commands | None]:
    """One read of the file decoding the roles' topics: the scan and what was decoded (and,
    with a steering report, Autoware's steering command, to identify the actuator)."""
    by_topic = {c.topic: c for c in channels.values()}

    def decoder(role: str, *, columns: bool = False) -> _Decoder:
        topic = roles.topics[role]
        assert topic is not None
        schema = schemas.get(by_topic[topic.name].schema_id)
        return _Decoder(source, topic.name, schema, columns=columns)

    poses = _Poses(decoder("pose"))
    sinks: dict[str, Callable[[int, bytes], None]] = {roles.topics["pose"].name: poses}  # type: ignore[union-attr]
    references = None
    if roles.topics["reference"] is not None:
        references = _References(decoder("reference", columns=True), poses)
        sinks[roles.topics["reference"].name] = references
    steering = None
    if settings.curvature == "steering" or roles.topics["steering"] is not None:
        # the curvature's source, or the steering channel δ of the drive (DriveLog.steer)
        steering = _Steering(decoder("steering"))
        sinks[roles.topics["steering"].name] = steering  # type: ignore[union-attr]
    commands = None
    command_topics = sorted(
        c.topic
        for c in channels.values()
        if (schema := schemas.get(c.schema_id)) is not None and schema.name == CONTROL
    )
    if steering is not None and command_topics:
        topic = command_topics[0]
        commands = _Commands(_Decoder(source, topic, schemas[by_topic[topic].schema_id]), topic)
        sinks[topic] = commands
    with _collector_paused():
        try:
            scan = scan_log(
                path, sinks, limits, progress=lambda f: report(start + (0.9 - start) * f)
            )
        except DriveLogError:
            poses.flush()  # a pose held that does not decode came first in the file
            raise
        poses.flush()
    return scan, poses, references, steering, commands


def _drive(
    source: str,
    settings: ImportSettings,
    poses: _Poses,
    steering: _Steering | None,
    reference_points: np.ndarray,
    reference_frame: str,
    notes: list[str],
    spacing: float | None = None,
) -> dict[str, Any]:
    """The drive's columns, reference and notes from the decoded messages; ``spacing`` the
    reference's own point spacing where stitching hides it (:meth:`.Stitcher.spacing`)."""
    if len(poses) < 2:
        raise DriveLogError(
            f"{source}: pose topic has {len(poses)} message(s); a drive needs at least 2"
        )
    t_ns, stamps, *columns = poses.arrays()
    problem = _stamp_problem(stamps)
    if steering is not None and not steering.rows and settings.curvature != "steering":
        steering = None  # no steering channel, which only the curvature needed
    if steering is not None:
        if not steering.rows:
            raise DriveLogError(f"{source}: the steering topic has no messages")
        rows = sorted(steering.rows)
        steering_ns = np.array([row[:2] for row in rows], dtype=np.int64)  # log time, stamp
        angles = np.array([row[2] for row in rows], dtype=np.float64)
        steering_problem = _stamp_problem(steering_ns[:, 1])
        timing = settings.curvature == "steering"  # the channel alone does not time the poses
        if timing and problem is None and steering_problem is not None:
            problem = f"the steering reports' stamps cannot be used: {steering_problem}"
    if problem is None:
        time_base = "header.stamp"
        t_ns = stamps
    else:
        time_base = "log_time"
        notes.append(
            f"{source}: poses timed by their log time (when the recorder received them), not "
            f"their header.stamp: {problem}"
        )
    keep = np.concatenate([[True], np.diff(t_ns) > 0])
    t_ns = t_ns[keep]
    x, y, yaw, v, w = (column[keep] for column in columns)
    raw_rate = (len(t_ns) - 1) / ((t_ns[-1] - t_ns[0]) / 1e9) if t_ns[-1] > t_ns[0] else 0.0
    twist = not np.isnan(v).all()
    if not twist:
        motion = pose_kinematics(t_ns, x, y, yaw, settings.rate_hz)
        inner = motion.centred
        edge = len(t_ns) - len(t_ns[inner])
        t_ns = t_ns[inner]
        x, y, yaw = motion.x[inner], motion.y[inner], motion.yaw[inner]
        v, w = motion.v[inner], motion.yaw_rate[inner]
        notes.append(
            f"{source}: poses without twist: speed, heading and yaw rate by Savitzky–Golay fits "
            f"(quadratic over {motion.window} poses, {motion.window / raw_rate:.2f} s); the poses' "
            f"noise about them is {motion.position_noise * 100:.2f} cm in position and "
            f"{math.degrees(motion.yaw_noise):.3f}° in heading"
        )
        if edge:
            notes.append(
                f"{source}: poses without twist: the first and last {edge // 2} poses support "
                "the fits only (a fit at the edge of its window is several times noisier), so "
                f"the drive starts {edge // 2 / raw_rate:.2f} s after the first pose"
            )
    reversing = int(np.count_nonzero(v < -REVERSING_SPEED))
    if reversing:
        first = (t_ns[np.flatnonzero(v < -REVERSING_SPEED)[0]] - t_ns[0]) / 1e9
        notes.append(
            f"{source}: {reversing} pose(s) reversing (v < -{REVERSING_SPEED:g} m/s), first at "
            f"t={first:.3f} s: speed taken as 0"
        )
    v = np.maximum(v, 0.0)
    delta = None
    if steering is not None:
        stamped = time_base == "header.stamp" and steering_problem is None
        at = steering_ns[:, 1 if stamped else 0]
        # Times relative to the first pose: float64 holds a 10⁹ s clock only to ~0.2 µs.
        delta = np.interp(
            (t_ns - t_ns[0]).astype(np.float64), (at - t_ns[0]).astype(np.float64), angles
        )
    if settings.curvature == "steering":
        kappa = np.tan(delta) / settings.wheelbase
    else:
        kappa = _curvature_from_yaw_rate(v, w, settings.min_speed)
    pick = resample(t_ns, settings.rate_hz)
    if len(pick) < len(t_ns):
        notes.append(
            f"{source}: poses at {raw_rate:.1f} Hz resampled to the planner's "
            f"{settings.rate_hz:g} Hz: {len(pick)} of {len(t_ns)} samples"
        )
    t_ns, x, y, yaw, v, kappa = t_ns[pick], x[pick], y[pick], yaw[pick], v[pick], kappa[pick]
    delta = None if delta is None else delta[pick]
    try:
        geometry = path_geometry(
            reference_points[:, 0], reference_points[:, 1], smoothing=settings.smoothing
        )
        shape = geometry_notes(geometry, MAX_ABS_KAPPA)
    except GeometryError as bad:
        raise DriveLogError(f"{source}: the reference path {bad}") from None
    assert geometry.fit is not None
    notes.append(f"{source}: reference: {geometry.fit.note()}")
    notes += [f"{source}: reference: {note}" for note in shape]
    projection = project(geometry, x, y, yaw)
    geometry, projection = _extended_to_the_last_poses(
        source, geometry, projection, reference_points, spacing, t_ns, (x, y, yaw), notes
    )
    distance = np.abs(projection.d)
    far = float(np.median(distance))
    if far > settings.max_distance:
        raise DriveLogError(
            f"{source}: the poses are {far:.0f} m from the reference: different frames? "
            f"(poses in '{shown(poses.frame or '')}', reference in {reference_frame})"
        )
    inside = projection.beyond == 0
    _note_beyond(source, t_ns, projection.beyond, notes)
    tight = np.abs(kappa) > MAX_ABS_KAPPA
    if tight.any():
        first = (t_ns[np.flatnonzero(tight)[0]] - t_ns[0]) / 1e9
        notes.append(
            f"{source}: {np.count_nonzero(tight)} pose(s) turn tighter than |κ| = "
            f"{MAX_ABS_KAPPA:g} 1/m (a radius under {1 / MAX_ABS_KAPPA:g} m, no manoeuvre the "
            f"lateral model covers), first at t={first:.3f} s: left out"
        )
        inside &= ~tight
    if projection.recovered.any():
        k = int(np.flatnonzero(projection.recovered)[0])
        notes.append(
            f"{source}: the match on the reference was lost and found again by a global search "
            f"at {np.count_nonzero(projection.recovered)} pose(s), first at "
            f"t={(t_ns[k] - t_ns[0]) / 1e9:.3f} s"
        )
    if np.count_nonzero(inside) < 2:
        raise DriveLogError(
            f"{source}: fewer than 2 poses lie along the reference (of {len(inside)}); the "
            "reference does not cover the drive"
        )
    farthest = float(_distances(geometry, projection, x, y).max())
    notes.append(
        f"{source}: max |d| {float(distance[inside].max()):.3f} m from the reference "
        f"({geometry.length:.1f} m long); the farthest pose, left out or not, "
        f"{farthest:.3f} m"
    )
    s = projection.s[inside]
    held = np.maximum.accumulate(s)
    back = np.flatnonzero(held > s)
    if back.size:
        k = int(back[0])
        notes.append(
            f"{source}: s steps back along the reference at {back.size} sample(s) (a standstill's "
            f"pose noise, or reversing), by up to {float((held - s).max()) * 1000:.1f} mm, first "
            f"at t={(t_ns[inside][k] - t_ns[0]) / 1e9:.3f} s: held at its farthest so far"
        )
    kappa = kappa[inside]
    if twist and settings.curvature == "yaw_rate":
        kappa = _smoothed(source, t_ns[inside], kappa, notes)
    columns = {
        "s": held,
        "v": v[inside],
        "d": projection.d[inside],
        "theta": projection.theta[inside],
        "kappa": kappa,
    }
    return {
        "log_ns": t_ns[inside],
        "columns": columns,
        "reference": drive_reference(geometry),
        "steer": None if delta is None else delta[inside],
        "notes": notes,
        "time_base": time_base,
        "farthest": farthest,
    }


def _smoothed(source: str, t_ns: np.ndarray, kappa: np.ndarray, notes: list[str]) -> np.ndarray:
    """The samples' κ from a noisy recorded yaw rate, through its smoothing spline (noted);
    a clean one's as recorded."""
    fit = smoothed_curvature((t_ns - t_ns[0]) / 1e9, kappa)
    if fit is None:
        return kappa
    notes.append(
        f"{source}: curvature: the yaw rate / speed is noisy, {fit.noise:.2g} 1/m rms about a "
        f"cubic smoothing spline in time through its {len(kappa)} samples (λ by generalised "
        "cross-validation, as the reference's geometry): κ is taken from the spline; the "
        f"first sample's, where the re-simulation starts, {kappa[0]:+.4g} → "
        f"{fit.kappa[0]:+.4g} 1/m"
    )
    return fit.kappa


def _extended_to_the_last_poses(
    source: str,
    geometry: PathGeometry,
    projection: Projection,
    points: np.ndarray,
    spacing: float | None,
    t_ns: np.ndarray,
    poses: tuple[np.ndarray, np.ndarray, np.ndarray],
    notes: list[str],
) -> tuple[PathGeometry, Projection]:
    """The reference extended straight to the poses past its last point by less than the
    spacing of its points (their median chord, or the snapshots' own ``spacing`` where that
    is wider), and the poses projected on it again.

    The reference's points sample the road that far apart, so its last point can fall up
    to one spacing short of where the driver went (trajectory snapshots a metre apart end
    where the road does, and a car crawling to its stop passes that point): the lattune
    layout keeps those samples, so the import does too, on the straight extension the
    planner drives past the end. Stitched snapshots of a crawl are as dense as the ego
    moves (15 cm apart at 1.5 m/s), their last point still up to a metre short, so the
    snapshots' spacing counts. Poses farther past it are left out, as before.
    """
    ahead = np.flatnonzero(projection.beyond == 1)
    if ahead.size == 0:
        return geometry, projection
    px, py = distinct_points(points[:, 0], points[:, 1])
    chord = float(np.median(np.hypot(np.diff(px), np.diff(py))))
    if spacing is not None:
        chord = max(chord, spacing)
    past = projection.s[ahead] - geometry.length
    near = ahead[past <= chord]
    if near.size == 0:
        return geometry, projection
    reach = float(past[past <= chord].max())
    longer = extended(geometry, reach)
    first, last = (t_ns[near[[0, -1]]] - t_ns[0]) / 1e9
    notes.append(
        f"{source}: {near.size} pose(s) lie up to {reach:.2f} m past the reference's last "
        f"point, t = {first:.3f}…{last:.3f} s, within the {chord:.2f} m its points are "
        "apart: the reference is extended straight to them, as the planner extends it"
    )
    return longer, project(longer, *poses)


def _distances(
    geometry: PathGeometry, projection: Projection, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """Each pose's distance from the reference: |d| along it, to the nearer end beyond it."""
    distance = np.abs(projection.d)
    out = np.flatnonzero(projection.beyond)
    if out.size:
        end = np.where(projection.beyond[out] < 0, 0, len(geometry.s) - 1)
        ox, oy = geometry.origin
        distance[out] = np.hypot(x[out] - ox - geometry.x[end], y[out] - oy - geometry.y[end])
    return distance


def drive_reference(geometry: PathGeometry, step: float = REFERENCE_STEP_M) -> ReferencePath:
    """The drive's θ_r(s), κ_r(s) from the geometry, at ``step`` m (and its end)."""
    s = np.arange(0.0, geometry.length, step)
    if geometry.length - s[-1] < step / 2 and len(s) > 1:
        s = s[:-1]
    s = np.append(s, geometry.length)
    return ReferencePath(
        s=s,
        theta=np.interp(s, geometry.s, geometry.theta),
        kappa=np.interp(s, geometry.s, geometry.kappa),
    )


def _note_beyond(source: str, t_ns: np.ndarray, beyond: np.ndarray, notes: list[str]) -> None:
    for side, where in ((-1, "before the start"), (1, "past the end")):
        out = np.flatnonzero(beyond == side)
        if out.size:
            first, last = (t_ns[out[[0, -1]]] - t_ns[0]) / 1e9
            notes.append(
                f"{source}: {out.size} pose(s) lie {where} of the reference, t = "
                f"{first:.3f}…{last:.3f} s: left out"
            )

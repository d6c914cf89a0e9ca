"""Import a drive from an Apollo cyber ``.record``: localization projected onto the planned path.

An Apollo record holds protobuf messages with their ``.proto`` descriptors, one channel
each; ``cyber_record`` (pure Python, the ``apollo`` extra) reads them. The import takes

- pose: ``/apollo/localization/pose`` (LocalizationEstimate): position, ``pose.heading``
  (or Apollo's ``QuaternionToHeading`` where it is unset), yaw rate ω from
  ``angular_velocity_vrf.z`` (else ``angular_velocity.z``), as Apollo's
  VehicleStateProvider does;
- reference: ``/apollo/planning`` (ADCTrajectory), receding snapshots of
  ``trajectory_point`` stitched into one path exactly as a ROS 2 bag's trajectories are
  (:class:`lattune_core.io.ros2.Stitcher`); a record made in navigation mode (the
  relative map plans in the car's frame) has each snapshot put on the map at the car's
  pose as it arrived;
- steering: ``/apollo/canbus/chassis`` (Chassis): speed v = ``speed_mps`` (the speed
  Apollo's controller uses), the steering channel ``steer`` = ``steering_percentage``
  (percent of the steering wheel's single-direction travel, left positive; not radians:
  the drive's metadata says ``steer_unit = percent``), and ``gear_location`` and
  ``driving_mode``, which say which stretches the controller drove.

Poses in reverse gear, or while the steering is not Apollo's (``driving_mode`` other than
COMPLETE_AUTO_DRIVE or AUTO_STEER_ONLY), are cut out with a note: the stretches between
are imported one by one, each projected onto the reference, resampled, checked and split
at gaps and standstills by the ROS 2 import's own code (:func:`lattune_core.io.ros2`'s
drive assembly and :func:`lattune_core.repair.split_drive`), so wrapped headings, gaps
and poses off the reference are handled as for a bag. The curvature is ω / v.
A folder of the parts Apollo's recorder split a drive into is read as one stream, and a
record cut off before its index (written last) gives its complete chunks, with a note.
Every refusal is one :class:`DriveLogError` line naming the file.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
from array import array
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, replace
from itertools import chain
from operator import attrgetter
from typing import Any

import numpy as np

from ...drive import DriveLog
from ...errors import DriveLogError
from ...extras import install_hint
from ...repair import enough_to_tune, split_drive
from ..import_settings import ImportSettings
from ..mcap_container import file_sha256, shown
from ..ros2 import Stitcher, Topic
from ..ros2.importer import _drive
from ..validate import build_drive
from .channels import ROLES, record_files

GEAR_REVERSE = 2  # apollo.canbus.Chassis.GearPosition
# chassis.proto's enums, by value (without protobuf: its absence is refused in one line)
DRIVING_MODES = {
    0: "COMPLETE_MANUAL", 1: "COMPLETE_AUTO_DRIVE", 2: "AUTO_STEER_ONLY", 3: "AUTO_SPEED_ONLY",
    4: "EMERGENCY_MODE",
}  # fmt: skip
GEARS = {
    0: "GEAR_NEUTRAL", 1: "GEAR_DRIVE", 2: "GEAR_REVERSE", 3: "GEAR_PARKING", 4: "GEAR_LOW",
    5: "GEAR_INVALID", 6: "GEAR_NONE",
}  # fmt: skip
STEERED_BY_APOLLO = (1, 2)  # the driving modes in which Apollo's lateral controller steers
ROLE_OPTION = {"pose": "--pose-topic", "reference": "--reference-topic", "steering": None}
STEER_UNIT = "percent"
# The parts of one recording follow each other within a message interval; a folder's records
# further apart (or overlapping) are separate recordings, not one drive to stitch.
PART_GAP_S = 10.0
# Navigation mode: a planned path within RELATIVE_NEAR_M of the map's origin while the car is
# beyond MAP_FAR_M from it is in the car's frame (map coordinates are UTM-sized).
RELATIVE_NEAR_M = 10.0
MAP_FAR_M = 1000.0
_PATH_POINT, _XY = attrgetter("path_point"), attrgetter("x", "y")  # a trajectory point's x, y
# Where no installed distribution says which extra brings it (a copy of the code on its own).
INSTALL_HINT = "pip install cyber_record 'protobuf>=5.29,<6'"


@dataclass(frozen=True)
class _Part:
    """One record file, open; ``unindexed`` says why its index is unreadable (then it is
    read section by section, as a recording cut off before its index was written)."""

    name: str
    where: str
    record: Any
    unindexed: str | None


def _open(source: str, path: str) -> _Part:
    """cyber_record's Record for ``path``, or one clear refusal (package missing, bad file).

    A record whose index cannot be read (the recorder writes it last, so a recording cut
    off has none) is opened for a read section by section, up to the last complete one.
    """
    try:
        from cyber_record.record import Record
    except ImportError:
        hint = install_hint(__name__, "cyber_record") or INSTALL_HINT
        raise DriveLogError(
            f"{source}: an Apollo cyber record; reading it needs the cyber_record package, "
            f"which is not installed: {hint}"
        ) from None
    where = source if path == source else f"{source}: {os.path.basename(path)}"
    try:
        return _Part(path, where, Record(path), None)
    except Exception as exc:
        reason = f"{type(exc).__name__}: {_one_line(exc)}"
    try:
        with _quiet():  # cyber_record logs the fallback on the root logger; the note says it
            record = Record(path, allow_unindexed=True)
    except Exception:
        record = None
    if record is None or not record.get_channel_cache():
        raise DriveLogError(f"{where}: not a readable cyber record ({reason})")
    return _Part(path, where, record, reason)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Python's logging below ERROR off for the while, then as it was."""
    before = logging.root.manager.disable
    logging.disable(logging.WARNING)
    try:
        yield
    finally:
        logging.disable(before)


class _Recording:
    """The record files of one recording, open, in the order of their headers' begin times.

    One file, or the parts Apollo's recorder split a drive into: read as one stream, so
    a drive runs on across the parts' boundaries.
    """

    def __init__(self, source: str, files: Sequence[str]) -> None:
        self.source = source
        self.parts: list[_Part] = []
        try:
            for name in files:
                self.parts.append(_open(source, name))
        except DriveLogError:
            self.close()
            raise
        self.parts.sort(key=lambda part: (part.record.get_start_time(), part.name))
        for before, after in zip(self.parts, self.parts[1:], strict=False):
            end, begin = before.record.get_end_time(), after.record.get_start_time()
            if end and begin and not 0 <= (begin - end) / 1e9 <= PART_GAP_S:
                self.close()
                raise DriveLogError(
                    f"{source}: {os.path.basename(after.name)} begins "
                    f"{(begin - end) / 1e9:.1f} s after {os.path.basename(before.name)} ends: "
                    "the folder's records are not the parts of one recording; load them one "
                    "by one, or as a campaign"
                )

    def close(self) -> None:
        for part in self.parts:
            part.record.close()

    def notes(self) -> list[str]:
        return [
            f"{part.where}: its index is unreadable ({part.unindexed}; cut off while "
            "recording?): read section by section, the complete chunks before the end"
            for part in self.parts
            if part.unindexed is not None
        ]

    def topics(self) -> list[Topic]:
        """The channels of all parts: name, type, message count summed, from their indexes
        (0 from a part without one)."""
        merged: dict[str, Topic] = {}
        for part in self.parts:
            for topic in record_topics(part.record):
                seen = merged.get(topic.name)
                if seen is not None and seen.type != topic.type:
                    raise DriveLogError(
                        f"{self.source}: channel {shown(topic.name)} is {seen.type} in one part "
                        f"and {topic.type} in {os.path.basename(part.name)}"
                    )
                count = topic.count + (seen.count if seen else 0)
                merged[topic.name] = Topic(topic.name, topic.type, count)
        return list(merged.values())

    def messages(self, topics: list[str]) -> Iterator[tuple[str, Any, int]]:
        """The messages on ``topics``, part after part; a damaged part is refused in one line."""
        for part in self.parts:
            record = part.record
            read = (
                record.read_messages
                if part.unindexed is None
                else record.read_messages_section_scan
            )
            try:
                yield from read(topics)
            except Exception as exc:
                raise DriveLogError(
                    f"{part.where}: the record is damaged: {type(exc).__name__}: {_one_line(exc)}"
                ) from None


def _sha256(source: str, files: Sequence[str]) -> str:
    """The file's SHA-256; for a folder, of its parts' names and SHA-256s, as for a bag folder."""
    if len(files) == 1 and files[0] == source:
        return file_sha256(source)
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(f"{os.path.basename(name)}:{file_sha256(name)}\n".encode())
    return digest.hexdigest()


def _one_line(exc: BaseException, chars: int = 80) -> str:
    text = " ".join(str(exc).split()) or "no detail"
    return text[:chars] + ("…" if len(text) > chars else "")


def _files(path: str | os.PathLike[str]) -> list[str]:
    """The record's files; a path that is none is read as one, so its refusal says why."""
    return record_files(path) or [os.fspath(path)]


def record_topics(record: Any) -> list[Topic]:
    """The record's channels: name, message type and message count, from its index."""
    return [
        Topic(cache.name, cache.message_type, int(cache.message_number))
        for cache in record.get_channel_cache()
    ]


def _listing(topics: Sequence[Topic], named: int = 6) -> str:
    more = len(topics) - named
    text = ", ".join(str(t) for t in topics[:named])
    return (text + (f" and {more} more" if more > 0 else "")) or "no channels"


@dataclass(frozen=True)
class Roles:
    """The channel chosen for each role (None: none), why a role has none, and which were
    chosen by their type rather than named by the user."""

    topics: dict[str, Topic | None]
    problems: dict[str, str]
    detected: tuple[str, ...]


def detect_roles(source: str, topics: Sequence[Topic], settings: ImportSettings) -> Roles:
    """Pose, reference and steering (chassis) channels: as named in ``settings``, else by type.

    Of several channels of a role's type, Apollo's own topic is taken; without it, several
    are ambiguous. The pose and the reference are required; the chassis is not.
    """
    named = {
        "pose": settings.pose_topic,
        "reference": settings.reference_topic,
        "steering": settings.steering_topic,
    }
    by_name = {t.name: t for t in topics}
    chosen: dict[str, Topic | None] = {}
    problems: dict[str, str] = {}
    detected = []
    for role, (standard, kind) in ROLES.items():
        option = ROLE_OPTION[role] or f"[import] {role}_topic"
        name = named[role]
        chosen[role] = None
        if name:
            topic = by_name.get(name)
            if topic is None:
                problems[role] = (
                    f"{source}: {option} {shown(name)}: no such channel (it has {_listing(topics)})"
                )
            elif topic.type != kind:
                problems[role] = (
                    f"{source}: {option} {shown(name)}: its type {shown(topic.type)} is not {kind}"
                )
            else:
                chosen[role] = topic
            continue
        candidates = [t for t in topics if t.type == kind]
        standard_ones = [t for t in candidates if t.name == standard]
        if standard_ones:
            candidates = standard_ones
        if len(candidates) > 1:
            problems[role] = (
                f"{source}: {len(candidates)} {role} channels of type {kind}: "
                + ", ".join(str(t) for t in candidates)
                + f"; pick one with {option} T"
            )
        elif candidates:
            chosen[role] = candidates[0]
            detected.append(role)
    for role, what in (("pose", "localization"), ("reference", "planning")):
        if chosen[role] is None and role not in problems:
            standard, kind = ROLES[role]
            problems[role] = (
                f"{source}: no {what}: looked for {kind} (Apollo's {standard}); "
                f"the record has {_listing(topics)}"
            )
    return Roles(chosen, problems, tuple(detected))


# --------------------------------------------------------------------------- decoded columns


class _Poses:
    """Localization as packed columns: log time, stamp, x, y, heading, forward speed, yaw rate.

    The shape :func:`lattune_core.io.ros2._drive` takes (``arrays()``, ``frame``, ``len``).
    Each message's numbers go into one flat row (one ``extend``: an hour's record is
    360 000 messages); the speed along the heading and the stamps in ns are computed
    for all rows at once.
    """

    WIDTH = 7  # x, y, heading, velocity x and y (map), yaw rate, header.timestamp_sec

    def __init__(self) -> None:
        self.log_ns = array("q")
        self.rows = array("d")
        self.frame: str | None = None

    def __len__(self) -> int:
        return len(self.log_ns)

    def add(self, log_ns: int, msg: Any) -> None:
        if self.frame is None:
            self.frame = msg.header.frame_id
        pose = msg.pose
        if pose.HasField("heading"):
            heading = pose.heading
        else:
            q = pose.orientation
            heading = quaternion_to_heading(q.qw, q.qx, q.qy, q.qz)
        w = (pose.angular_velocity_vrf if pose.HasField("angular_velocity_vrf") else
             pose.angular_velocity).z  # fmt: skip
        position, velocity = pose.position, pose.linear_velocity
        self.log_ns.append(log_ns)
        self.rows.extend(
            (position.x, position.y, heading, velocity.x, velocity.y, w, msg.header.timestamp_sec)
        )

    def latest_pose(self) -> tuple[float, float, float] | None:
        """The latest pose's x, y and heading."""
        if not self.log_ns:
            return None
        x, y, heading = self.rows[-self.WIDTH : -self.WIDTH + 3]
        return x, y, heading

    def arrays(self) -> tuple[np.ndarray, ...]:
        """log_ns and stamps (int64 ns), then x, y, heading, v, yaw rate (float64), by log time."""
        log_ns = np.frombuffer(self.log_ns, dtype=np.int64)
        order = np.argsort(log_ns, kind="stable")
        rows = np.frombuffer(self.rows, dtype=np.float64).reshape(-1, self.WIDTH)[order]
        x, y, heading, vx, vy, w, stamp = np.ascontiguousarray(rows.T)  # a column, contiguous
        v = vx * np.cos(heading) + vy * np.sin(heading)
        return (log_ns[order], _stamps_ns(stamp), x, y, heading, v, w)


@dataclass
class _Run:
    """One stretch of poses (the shape ros2's drive assembly takes), with its steering rows."""

    log_ns: np.ndarray
    stamp_ns: np.ndarray
    columns: tuple[np.ndarray, ...]
    frame: str | None
    chassis: dict[str, str]  # the gears and driving modes of its poses, for the metadata

    def __len__(self) -> int:
        return len(self.log_ns)

    def arrays(self) -> tuple[np.ndarray, ...]:
        return (self.log_ns, self.stamp_ns, *self.columns)


@dataclass
class _SteeringRows:
    rows: list[tuple[int, int, float]]


def quaternion_to_heading(qw: float, qx: float, qy: float, qz: float) -> float:
    """Apollo's ``QuaternionToHeading``: the ZXY Euler yaw + π/2, wrapped to [−π, π).

    Apollo's vehicle frame is right-forward-up, so a yaw of 0 points north and a heading
    of 0 east.
    """
    yaw = math.atan2(2.0 * (qw * qz - qx * qy), 2.0 * (qw * qw + qy * qy) - 1.0)
    return (yaw + math.pi / 2 + math.pi) % (2 * math.pi) - math.pi


def _stamps_ns(stamp_s: np.ndarray) -> np.ndarray:
    """header.timestamp_sec in ns (0 where unset; the drive assembly then times by log time)."""
    good = (stamp_s > 0) & np.isfinite(stamp_s)
    return np.where(good, np.round(np.where(good, stamp_s, 0.0) * 1e9), 0.0).astype(np.int64)


class _Chassis:
    """Chassis reports: log time, stamp, speed_mps, steering_percentage, gear, driving mode.

    One flat row a message, as for the poses (the enums' small integers are exact in it).
    """

    WIDTH = 5  # header.timestamp_sec, speed_mps, steering_percentage, gear, driving mode

    def __init__(self) -> None:
        self.log_ns = array("q")
        self.rows = array("d")

    def __len__(self) -> int:
        return len(self.log_ns)

    def add(self, log_ns: int, msg: Any) -> None:
        self.log_ns.append(log_ns)
        self.rows.extend(
            (
                msg.header.timestamp_sec,
                msg.speed_mps,
                msg.steering_percentage,
                msg.gear_location,
                msg.driving_mode,
            )
        )

    def arrays(self) -> tuple[np.ndarray, ...]:
        """log_ns, stamps, speed, steering %, gear, mode, by log time."""
        log_ns = np.frombuffer(self.log_ns, dtype=np.int64)
        order = np.argsort(log_ns, kind="stable")
        rows = np.frombuffer(self.rows, dtype=np.float64).reshape(-1, self.WIDTH)[order]
        stamp, speed, percent, gear, mode = np.ascontiguousarray(rows.T)
        return (
            log_ns[order],
            _stamps_ns(stamp),
            speed,
            percent,
            gear.astype(np.int64),
            mode.astype(np.int64),
        )


class _Planning:
    """ADCTrajectory snapshots stitched into one path as they arrive (ros2's Stitcher).

    In Apollo's navigation mode the planning's points are in the car's frame (x forward,
    y left, the car at the origin) rather than the map's. The first snapshot tells: its
    path passes the origin while the car is far from it. Then every snapshot is put on
    the map at the car's latest pose, as the controller's position update does.
    """

    def __init__(self, poses: _Poses) -> None:
        self.poses = poses
        self.stitcher = Stitcher()
        self.reverse = 0
        self.relative: bool | None = None  # decided on the first snapshot after a pose

    def add(self, log_ns: int, msg: Any) -> None:
        if msg.gear == GEAR_REVERSE:
            self.reverse += 1  # a plan backwards would fold the path back on itself
            return
        items = msg.trajectory_point
        n = len(items)
        points = np.fromiter(
            chain.from_iterable(map(_XY, map(_PATH_POINT, items))), np.float64, 2 * n
        ).reshape(n, 2)
        pose = self.poses.latest_pose()
        if pose is not None and n:
            x, y, heading = pose
            if self.relative is None:
                near = float(np.hypot(points[:, 0], points[:, 1]).min())
                self.relative = near < RELATIVE_NEAR_M and math.hypot(x, y) > MAP_FAR_M
            if self.relative:
                c, s = math.cos(heading), math.sin(heading)
                points = points @ np.array([[c, s], [-s, c]]) + (x, y)
        self.stitcher.add(points, None if pose is None else pose[:2])


# --------------------------------------------------------------------------- the import


def inspect_record(path: str | os.PathLike[str], settings: ImportSettings | None = None) -> Any:
    """What an Apollo record holds (channels, types, counts) and the roles detected: a LogInfo."""
    from ..load import LogInfo, TopicInfo

    source = str(path)
    recording = _Recording(source, _files(path))
    try:
        topics = recording.topics()
    finally:
        recording.close()
    roles = detect_roles(source, topics, settings or ImportSettings())
    return LogInfo(
        source,
        "apollo",
        tuple(TopicInfo(t.name, t.type, "protobuf", t.count) for t in topics),
        {role: topic.name if topic else None for role, topic in roles.topics.items()},
        tuple(roles.problems.values()),
        "summary",
    )


def import_record(
    path: str | os.PathLike[str],
    settings: ImportSettings | None = None,
    *,
    progress: Callable[[float], None] | None = None,
) -> list[DriveLog]:
    """The record's drive as segments: the stretches Apollo steered forward, each split at gaps
    and standstills as any log is."""
    return [
        piece for drive in import_drives(path, settings, progress=progress)
        for piece in split_drive(drive)[0]
    ]  # fmt: skip


def import_drives(
    path: str | os.PathLike[str],
    settings: ImportSettings | None = None,
    *,
    progress: Callable[[float], None] | None = None,
) -> list[DriveLog]:
    """The record's stretches driven forward by Apollo, each a validated DriveLog, not yet split."""
    settings = settings or ImportSettings()
    source = str(path)
    if settings.curvature == "steering":
        raise DriveLogError(
            f"{source}: curvature from steering needs a steering angle; Apollo's chassis reports "
            "steering_percentage: import with curvature = yaw_rate"
        )
    files = _files(path)
    sha256 = _sha256(source, files)
    recording = _Recording(source, files)
    try:
        topics = recording.topics()
        roles = detect_roles(source, topics, settings)
        for role in ("pose", "reference", "steering"):
            if role in roles.problems:
                raise DriveLogError(roles.problems[role])
        poses, chassis = _Poses(), _Chassis()
        planning = _Planning(poses)
        sinks: dict[str, Callable[[int, Any], None]] = {}
        for role, sink in (("pose", poses), ("reference", planning), ("steering", chassis)):
            topic = roles.topics[role]
            if topic is not None:
                sinks[topic.name] = sink.add
        total = max(1, sum(t.count for t in topics if t.name in sinks))
        for k, (topic, msg, t) in enumerate(recording.messages(list(sinks))):
            if msg is None:
                raise DriveLogError(f"{source}: channel {shown(topic)} has no message descriptor")
            sinks[topic](int(t), msg)
            if progress is not None and k % 1000 == 0:
                progress(min(0.8, 0.8 * k / total))  # a part without an index counts 0
    finally:
        recording.close()
    if progress is not None:
        progress(0.8)
    notes = recording.notes()
    notes += [
        f"{source}: {role}: {roles.topics[role]}, detected by its type" for role in roles.detected
    ]
    if len(poses) < 2:
        raise DriveLogError(
            f"{source}: localization has {len(poses)} message(s); a drive needs at least 2"
        )
    reference = planning.stitcher.path()
    if planning.reverse:
        notes.append(
            f"{source}: reference: {planning.reverse} snapshot(s) in reverse gear left out"
        )
    if len(reference) < 2 and planning.reverse and not planning.stitcher.snapshots:
        raise DriveLogError(
            f"{source}: the record is in reverse gear only: its {planning.reverse} planning "
            "snapshot(s) all plan in reverse (the controller is ported for forward gear): "
            "nothing Apollo's lateral controller drove forward to tune on"
        )
    if len(reference) < 2:
        raise DriveLogError(
            f"{source}: planning gives {len(reference)} forward path point(s) "
            f"({planning.stitcher.snapshots} snapshot(s), {planning.reverse} in reverse); "
            "a reference needs at least 2"
        )
    if planning.relative:
        notes.append(
            f"{source}: reference: the planning's points are in the car's frame (Apollo's "
            "navigation mode): each snapshot put on the map at the car's pose as it arrived"
        )
    if planning.stitcher.snapshots > 1:
        notes.append(
            f"{source}: reference: {planning.stitcher.snapshots} snapshots stitched into one path"
        )
    runs, steering, cut_notes = _stretches(source, poses, chassis, notes)
    metadata = {
        "imported_from": source,
        "imported_sha256": sha256,
        "importer": "lattune_core.io.apollo.record",
        "import_pose_topic": str(roles.topics["pose"]),
        "import_reference": str(roles.topics["reference"]),
        "import_rate_hz": repr(float(settings.rate_hz)),
        "import_settings": json.dumps(asdict(settings), sort_keys=True),
    }
    if roles.topics["steering"] is not None:
        metadata["import_steering_topic"] = str(roles.topics["steering"])
        metadata["steer_unit"] = STEER_UNIT
    drives = []
    failures = []
    for k, run in enumerate(runs):
        try:
            assembled = _drive(
                source,
                settings,
                run,
                steering,
                reference,
                "the planning's",
                [*notes, *cut_notes],
                planning.stitcher.spacing(),
            )
        except DriveLogError as bad:
            if len(runs) == 1:
                raise
            failures.append(str(bad))
            continue
        if not enough_to_tune(
            (assembled["log_ns"] - assembled["log_ns"][0]) / 1e9
        ):  # a sliver between cuts
            failures.append(f"{source}: stretch {k + 1} of {len(runs)} is too short to tune on")
            continue
        drives.append(
            build_drive(
                source,
                assembled["log_ns"],
                assembled["columns"],
                [assembled["reference"]],
                np.zeros(len(assembled["log_ns"]), dtype=np.int64),
                {
                    **metadata,
                    **run.chassis,
                    "import_time": assembled["time_base"],
                    "import_farthest_m": repr(assembled["farthest"]),
                },
                tuple(assembled["notes"]),
                sha256=sha256,
                steer=assembled["steer"],
            )
        )
    if not drives:
        raise DriveLogError(
            failures[0]
            if len(failures) == 1
            else f"{source}: no stretch of the record can be tuned on: {'; '.join(failures[:3])}"
        )
    if failures:
        drives = [
            replace(d, notes=(*d.notes, *(f"left out: {f}" for f in failures))) for d in drives
        ]
    if progress is not None:
        progress(1.0)
    return drives


def _stretches(
    source: str, poses: _Poses, chassis: _Chassis, notes: list[str]
) -> tuple[list[_Run], _SteeringRows | None, list[str]]:
    """The runs of poses Apollo steered forward, the steering rows, and the notes of the cuts.

    Each pose takes the gear and driving mode of the latest chassis report at or before it
    (the first report's before that); the speed is ``speed_mps`` interpolated at the pose.
    Without a chassis channel every pose is kept, its speed from the localization.
    """
    log_ns, stamp_ns, x, y, heading, v, w = poses.arrays()
    t0 = log_ns[0]
    keep = np.ones(len(log_ns), dtype=bool)
    cut_notes: list[str] = []
    steering = None
    pose_gear = pose_mode = None
    if len(chassis) == 0:
        notes.append(
            f"{source}: no chassis reports: speed from the localization's velocity; gear and "
            "driving mode unknown (taken as forward, driven by Apollo); no steering channel"
        )
    else:
        c_ns, c_stamp, speed, percent, gear, mode = chassis.arrays()
        at = np.clip(np.searchsorted(c_ns, log_ns, side="right") - 1, 0, len(c_ns) - 1)
        pose_gear, pose_mode = gear[at], mode[at]
        reverse = pose_gear == GEAR_REVERSE
        by_hand = ~np.isin(pose_mode, STEERED_BY_APOLLO) & ~reverse
        for mask, what in (
            (reverse, "in reverse gear (the controller is ported for forward gear)"),
            (
                by_hand,
                "not steered by Apollo (driving_mode "
                + _names(DRIVING_MODES, pose_mode[by_hand])
                + ")",
            ),
        ):
            if mask.any():
                first, last = (log_ns[np.flatnonzero(mask)[[0, -1]]] - t0) / 1e9
                cut_notes.append(
                    f"{source}: {np.count_nonzero(mask)} of {len(mask)} poses {what}, t = "
                    f"{first:.3f}…{last:.3f} s, in {_runs(mask)} stretch(es): cut out"
                )
        keep = ~(reverse | by_hand)
        if not keep.any():
            only = "reverse gear" if reverse.all() else "reverse gear or not steered by Apollo"
            if not reverse.any():
                only = (
                    "stretches not steered by Apollo (driving_mode "
                    + _names(DRIVING_MODES, pose_mode)
                    + ")"
                )
            raise DriveLogError(
                f"{source}: the record is in {only} only: nothing Apollo's lateral controller "
                "drove forward to tune on"
            )
        good = np.isfinite(speed)
        if good.any():
            v = np.interp(
                (log_ns - t0).astype(np.float64), (c_ns[good] - t0).astype(np.float64), speed[good]
            )
        else:
            notes.append(f"{source}: chassis speed_mps unset: speed from the localization")
        fine = np.isfinite(percent)
        if fine.any():
            steering = _SteeringRows(
                list(
                    zip(
                        c_ns[fine].tolist(),
                        c_stamp[fine].tolist(),
                        percent[fine].tolist(),
                        strict=True,
                    )
                )
            )
    columns = (x, y, heading, v, w)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.view(np.int8), [0]])))
    runs = [
        _Run(
            log_ns[a:b],
            stamp_ns[a:b],
            tuple(c[a:b] for c in columns),
            poses.frame,
            {}
            if pose_gear is None or pose_mode is None
            else {
                "chassis_gear": _names(GEARS, pose_gear[a:b]),
                "chassis_driving_mode": _names(DRIVING_MODES, pose_mode[a:b]),
            },
        )
        for a, b in zip(edges[::2], edges[1::2], strict=True)
        if b - a >= 2
    ]
    if not runs:
        raise DriveLogError(
            f"{source}: no two poses in a row are driven forward by Apollo: nothing to tune on"
        )
    return runs, steering, cut_notes


def _runs(mask: np.ndarray) -> int:
    return int(np.count_nonzero(np.diff(np.concatenate([[0], mask.view(np.int8)])) == 1))


def _names(names: dict[int, str], values: np.ndarray) -> str:
    """The enum values' names (the number where it has none), each once, by value."""
    return ", ".join(names.get(int(v), str(int(v))) for v in np.unique(values))

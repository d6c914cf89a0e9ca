"""Write an Apollo cyber ``.record``: the three channels the import reads, from arrays.

For tests and the sample drive: a record written here is read back by
:mod:`.record` as a record from a car is, so the import is checked on real files.
The messages are Apollo's own (the modules generated from Apollo's ``.proto``
files); the file is cyber_record's writer's, deterministic byte for byte given
the messages and their log times (no wall clock enters it).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator, Sequence

import numpy as np
from google.protobuf.message import Message

from .channels import CHASSIS_TOPIC, LOCALIZATION_TOPIC, PLANNING_TOPIC
from .proto.modules.common_msgs.chassis_msgs import chassis_pb2
from .proto.modules.common_msgs.localization_msgs import localization_pb2
from .proto.modules.common_msgs.planning_msgs import planning_pb2

Stamped = tuple[int, Message]  # (log time in ns, message)
START_NS = 1_700_000_000_000_000_000  # a log time of the size of a real one


def _header(message: Message, stamp_s: float, module: str, sequence: int) -> None:
    message.header.timestamp_sec = stamp_s  # type: ignore[attr-defined]
    message.header.module_name = module  # type: ignore[attr-defined]
    message.header.sequence_num = sequence  # type: ignore[attr-defined]


def localization_message(
    stamp_s: float,
    x: float,
    y: float,
    heading: float,
    speed: float,
    yaw_rate: float,
    *,
    sequence: int = 0,
    with_heading: bool = True,
) -> localization_pb2.LocalizationEstimate:
    """A LocalizationEstimate at map (x, y) with ``heading`` (rad, from east, left positive).

    The orientation quaternion is Apollo's: a rotation by heading − π/2 about z (the
    vehicle frame is right-forward-up), so ``QuaternionToHeading`` gives back the
    heading; ``with_heading=False`` leaves ``pose.heading`` unset, as some localizations
    do. The yaw rate goes into both ``angular_velocity`` (map) and
    ``angular_velocity_vrf`` (vehicle), equal on flat ground.
    """
    msg = localization_pb2.LocalizationEstimate()
    _header(msg, stamp_s, "localization", sequence)
    msg.measurement_time = stamp_s
    pose = msg.pose
    pose.position.x, pose.position.y, pose.position.z = x, y, 0.0
    half = (heading - math.pi / 2) / 2
    pose.orientation.qw, pose.orientation.qz = math.cos(half), math.sin(half)
    pose.orientation.qx = pose.orientation.qy = 0.0
    if with_heading:
        pose.heading = heading
    pose.linear_velocity.x = speed * math.cos(heading)
    pose.linear_velocity.y = speed * math.sin(heading)
    pose.linear_velocity.z = 0.0
    pose.angular_velocity.z = yaw_rate
    pose.angular_velocity_vrf.z = yaw_rate
    return msg


def chassis_message(
    stamp_s: float,
    speed: float,
    steering_percentage: float,
    *,
    gear: int = chassis_pb2.Chassis.GEAR_DRIVE,
    driving_mode: int = chassis_pb2.Chassis.COMPLETE_AUTO_DRIVE,
    sequence: int = 0,
) -> chassis_pb2.Chassis:
    """A Chassis report: ``speed_mps`` (≥ 0, as Apollo's canbus reports it in any gear),
    ``steering_percentage`` (% of the steering wheel's full single-direction travel,
    left positive), gear and driving mode."""
    msg = chassis_pb2.Chassis()
    _header(msg, stamp_s, "canbus", sequence)
    msg.engine_started = True
    msg.speed_mps = speed
    msg.steering_percentage = steering_percentage
    msg.gear_location = gear  # type: ignore[assignment]
    msg.driving_mode = driving_mode  # type: ignore[assignment]
    return msg


def planning_message(
    stamp_s: float,
    x: Sequence[float],
    y: Sequence[float],
    theta: Sequence[float],
    kappa: Sequence[float],
    s: Sequence[float],
    v: Sequence[float],
    relative_time: Sequence[float],
    *,
    sequence: int = 0,
    gear: int = chassis_pb2.Chassis.GEAR_DRIVE,
) -> planning_pb2.ADCTrajectory:
    """An ADCTrajectory snapshot: its ``trajectory_point`` path points (x, y, θ, κ, s), speed
    and relative time (s from the header's stamp)."""
    msg = planning_pb2.ADCTrajectory()
    _header(msg, stamp_s, "planning", sequence)
    msg.gear = gear  # type: ignore[assignment]
    msg.total_path_length = float(s[-1] - s[0]) if len(s) else 0.0
    msg.total_path_time = float(relative_time[-1]) if len(relative_time) else 0.0
    for k in range(len(x)):
        point = msg.trajectory_point.add()
        point.path_point.x, point.path_point.y = float(x[k]), float(y[k])
        point.path_point.theta, point.path_point.kappa = float(theta[k]), float(kappa[k])
        point.path_point.s = float(s[k])
        point.v, point.relative_time = float(v[k]), float(relative_time[k])
    return msg


def write_record(
    path: str | os.PathLike[str],
    *,
    localization: Iterable[Stamped] = (),
    chassis: Iterable[Stamped] = (),
    planning: Iterable[Stamped] = (),
    extra: Iterable[tuple[str, int, Message]] = (),
) -> None:
    """A cyber record at ``path`` with the messages on Apollo's channels, in log-time order.

    Each of ``localization``, ``chassis``, ``planning`` is (log time ns, message) pairs for
    ``/apollo/localization/pose``, ``/apollo/canbus/chassis`` and ``/apollo/planning``;
    ``extra`` is (topic, log time ns, message) for any other channel. Messages at equal
    log times keep that order (localization, chassis, planning, extra).
    """
    rows: list[tuple[int, int, str, Message]] = []
    for rank, (topic, stamped) in enumerate(
        ((LOCALIZATION_TOPIC, localization), (CHASSIS_TOPIC, chassis), (PLANNING_TOPIC, planning))
    ):
        rows += [(int(t), rank, topic, msg) for t, msg in stamped]
    rows += [(int(t), 3, topic, msg) for topic, t, msg in extra]
    rows.sort(key=lambda row: (row[0], row[1]))
    _write(path, ((topic, t, msg) for t, _, topic, msg in rows))


def _write(path: str | os.PathLike[str], rows: Iterable[tuple[str, int, Message]]) -> None:
    """(topic, log time ns, message) rows, already in log-time order, into a record at ``path``."""
    from cyber_record.record import Record

    with Record(os.fspath(path), mode="w") as record:
        for topic, t, msg in rows:
            record.write(topic, msg, t)


def write_drive_record(
    path: str | os.PathLike[str],
    t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    yaw_rate: np.ndarray,
    steering_percentage: np.ndarray,
    road: np.ndarray,
    *,
    start_ns: int = START_NS,
    gear: np.ndarray | None = None,
    driving_mode: np.ndarray | None = None,
    planning_period_s: float = 0.1,
    behind_m: float = 10.0,
    ahead_m: float = 100.0,
    navigation_mode: bool = False,
) -> None:
    """A record of a drive as Apollo's modules publish it, written as it is made.

    At each sample time ``t`` (s from ``start_ns``, the localization's and the chassis'
    rate): a LocalizationEstimate of the pose (x, y, heading wrapped to [−π, π), speed,
    yaw rate) and a Chassis report (speed, ``steering_percentage``, ``gear`` and
    ``driving_mode`` per sample, else drive and COMPLETE_AUTO_DRIVE). Every
    ``planning_period_s``: an ADCTrajectory snapshot of the ``road`` (n×2 map points,
    dense) from ``behind_m`` behind the point nearest the car to ``ahead_m`` ahead,
    with θ, κ and s from the points. ``navigation_mode`` writes each snapshot in the
    car's frame at that sample (x forward, y left, θ from the car's heading), as Apollo's
    relative map plans. Messages stream into the file: an hour's record is never held in
    memory whole.
    """
    road = np.asarray(road, dtype=np.float64)
    step = np.hypot(*np.diff(road, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(step)])
    theta = np.unwrap(np.arctan2(*np.gradient(road, axis=0).T[::-1]))
    kappa = np.gradient(theta, arc)
    wrapped = (np.asarray(heading) + math.pi) % (2 * math.pi) - math.pi
    drive_gear = chassis_pb2.Chassis.GEAR_DRIVE
    auto = chassis_pb2.Chassis.COMPLETE_AUTO_DRIVE
    every = max(1, round(planning_period_s / float(np.median(np.diff(t)))))

    def rows() -> Iterator[tuple[str, int, Message]]:
        near = 0
        for k in range(len(t)):
            log_ns = start_ns + round(float(t[k]) * 1e9)
            stamp = start_ns / 1e9 + float(t[k])
            yield (
                LOCALIZATION_TOPIC,
                log_ns,
                localization_message(
                    stamp, x[k], y[k], wrapped[k], speed[k], yaw_rate[k], sequence=k
                ),
            )
            yield (
                CHASSIS_TOPIC,
                log_ns,
                chassis_message(
                    stamp,
                    speed[k],
                    steering_percentage[k],
                    gear=drive_gear if gear is None else int(gear[k]),
                    driving_mode=auto if driving_mode is None else int(driving_mode[k]),
                    sequence=k,
                ),
            )
            if k % every:
                continue
            near = _nearest(road, near, x[k], y[k])
            span = (arc >= arc[near] - behind_m) & (arc <= arc[near] + ahead_m)
            s = arc[span] - arc[near]
            v = max(float(speed[k]), 0.1)
            points, angles = road[span], theta[span]
            if navigation_mode:
                cos_h, sin_h = math.cos(wrapped[k]), math.sin(wrapped[k])
                points = (points - (x[k], y[k])) @ np.array([[cos_h, -sin_h], [sin_h, cos_h]])
                angles = angles - wrapped[k]
            yield (
                PLANNING_TOPIC,
                log_ns,
                planning_message(
                    stamp,
                    points[:, 0],
                    points[:, 1],
                    angles,
                    kappa[span],
                    s,
                    np.full(len(s), v),
                    s / v,
                    sequence=k // every,
                    gear=drive_gear if gear is None else int(gear[k]),
                ),
            )

    _write(path, rows())


def _nearest(road: np.ndarray, start: int, x: float, y: float, window: int = 400) -> int:
    """The road point nearest (x, y), searched ``window`` points about the last one found."""
    lo, hi = max(0, start - window), min(len(road), start + window)
    if start == 0:
        lo, hi = 0, len(road)  # the first search: anywhere
    offset = road[lo:hi] - (x, y)
    return lo + int(np.argmin(np.einsum("ij,ij->i", offset, offset)))

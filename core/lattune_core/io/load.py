"""One ``load`` for every kind of log: the file is sniffed and the right reader chosen.

A file whose MCAP header names the ``ros2`` profile is a ROS 2 bag, imported by
projecting its poses onto its reference path (:mod:`.ros2`); anything else is
read as the lattune layout (:mod:`.lattune_layout`), whose refusals say what a
file lacks. Both give the drive's segments, split at gaps and standstills by the
same rules (:func:`lattune_core.repair.split_drive`). An Apollo cyber record (or a
folder of its parts) is imported by :mod:`.apollo.record` the same way.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

from .import_settings import ImportSettings

if TYPE_CHECKING:
    from ..drive import DriveLog
    from .mcap_container import LoadLimits

# The readers are imported where they are used: the MCAP container (mcap, zstandard, lz4) on
# the first file, the ROS 2 importer (rosbags, SciPy) on the first bag.

ROS2_PROFILE = "ros2"


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a log: its name, message type (schema name), encoding and message count."""

    topic: str
    type: str
    encoding: str
    count: int


@dataclass(frozen=True)
class LogInfo:
    """What a log holds, before anything is imported from it.

    ``kind`` is ``"lattune"``, ``"ros2"`` or ``"apollo"``; ``roles`` maps each import role
    (``pose``, ``reference``, ``steering``) to the topic detected for it, or None;
    ``problems`` says, one line each, why a role could not be detected.
    ``counted`` says where the topics and counts come from: the file's
    ``"summary"`` section (written by the recorder as it closed the file), or a
    ``"read"`` of the whole data section when there is no usable summary.
    """

    path: str
    kind: Literal["lattune", "ros2", "apollo"]
    topics: tuple[TopicInfo, ...]
    roles: Mapping[str, str | None] = field(default_factory=dict)
    problems: tuple[str, ...] = ()
    counted: Literal["summary", "read"] = "read"


_LOG_NAME = re.compile(r".+\.(mcap|record(\.\d+)?)", re.IGNORECASE)


def is_log_name(name: str) -> bool:
    """Whether a file named ``name`` is a drive log by its name: MCAP (lattune's layout or
    a ROS 2 bag) or an Apollo cyber record (``….record``, or a part of a split recording,
    ``….record.00000``). For listing folders; :func:`load` reads the file to tell."""
    return _LOG_NAME.fullmatch(name) is not None


def sniff(path: str | os.PathLike[str]) -> Literal["lattune", "ros2"]:
    """``"ros2"`` for an MCAP file with the ``ros2`` profile, else ``"lattune"``.

    Only the magic and the header record are read; a file that is not MCAP at all
    is left to the lattune reader, whose refusal says so. A rosbag2 folder
    (``metadata.yaml`` and its parts) is a ROS 2 bag.
    """
    from .mcap_container import bag_folder_files, header_profile

    if bag_folder_files(path) is not None:
        return "ros2"
    return "ros2" if header_profile(path) == ROS2_PROFILE else "lattune"


def load(
    path: str | os.PathLike[str],
    *,
    settings: ImportSettings | None = None,
    use_intact: bool = False,
    progress: Callable[[float], None] | None = None,
) -> list[DriveLog]:
    """The drive's segments, from a lattune-layout log, a ROS 2 bag or an Apollo record.

    ``settings`` say how a bag is imported, and how big an MCAP file's records may be
    (its ``max_record_mb`` and ``max_decompressed_mb``, for any MCAP log);
    ``progress`` is told the fraction done, from 0 to 1, while a bag is imported.
    Any refusal is one :class:`DriveLogError` line naming the file.
    """
    from .apollo.channels import record_files

    if record_files(path) is not None:
        from .apollo.record import import_record

        return import_record(path, settings, progress=progress)
    from .mcap_container import LoadLimits

    settings = settings or ImportSettings()
    limits = LoadLimits(
        max_record_bytes=settings.max_record_mb * 2**20,
        max_decompressed_bytes=settings.max_decompressed_mb * 2**20,
    )
    if sniff(path) == "ros2":
        from .ros2 import import_bag

        return import_bag(path, settings, use_intact=use_intact, limits=limits, progress=progress)
    from .lattune_layout import load_drive_segments

    return load_drive_segments(path, use_intact=use_intact, limits=limits)


def inspect(
    path: str | os.PathLike[str],
    settings: ImportSettings | None = None,
    *,
    limits: LoadLimits | None = None,
) -> LogInfo:
    """The topics of a log (name, type, message count) and, for a bag, the roles detected.

    ``settings`` name topics the user chose; the others are detected by type.
    A finished recording's summary section lists its channels, schemas and
    message counts, so only that is read (a long bag opens at once); a file
    without one (cut off, or written without it) is read whole. The import
    checks the data section either way.
    """
    from .apollo.channels import record_files
    from .mcap_container import bag_folder_files, scan_log, summary_hint

    if record_files(path) is not None:
        from .apollo.record import inspect_record

        return inspect_record(path, settings)
    hint = summary_hint(path, limits) if bag_folder_files(path) is None else None
    counted: Literal["summary", "read"]
    if hint is not None:
        channels, schemas, counts, counted = (
            hint.channels, hint.schemas, hint.topic_counts(), "summary"
        )  # fmt: skip
    else:
        scan = scan_log(path, {}, limits)
        channels, schemas, counts, counted = (
            scan.channels, scan.schemas, scan.topic_counts(), "read"
        )  # fmt: skip
    kind = sniff(path)
    topics: dict[str, TopicInfo] = {}
    for channel in channels.values():
        schema = schemas.get(channel.schema_id)
        topics.setdefault(
            channel.topic,
            TopicInfo(
                channel.topic,
                schema.name if schema else "",
                channel.message_encoding,
                counts.get(channel.topic, 0),
            ),
        )
    if kind != "ros2":
        return LogInfo(str(path), kind, tuple(topics.values()), counted=counted)
    from .ros2 import Topic, detect_roles

    roles = detect_roles(
        str(path),
        [Topic(t.topic, t.type, t.count) for t in topics.values()],
        settings or ImportSettings(),
    )
    return LogInfo(
        str(path),
        kind,
        tuple(topics.values()),
        {role: topic.name if topic else None for role, topic in roles.topics.items()},
        tuple(roles.problems.values()),
        counted,
    )

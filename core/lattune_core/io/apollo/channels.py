"""Apollo's channels that make a drive, and how a cyber record (or a folder of them) is told
from other logs.

A module of its own, light (no cyber_record, no protobuf), so the loader can sniff a
file and the writer and the import agree on the names.
"""

from __future__ import annotations

import os

LOCALIZATION_TOPIC = "/apollo/localization/pose"
PLANNING_TOPIC = "/apollo/planning"
CHASSIS_TOPIC = "/apollo/canbus/chassis"
LOCALIZATION_TYPE = "apollo.localization.LocalizationEstimate"
PLANNING_TYPE = "apollo.planning.ADCTrajectory"
CHASSIS_TYPE = "apollo.canbus.Chassis"
# role -> (Apollo's own topic for it, the message type it carries)
ROLES: dict[str, tuple[str, str]] = {
    "pose": (LOCALIZATION_TOPIC, LOCALIZATION_TYPE),
    "reference": (PLANNING_TOPIC, PLANNING_TYPE),
    "steering": (CHASSIS_TOPIC, CHASSIS_TYPE),
}

# A cyber record opens with a 16-byte section head (type, 4 bytes of padding, size; little
# endian) of type SECTION_HEADER (0), then the Header message in a 2048-byte block.
_SECTION_HEADER = 0
_HEADER_BLOCK = 2048
# Header's fields 1..16 (record.proto): varints (wire type 0), tags (field << 3)
_HEADER_TAGS = frozenset(field << 3 for field in range(1, 17))


def is_cyber_record(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a file that starts as a cyber record does.

    The first section must be the header (type 0) with a size that fits its 2048-byte
    block, and the Header message must start with one of its fields' tags (major_version,
    field 1, a varint: 0x08; or a later field). Read: 17 bytes.
    """
    try:
        with open(path, "rb") as stream:
            head = stream.read(17)
    except OSError:
        return False
    if len(head) < 17:
        return False
    kind = int.from_bytes(head[0:4], "little")
    size = int.from_bytes(head[8:16], "little")
    return kind == _SECTION_HEADER and 0 < size <= _HEADER_BLOCK and head[16] in _HEADER_TAGS


def record_files(path: str | os.PathLike[str]) -> list[str] | None:
    """The cyber record files ``path`` stands for, or None if it is no record.

    A file that starts as a record is one; a folder is the parts of one recording when it
    holds cyber records (Apollo's recorder splits a drive into ``….record.00000``,
    ``….record.00001``, …): its files that start as records, by name (the import orders
    them by their headers' begin times). A rosbag2 folder (``metadata.yaml``) is none.
    """
    name = os.fspath(path)
    if os.path.isfile(name):
        return [name] if is_cyber_record(name) else None
    if not os.path.isdir(name) or os.path.isfile(os.path.join(name, "metadata.yaml")):
        return None
    try:
        entries = sorted(os.listdir(name))
    except OSError:
        return None
    parts = [os.path.join(name, entry) for entry in entries]
    parts = [part for part in parts if os.path.isfile(part) and is_cyber_record(part)]
    return parts or None

"""Which topic of a bag is the pose, the reference, the steering: by name, else by type.

A role the user names must exist and have one of the role's types; a role not
named is the topic of its best-ranked type (:data:`.import_settings.ROLE_TYPES`),
refused when two topics share that rank. Every problem is one line naming the
option that settles it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from mcap.records import Channel, Schema

from ...errors import DriveLogError
from ..import_settings import ROLE_TYPES, ImportSettings
from ..mcap_container import Scan, SummaryHint, shown

ROLE_OPTION = {"pose": "--pose-topic", "reference": "--reference-topic", "steering": None}
_TOPICS_NAMED = 6
_TYPE_CHARS = 80  # ROS type names run longer than topics: autoware_auto_vehicle_msgs/…


def _type(name: str) -> str:
    """A message type's name from the file, made safe for a message (types run long)."""
    return shown(name, _TYPE_CHARS)


@dataclass(frozen=True)
class Topic:
    name: str
    type: str
    count: int

    def __str__(self) -> str:
        plural = "" if self.count == 1 else "s"
        return f"{shown(self.name)} ({_type(self.type)}, {self.count} message{plural})"


def bag_topics(scan: Scan) -> list[Topic]:
    """Every topic of the bag with its type (schema name) and message count."""
    return _topics(scan.channels, scan.schemas, scan.topic_counts())


def _topics(
    channels: dict[int, Channel], schemas: dict[int, Schema], counts: dict[str, int]
) -> list[Topic]:
    seen: dict[str, Topic] = {}
    for channel in channels.values():
        if channel.topic not in seen:
            schema = schemas.get(channel.schema_id)
            seen[channel.topic] = Topic(channel.topic, schema.name if schema else "", 0)
    return [Topic(t.name, t.type, counts.get(t.name, 0)) for t in seen.values()]


def _hint_topics(hint: SummaryHint) -> list[Topic]:
    return _topics(hint.channels, hint.schemas, hint.topic_counts())


def _listing(topics: Sequence[Topic]) -> str:
    more = len(topics) - _TOPICS_NAMED
    text = ", ".join(str(t) for t in topics[:_TOPICS_NAMED])
    return (text + (f" and {more} more" if more > 0 else "")) or "no topics"


def _types_text(role: str) -> str:
    names = list(ROLE_TYPES[role])
    return ", ".join(names[:-1]) + " or " + names[-1]


@dataclass(frozen=True)
class Roles:
    """The topic chosen for each role (None: none found), and why a role has none."""

    topics: dict[str, Topic | None]
    problems: dict[str, str]
    detected: tuple[str, ...]  # the roles found by type rather than named by the user


def detect_roles(source: str, topics: Sequence[Topic], settings: ImportSettings) -> Roles:
    """The topics for pose, reference and steering: as named in ``settings``, else by type."""
    chosen: dict[str, Topic | None] = {}
    problems: dict[str, str] = {}
    detected = []
    by_name = {t.name: t for t in topics}
    named = {
        "pose": settings.pose_topic,
        "reference": settings.reference_topic,
        "steering": settings.steering_topic,
    }
    for role, types in ROLE_TYPES.items():
        name = named[role]
        option = ROLE_OPTION[role] or f"[import] {role}_topic"
        if role == "reference" and settings.reference_csv and not name:
            chosen[role] = None
            continue
        if name:
            topic = by_name.get(name)
            if topic is None:
                problems[role] = (
                    f"{source}: {option} {shown(name)}: no such topic (it has {_listing(topics)})"
                )
            elif topic.type not in types:
                problems[role] = (
                    f"{source}: {option} {shown(name)}: its type {_type(topic.type)} is no "
                    f"{role} type ({_types_text(role)})"
                )
            chosen[role] = topic if role not in problems else None
            continue
        candidates = [t for t in topics if t.type in types]
        chosen[role] = None
        if not candidates:
            continue
        best = min(types[t.type] for t in candidates)
        top = [t for t in candidates if types[t.type] == best]
        if len(top) > 1:
            problems[role] = (
                f"{source}: {len(top)} {role} topics of equal rank: "
                + ", ".join(str(t) for t in top)
                + f"; pick one with {option} T"
            )
            continue
        chosen[role] = top[0]
        detected.append(role)
    if chosen.get("pose") is None and "pose" not in problems:
        problems["pose"] = (
            f"{source}: no pose topic: looked for {_types_text('pose')} (it has {_listing(topics)})"
        )
    if chosen.get("reference") is None and not settings.reference_csv:
        problems.setdefault(
            "reference",
            f"{source}: no reference path: looked for {_types_text('reference')}; give the "
            "reference as a CSV of map points with --reference FILE.csv",
        )
    return Roles(chosen, problems, tuple(detected))


def _check_roles(source: str, roles: Roles, settings: ImportSettings) -> None:
    """Refuse a bag whose roles have a problem, or that cannot give the curvature asked for."""
    for role in ("pose", "reference", "steering"):
        if role in roles.problems:
            raise DriveLogError(roles.problems[role])
    if settings.curvature == "steering":
        if roles.topics["steering"] is None:
            raise DriveLogError(
                f"{source}: curvature from steering needs a steering topic: looked for "
                f"{_types_text('steering')}"
            )
        if settings.wheelbase <= 0:
            raise DriveLogError(
                f"{source}: curvature from steering needs the wheelbase ([import] wheelbase, m)"
            )


def _chosen(
    roles: Roles, channels: dict[int, Channel], schemas: dict[int, Schema]
) -> list[tuple[str, str, str, bytes] | None]:
    """Per role, the topic read and the schema it is decoded with (name, encoding, text)."""
    by_topic = {c.topic: c for c in channels.values()}
    chosen: list[tuple[str, str, str, bytes] | None] = []
    for topic in roles.topics.values():
        schema = schemas.get(by_topic[topic.name].schema_id) if topic is not None else None
        chosen.append(None if topic is None else (topic.name, topic.type, *_schema_key(schema)))
    return chosen


def _schema_key(schema: Schema | None) -> tuple[str, bytes]:
    return (schema.encoding, schema.data) if schema is not None else ("", b"")

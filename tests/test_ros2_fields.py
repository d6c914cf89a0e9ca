"""The numbers and strings a reader takes straight from a message's bytes are rosbags' own
values, for strings of every length before them and either byte order, and whatever the
reading cannot take or would take wrong rosbags decodes, refusing it in its own words."""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.records import Schema
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from lattune_bench.samples_ros2 import BagWriter
from lattune_core.errors import DriveLogError
from lattune_core.io.import_settings import ODOMETRY, POSE_COVARIANCE, POSE_STAMPED, TRAJECTORY
from lattune_core.io.ros2 import _Decoder
from lattune_core.io.ros2.fields import FieldReader

POSE_FIELDS = {
    ODOMETRY: [
        "header.frame_id",
        "header.stamp.sec",
        "header.stamp.nanosec",
        *(f"pose.pose.position.{a}" for a in "xy"),
        *(f"pose.pose.orientation.{a}" for a in "xyzw"),
        "twist.twist.linear.x",
        "twist.twist.angular.z",
    ],
    POSE_STAMPED: ["header.stamp.sec", "pose.position.x", "pose.orientation.w"],
    POSE_COVARIANCE: ["header.frame_id", "pose.pose.position.y", "header.stamp.nanosec"],
}
# Every primitive size, strings between and at both ends, a fixed array and a bool skipped.
MIXED = """string a
uint8 b
float64 c
bool flag
int16[3] d
string e
int64 f
float32 g
uint16 h
string i
byte j
char k
int32 m
uint64 n
int8 o
uint32 p
"""
MIXED_TYPE = "test_msgs/msg/Mixed"
MIXED_FIELDS = ["c", "a", "b", "e", "f", "g", "h", "i", "j", "k", "m", "n", "o", "p"]


def schema_of(store: Typestore, typename: str) -> Schema:
    text, _ = store.generate_msgdef(typename, ros_version=2)
    return Schema(id=1, name=typename, encoding="ros2msg", data=text.encode())


def bits(values: tuple[Any, ...]) -> list[Any]:
    """Values as comparable bit for bit: floats by their bytes (NaN, −0)."""
    return [(type(v), struct.pack("<d", v) if isinstance(v, float) else v) for v in values]


def rosbags_reading(decoder: _Decoder, paths: list[str]) -> Callable[[int, bytes], tuple]:
    """The values at ``paths`` of rosbags' decode of each message ``(log_time, data)``."""
    getters = [decoder.getter(path) for path in paths]

    def read(log_time: int, data: bytes) -> tuple[Any, ...]:
        message = decoder(log_time, data)
        return tuple(get(message) for get in getters)

    return read


def awkward(rng: np.random.Generator) -> float:
    return float(rng.choice([np.nan, -0.0, np.inf, rng.normal() * 1e6, 5e-324]))


@pytest.mark.parametrize("typename", list(POSE_FIELDS))
def test_pose_fields_read_straight_are_rosbags_values(typename: str, tmp_path: Path) -> None:
    rng = np.random.default_rng(21)
    bag = BagWriter(tmp_path / "unused")
    store, paths = bag.store, POSE_FIELDS[typename]
    reader = _Decoder("bag", "/pose", schema_of(store, typename)).reader(*paths)
    rosbags = rosbags_reading(_Decoder("bag", "/pose", schema_of(store, typename)), paths)
    assert reader._fields is not None  # the fields are read from the bytes
    for frame in ["", "é", *("f" * n for n in range(1, 10))]:  # every alignment after it
        for child in ("", "base_link", "b" * 7):
            for little in (True, False):
                stamp = int(rng.integers(0, 2**31 * 10**9))
                x, y, v, w = (awkward(rng) for _ in range(4))
                yaw = float(rng.uniform(-4.0, 4.0))
                if typename == ODOMETRY:
                    message = bag.odometry(stamp, x, y, yaw, v, w, frame)
                    message.child_frame_id = child
                elif typename == POSE_STAMPED:
                    message = bag.pose_stamped(stamp, x, y, yaw, frame)
                else:
                    message = bag.pose_with_covariance(stamp, x, y, yaw, frame)
                data = bytes(store.serialize_cdr(message, typename, little_endian=little))
                assert bits(reader(0, data)) == bits(rosbags(0, data))
    assert reader._fields is not None  # never found to disagree with rosbags
    assert len(reader._checked) > 2  # several alignments were each checked once


def mixed_store() -> Typestore:
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(MIXED, MIXED_TYPE))
    return store


def mixed_message(store: Typestore, rng: np.random.Generator, lengths: tuple[int, ...]) -> Any:
    text = ["".join(rng.choice(list("aé€𝄞"), n)) for n in lengths]
    return store.types[MIXED_TYPE](
        a=text[0],
        b=int(rng.integers(0, 256)),
        c=awkward(rng),
        flag=bool(rng.integers(0, 2)),
        d=rng.integers(-(2**15), 2**15, 3).astype(np.int16),
        e=text[1],
        f=int(rng.integers(-(2**63), 2**63)),
        g=float(np.float32(rng.normal())),
        h=int(rng.integers(0, 2**16)),
        i=text[2],
        j=int(rng.integers(-128, 128)),
        k=int(rng.integers(0, 256)),
        m=int(rng.integers(-(2**31), 2**31)),
        n=int(rng.integers(0, 2**64, dtype=np.uint64)),
        o=int(rng.integers(-128, 128)),
        p=int(rng.integers(0, 2**32)),
    )


def test_every_primitive_between_strings_of_every_length() -> None:
    rng = np.random.default_rng(22)
    store = mixed_store()
    reader = _Decoder("bag", "/m", schema_of(store, MIXED_TYPE)).reader(*MIXED_FIELDS)
    rosbags = rosbags_reading(_Decoder("bag", "/m", schema_of(store, MIXED_TYPE)), MIXED_FIELDS)
    assert reader._fields is not None
    for lengths in np.ndindex(5, 5, 3):
        for little in (True, False):
            message = mixed_message(store, rng, lengths)
            data = bytes(store.serialize_cdr(message, MIXED_TYPE, little_endian=little))
            values = reader(0, data)
            assert bits(values) == bits(rosbags(0, data)), lengths
    assert reader._fields is not None


def test_messages_of_one_layout_read_as_columns_are_their_values_one_by_one() -> None:
    """Reading.columns: many messages of the first one's layout (its strings the same
    bytes) at once, each value bit for bit the one a message read alone gives, for strings
    of every length before them and either byte order; None, and nothing counted, where
    they must be read one by one: a layout not checked yet, a string or length that
    differs."""
    rng = np.random.default_rng(23)
    store = mixed_store()
    schema = schema_of(store, MIXED_TYPE)
    for lengths in ((0, 0, 0), (1, 2, 3), (3, 4, 1), (4, 1, 2)):
        for little in (True, False):
            reader = _Decoder("bag", "/m", schema).reader(*MIXED_FIELDS)
            one = _Decoder("bag", "/m", schema).reader(*MIXED_FIELDS)
            texts = mixed_message(store, rng, lengths)
            batch = []
            for _ in range(6):
                message = mixed_message(store, rng, lengths)
                message.a, message.e, message.i = texts.a, texts.e, texts.i
                batch.append(bytes(store.serialize_cdr(message, MIXED_TYPE, little_endian=little)))
            assert reader.columns(batch) is None  # its layout not yet checked
            reader(0, batch[0])
            columns = reader.columns(batch)
            assert columns is not None and reader._decoder.count == 1 + len(batch)
            for k, data in enumerate(batch):
                alone = [c if isinstance(c, str) else c[k].item() for c in columns]
                assert bits(tuple(alone)) == bits(one(0, data)), lengths
            if lengths[0]:  # a message as long, its first string other bytes
                message.a = "z" * len(texts.a.encode())
                odd = bytes(store.serialize_cdr(message, MIXED_TYPE, little_endian=little))
                assert len(odd) == len(batch[0]) and reader.columns([*batch, odd]) is None
            assert reader.columns([*batch, batch[0] + bytes(8)]) is None
            assert reader._decoder.count == 1 + len(batch)


def test_what_the_reader_cannot_take_rosbags_refuses_in_its_words(tmp_path: Path) -> None:
    """Cut off, bytes left over, a string without its NUL, too long, or not UTF-8: each
    refused with rosbags' words and the message's index, after messages read straight."""
    bag = BagWriter(tmp_path / "unused")
    schema = schema_of(bag.store, ODOMETRY)
    good = bytes(bag.store.serialize_cdr(bag.odometry(10**9, 1.0, 2.0, 0.3, 4.0, 0.1), ODOMETRY))
    frame = good.index(b"map\x00")
    broken = {
        "cut off": good[:-9],
        "left over": good + bytes(8),
        "no NUL": good[:frame] + b"mapX" + good[frame + 4 :],
        "not UTF-8": good[:frame] + b"m\xffp\x00" + good[frame + 4 :],
        "too long": good[: frame - 4] + struct.pack("<I", 10**6) + good[frame:],
        "encapsulation": b"\x00\x07" + good[2:],
    }
    paths = POSE_FIELDS[ODOMETRY]
    for what, data in broken.items():
        refusals = []
        reader = _Decoder("bag", "/odom", schema).reader(*paths)
        rosbags = rosbags_reading(_Decoder("bag", "/odom", schema), paths)
        for read in (reader, rosbags):
            for _ in range(3):
                read(0, good)
            with pytest.raises(DriveLogError) as refusal:
                read(7, data)
            refusals.append(str(refusal.value))
        assert refusals[0] == refusals[1], what
        assert "/odom, message 3 (log_time 7 ns): does not decode as" in refusals[0], what


def test_a_reading_that_disagrees_with_rosbags_is_dropped(tmp_path: Path) -> None:
    """The check against rosbags can fail: given a wrong reader (x and y swapped), the
    values are rosbags' and the bytes are not read straight again."""
    bag = BagWriter(tmp_path / "unused")
    paths = ["pose.pose.position.x", "pose.pose.position.y"]
    decoder = _Decoder("bag", "/odom", schema_of(bag.store, ODOMETRY))
    reader = decoder.reader(*paths)
    fields = decoder._store.fielddefs[decoder._decode_as][1]
    reader._fields = FieldReader.of(fields, [p.replace(".", "__") for p in reversed(paths)])
    message = bag.odometry(10**9, 1.0, 2.0, 0.3, 4.0, 0.1)
    assert reader(0, bytes(bag.store.serialize_cdr(message, ODOMETRY))) == (1.0, 2.0)
    assert reader._fields is None


def test_what_holds_more_than_numbers_and_strings_is_decoded(tmp_path: Path) -> None:
    """A trajectory's sequence of points, or an array asked for: rosbags decodes them."""
    bag = BagWriter(tmp_path / "unused")
    trajectory = _Decoder("bag", "/t", schema_of(bag.store, TRAJECTORY))
    reader = trajectory.reader("header.stamp.sec", "header.frame_id")
    assert reader._fields is None
    data = bytes(
        bag.store.serialize_cdr(bag.trajectory(3 * 10**9, np.ones((4, 2)), 1.0, "map"), TRAJECTORY)
    )
    assert reader(0, data) == (3, "map")
    decoder = _Decoder("bag", "/odom", schema_of(bag.store, ODOMETRY))
    odometry = decoder._store.fielddefs[decoder._decode_as][1]
    assert FieldReader.of(odometry, ["pose__covariance"]) is None
    assert FieldReader.of(odometry, ["child_frame_id"]) is not None

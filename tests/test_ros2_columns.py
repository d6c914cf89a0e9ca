"""A trajectory's points read as columns give rosbags' own values, for every alignment and
byte order, and rosbags decodes whatever the columns cannot read or would read wrong."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.records import Schema
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from lattune_bench.samples_ros2 import BagWriter
from lattune_core.errors import DriveLogError
from lattune_core.io.import_settings import PATH, TRAJECTORY, TRAJECTORY_AUTO
from lattune_core.io.ros2 import _Decoder
from lattune_core.io.ros2.columns import Columns, element_layout

# Fields of every size in an order that pads differently at each start: its elements'
# starts settle into their period only after a transient.
MIXED = {
    "test_msgs/msg/Element": (
        "uint8 a\nfloat64 b\nuint16 c\nint32 d\nfloat32 e\nint8 f\nbyte g\nchar h\n"
    ),
    "test_msgs/msg/Mixed": "string label\ntest_msgs/Element[] elements\n",
}


def schema_of(store: Typestore, typename: str) -> Schema:
    text, _ = store.generate_msgdef(typename, ros_version=2)
    return Schema(id=1, name=typename, encoding="ros2msg", data=text.encode())


def mixed_store() -> Typestore:
    store = get_typestore(Stores.EMPTY)
    for name, text in MIXED.items():
        store.register(get_types_from_msg(text, name))
    return store


def assert_same_as_rosbags(message: Any, whole: Any, sequence: str) -> None:
    """Every field of ``message`` (its ``sequence`` as columns) is rosbags' value in ``whole``."""
    columns = getattr(message, sequence)
    assert isinstance(columns, Columns)  # the columns were read, not rosbags' objects
    items = getattr(whole, sequence)
    assert len(columns) == len(items)
    for field in dataclasses.fields(whole):
        if field.name not in ("__msgtype__", sequence):
            assert getattr(message, field.name) == getattr(whole, field.name)
    for name in columns.fields():
        expected = np.array([getattr(item, name) for item in items])
        np.testing.assert_array_equal(columns[name], expected.reshape(-1), err_msg=name)


@pytest.mark.parametrize("typename", [TRAJECTORY, TRAJECTORY_AUTO])
def test_trajectory_points_as_columns_are_rosbags_values(typename: str, tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    bag = BagWriter(tmp_path / "unused")
    store = bag.store
    decoder = _Decoder("bag", "/trajectory", schema_of(store, typename), columns=True)
    flat = _Decoder("bag", "/trajectory", schema_of(store, typename))
    package = typename.split("/")[0]
    for frame in range(10):  # every alignment after the frame id
        for n in (0, 1, 2, 9, 40):
            xy = rng.normal(size=(max(n, 2), 2)) * 1e5
            message = bag.trajectory(
                int(rng.integers(0, 2**31 * 10**9)), xy, 3.0, "f" * frame, package=package
            )
            message.points = message.points[:n]  # none or one too
            for little in (True, False):
                data = bytes(store.serialize_cdr(message, typename, little_endian=little))
                assert_same_as_rosbags(decoder(0, data), flat(0, data), "points")


def test_a_layout_with_a_transient_and_a_period(tmp_path: Path) -> None:
    """Elements padded differently at each start: every residue, every length to 20."""
    rng = np.random.default_rng(12)
    store = mixed_store()
    element, mixed = (store.types[name] for name in MIXED)
    decoder = _Decoder("bag", "/mixed", schema_of(store, "test_msgs/msg/Mixed"), columns=True)
    flat = _Decoder("bag", "/mixed", schema_of(store, "test_msgs/msg/Mixed"))
    fields = [line.split()[::-1] for line in MIXED["test_msgs/msg/Element"].splitlines()]
    layout = element_layout(fields)
    assert layout is not None and len(set(layout.sizes.tolist())) > 1  # sizes by residue
    for label in range(8):
        for n in range(21):
            items = [
                element(
                    a=int(rng.integers(0, 256)),
                    b=float(rng.normal() * 1e9),
                    c=int(rng.integers(0, 2**16)),
                    d=int(rng.integers(-(2**31), 2**31)),
                    e=float(np.float32(rng.normal())),
                    f=int(rng.integers(-128, 128)),
                    g=int(rng.integers(-128, 128)),  # rosbags' byte is signed
                    h=int(rng.integers(0, 256)),  # and its char unsigned
                )
                for _ in range(n)
            ]
            message = mixed(label="x" * label, elements=items)
            for little in (True, False):
                data = bytes(
                    store.serialize_cdr(message, "test_msgs/msg/Mixed", little_endian=little)
                )
                assert_same_as_rosbags(decoder(0, data), flat(0, data), "elements")


def test_what_columns_cannot_read_rosbags_decodes_and_refuses_alike(tmp_path: Path) -> None:
    """A cut-off snapshot, one with bytes left over, a Path (its poses hold strings)."""
    bag = BagWriter(tmp_path / "unused")
    schema = schema_of(bag.store, TRAJECTORY)
    message = bag.trajectory(10**9, np.ones((5, 2)), 1.0, "map")
    data = bytes(bag.store.serialize_cdr(message, TRAJECTORY))
    for broken in (data[:-9], data + bytes(8)):
        refusals = []
        for columns in (True, False):
            with pytest.raises(DriveLogError) as refusal:
                _Decoder("bag", "/t", schema, columns=columns)(7, broken)
            refusals.append(str(refusal.value))
        assert refusals[0] == refusals[1]
        assert "/t, message 0 (log_time 7 ns): does not decode as" in refusals[0]
    path = _Decoder("bag", "/plan", schema_of(bag.store, PATH), columns=True)
    plan = bag.path(10**9, np.ones((5, 2)), "map")
    poses = path(0, bytes(bag.store.serialize_cdr(plan, PATH))).poses
    assert isinstance(poses, list) and len(poses) == 5


def test_a_layout_that_disagrees_with_rosbags_is_dropped(tmp_path: Path) -> None:
    """The check against rosbags can fail: given a wrong layout (the fields taken in
    another order), the decoder gives rosbags' values and reads no columns again."""
    bag = BagWriter(tmp_path / "unused")
    decoder = _Decoder("bag", "/t", schema_of(bag.store, TRAJECTORY), columns=True)
    reader = decoder._columns
    assert reader is not None
    fields = list(reader.layout.dtypes.items())
    wrong = element_layout([(name, _ros_name(dtype)) for name, dtype in reversed(fields)])
    decoder._columns = dataclasses.replace(reader, layout=wrong)
    xy = np.arange(20.0).reshape(10, 2)
    data = bytes(bag.store.serialize_cdr(bag.trajectory(10**9, xy, 1.0, "map"), TRAJECTORY))
    points = decoder(0, data).points
    assert isinstance(points, list)
    np.testing.assert_array_equal(decoder.values(points, "pose.position.x"), xy[:, 0])
    assert decoder._columns is None


def _ros_name(dtype: np.dtype) -> str:
    return {"f8": "float64", "f4": "float32", "i4": "int32", "u4": "uint32"}[dtype.str[1:]]

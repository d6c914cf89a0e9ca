"""The import's decoding: rosbags with nested messages inlined gives the very values rosbags
gives for the bag's own (nested) types, in either byte order, strings of any length between.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from mcap.records import Schema

from lattune_bench.samples_ros2 import BagWriter
from lattune_core.io.import_settings import (
    ODOMETRY,
    PATH,
    POSE_COVARIANCE,
    POSE_STAMPED,
    STEERING,
    TRAJECTORY,
    TRAJECTORY_AUTO,
)
from lattune_core.io.ros2 import _Decoder

TYPES = [ODOMETRY, POSE_STAMPED, POSE_COVARIANCE, PATH, TRAJECTORY, TRAJECTORY_AUTO, STEERING]


def leaves(message: Any, prefix: str = "", join: str = ".") -> dict[str, Any]:
    """Every primitive of a decoded message by its dotted path (sequences by index)."""
    out: dict[str, Any] = {}
    for item in dataclasses.fields(message):
        if item.name == "__msgtype__":
            continue
        value = getattr(message, item.name)
        name = prefix + item.name.replace("__", join)
        if dataclasses.is_dataclass(value):
            out |= leaves(value, name + join, join)
        elif isinstance(value, list) and value and dataclasses.is_dataclass(value[0]):
            for k, element in enumerate(value):
                out |= leaves(element, f"{name}[{k}]{join}", join)
        else:
            out[name] = value
    return out


def random_message(bag: BagWriter, typename: str, rng: np.random.Generator) -> Any:
    """A message of ``typename`` with random values and frame ids of random lengths."""

    def frame() -> str:
        return "f" * int(rng.integers(0, 10))  # every alignment after the string

    def stamp_ns() -> int:
        return int(rng.integers(0, 2**31 * 10**9))  # sec: an int32

    x, y, yaw, v, w = rng.normal(size=5) * (1e6, 1e6, 3, 20, 1)
    if typename == ODOMETRY:
        return bag.odometry(stamp_ns(), x, y, yaw, v, w, frame())
    if typename == POSE_STAMPED:
        return bag.pose_stamped(stamp_ns(), x, y, yaw, frame())
    if typename == POSE_COVARIANCE:
        return bag.pose_with_covariance(stamp_ns(), x, y, yaw, frame())
    xy = rng.normal(size=(int(rng.integers(1, 40)), 2)) * 1e5
    if typename == PATH:
        message = bag.path(stamp_ns(), xy, frame())
        for pose in message.poses:  # each pose's own frame id, of its own length
            pose.header.frame_id = frame()
        return message
    if typename in (TRAJECTORY, TRAJECTORY_AUTO):
        package = typename.split("/")[0]
        return bag.trajectory(stamp_ns(), xy, float(v), frame(), package=package)
    report = bag.types[typename]
    return report(stamp=bag.header(stamp_ns(), "").stamp, steering_tire_angle=float(w))


@pytest.mark.parametrize("typename", TYPES)
def test_inlined_decoding_gives_rosbags_own_values(typename: str, tmp_path) -> None:
    rng = np.random.default_rng(5)
    bag = BagWriter(tmp_path / "unused")
    store = bag.store
    text, _ = store.generate_msgdef(typename, ros_version=2)
    schema = Schema(id=1, name=typename, encoding="ros2msg", data=text.encode())
    decoder = _Decoder("bag", "/topic", schema)
    assert decoder.flat  # the inlined types register: the fast path is the one taken
    for _ in range(20):
        message = random_message(bag, typename, rng)
        for little in (True, False):
            data = bytes(store.serialize_cdr(message, typename, little_endian=little))
            nested = leaves(store.deserialize_cdr(data, typename))
            flat = leaves(decoder(0, data))
            assert flat.keys() == nested.keys()
            for name, value in nested.items():
                np.testing.assert_array_equal(flat[name], value, err_msg=name)


def test_getters_read_the_same_fields_either_way(tmp_path) -> None:
    """The readers name fields by their dotted path; inlined or not, the same value."""
    rng = np.random.default_rng(6)
    bag = BagWriter(tmp_path / "unused")
    text, _ = bag.store.generate_msgdef(ODOMETRY, ros_version=2)
    schema = Schema(id=1, name=ODOMETRY, encoding="ros2msg", data=text.encode())
    decoder = _Decoder("bag", "/odom", schema)
    message = random_message(bag, ODOMETRY, rng)
    data = bytes(bag.store.serialize_cdr(message, ODOMETRY))
    paths = ("header.frame_id", "pose.pose.position.x", "twist.twist.angular.z")
    flat = decoder.getter(*paths)(decoder(0, data))
    decoder.flat = False
    decoder._decode_as = ODOMETRY
    assert decoder.getter(*paths)(decoder(0, data)) == flat
    assert flat == (
        message.header.frame_id,
        message.pose.pose.position.x,
        message.twist.twist.angular.z,
    )

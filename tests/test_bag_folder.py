"""A rosbag2 folder (metadata.yaml and split .mcap parts) is one bag: one drive, one reference."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import yaml

from lattune_bench.samples import PreviewDriver, random_road
from lattune_bench.samples_ros2 import BagWriter, recorded_drive
from lattune_core.campaign import expand_logs
from lattune_core.io import inspect, load


def odometry_bag(directory: Path, drive, rows: range, plan: bool) -> Path:
    twin = drive.twin
    x, y, yaw = drive.map_poses(twin.s, np.column_stack([twin.d, twin.theta]))
    t_ns = twin.start_time_ns + np.rint(twin.t * 1e9).astype(np.int64)
    with BagWriter(directory) as bag:
        odom = bag.topic("/odom", "nav_msgs/msg/Odometry")
        if plan:
            path = bag.topic("/plan", "nav_msgs/msg/Path")
            bag.write(path, int(t_ns[0]) - 1, bag.path(int(t_ns[0]), drive.points(1.0)))
        for k in rows:
            w = twin.v[k] * twin.kappa[k]
            message = bag.odometry(int(t_ns[k]), x[k], y[k], yaw[k], twin.v[k], w)
            bag.write(odom, int(t_ns[k]), message)
    return bag.file


def test_a_split_bag_reads_as_the_one_recording(tmp_path: Path) -> None:
    road = random_road(np.random.default_rng(3), 600.0)
    drive = recorded_drive(road, duration_s=20.0, driver=PreviewDriver())
    n = drive.twin.n_samples
    whole = odometry_bag(tmp_path / "whole", drive, range(n), plan=True)
    first = odometry_bag(tmp_path / "p0", drive, range(n // 2), plan=True)
    second = odometry_bag(tmp_path / "p1", drive, range(n // 2, n), plan=False)
    folder = tmp_path / "split"
    folder.mkdir()
    shutil.move(first, folder / "split_0.mcap")
    shutil.move(second, folder / "split_1.mcap")
    meta = yaml.safe_load((tmp_path / "p0" / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = ["split_0.mcap", "split_1.mcap"]
    (folder / "metadata.yaml").write_text(yaml.safe_dump(meta))

    assert [e.path for e in expand_logs([folder])] == [folder]  # one log, not two
    (split,) = load(folder)
    (single,) = load(whole)
    for name in ("t", "s", "v", "d", "theta", "kappa"):
        np.testing.assert_array_equal(getattr(split, name), getattr(single, name))
    assert len(split.references) == 1
    assert split.metadata["import_pose_topic"] == f"/odom (nav_msgs/msg/Odometry, {n} messages)"
    assert len(split.metadata["imported_sha256"]) == 64
    info = inspect(folder)
    assert info.kind == "ros2" and info.roles["pose"] == "/odom" and info.counted == "read"

"""The command line on ROS 2 bags: --batch, --convert, the import flags and the [import] table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lattune_bench.samples_ros2 import BagWriter, simulate, write_nav2_bag
from lattune_core.config import TuningConfig, config_from_dict, load_config, save_config
from lattune_core.errors import ConfigError
from lattune_core.io import ImportSettings, load, load_drive_log
from lattune_core.io.ros2 import import_drive

from cli_process import lattune
from conftest import fastest_backend


@pytest.fixture(scope="module")
def road() -> np.ndarray:
    """A straight, a left arc of 120 m radius, a straight: map points every 2 m."""
    s = np.arange(0.0, 900.0, 2.0)
    heading = np.clip((s - 200.0) / 120.0, 0.0, 300.0 / 120.0)
    step = np.diff(s, prepend=0.0)
    return np.column_stack([np.cumsum(step * np.cos(heading)), np.cumsum(step * np.sin(heading))])


@pytest.fixture(scope="module")
def bag(road: np.ndarray, tmp_path_factory: pytest.TempPathFactory) -> Path:
    drive = simulate(road, rate_hz=10, duration_s=20)
    return write_nav2_bag(tmp_path_factory.mktemp("cli") / "nav2", drive)


@pytest.fixture(scope="module")
def odom_only(road: np.ndarray, tmp_path_factory: pytest.TempPathFactory) -> Path:
    with BagWriter(tmp_path_factory.mktemp("cli") / "odom_only") as writer:
        odom = writer.topic("/odom", "nav_msgs/msg/Odometry")
        for k, (x, y) in enumerate(road[:100]):
            log_ns = 1_700_000_000_000_000_000 + k * 100_000_000
            writer.write(odom, log_ns, writer.odometry(log_ns, x, y, 0.0, 20.0, 0.0))
    return writer.file


def test_batch_tunes_on_a_bag(bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "w.json"
    proc = lattune(
        "--batch", str(bag), "--out", str(out), "--max-iter", "1", "--rate", "5",
        "--backend", fastest_backend(),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["log"]["samples"] == 101  # 20 s on a 5 Hz cycle
    assert doc["log"]["import"]["import_pose_topic"].startswith("/odom (nav_msgs/msg/Odometry")
    assert doc["config"]["import"]["rate_hz"] == 5.0
    assert "note: " in proc.stderr and "detected by its type" in proc.stderr


def test_convert_writes_the_imported_drive_as_a_lattune_log(bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "drive.mcap"
    proc = lattune("--convert", str(bag), "--out", str(out), "--pose-topic", "/odom")
    assert proc.returncode == 0, proc.stderr
    converted = load_drive_log(out)
    imported = import_drive(bag, ImportSettings(pose_topic="/odom"))
    for name in ("t", "s", "v", "d", "theta", "kappa"):
        np.testing.assert_array_equal(getattr(converted, name), getattr(imported, name))
    assert converted.metadata == imported.metadata
    assert converted.metadata["imported_from"] == str(bag)
    assert json.loads(converted.metadata["import_settings"])["pose_topic"] == "/odom"
    assert load(out)[0].n_samples == imported.n_samples  # and tuned again without the bag


def test_bad_bag_input_is_one_line_exit_2_and_no_file(odom_only: Path, tmp_path: Path) -> None:
    for mode, out in (("--convert", tmp_path / "d.mcap"), ("--batch", tmp_path / "w.json")):
        proc = lattune(mode, str(odom_only), "--out", str(out))
        assert proc.returncode == 2, proc.stderr
        assert len(proc.stderr.splitlines()) == 1
        assert "no reference path" in proc.stderr and "--reference FILE.csv" in proc.stderr
        assert not out.exists()
    proc = lattune("--convert", str(odom_only), "--out", str(tmp_path / "d.mcap"),
                   "--pose-topic", "/nope")  # fmt: skip
    assert proc.returncode == 2 and "--pose-topic /nope: no such topic" in proc.stderr


def test_reference_csv_on_the_command_line(odom_only: Path, road: np.ndarray, tmp_path: Path):
    csv = tmp_path / "lane.csv"
    csv.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in road))
    out = tmp_path / "d.mcap"
    proc = lattune("--convert", str(odom_only), "--out", str(out), "--reference", str(csv))
    assert proc.returncode == 0, proc.stderr
    drive = load_drive_log(out)
    assert drive.metadata["import_reference"] == str(csv)
    np.testing.assert_allclose(drive.d, 0.0, atol=1e-6)


def test_import_table_round_trips_and_is_checked(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    settings = ImportSettings(pose_topic="/odom", rate_hz=12.5, curvature="steering", wheelbase=2.8)
    save_config(path, TuningConfig(import_settings=settings))
    assert load_config(path).import_settings == settings
    with pytest.raises(ConfigError, match=r"import.rate_hz must be a number, got 'fast'"):
        config_from_dict({"import": {"rate_hz": "fast"}})
    with pytest.raises(ConfigError, match=r"import.curvature must be one of 'yaw_rate', 'steer"):
        config_from_dict({"import": {"curvature": "gps"}})
    with pytest.raises(ConfigError, match=r"^import: unknown option\(s\) rate; known: pose_topic"):
        config_from_dict({"import": {"rate": 10}})
    with pytest.raises(ConfigError, match=r"^import: ImportSettings.rate_hz must be positive"):
        config_from_dict({"import": {"rate_hz": 0}})

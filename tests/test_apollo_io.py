"""Apollo's files in and out: cyber records imported as drives, control confs read and written.

The records are real ones, written by cyber_record's own writer from a drive made here
(a road through a left turn across heading ±π, the car weaving about it), and read back
by the import exactly as a car's record is: what the import gives is held to the drive
that was written. The confs are Apollo's own, from ``../shared/data/apollo``.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lattune_core.components.apollo_lqr.pbtxt import (
    ControlConf,
    LatControllerConf,
    lateral_conf,
    read_control_conf,
    read_vehicle_param,
    write_control_conf,
)
from lattune_core.errors import ConfigError, DriveLogError
from lattune_core.io.apollo.channels import is_cyber_record, record_files
from lattune_core.io.apollo.proto.modules.common_msgs.chassis_msgs import chassis_pb2
from lattune_core.io.apollo.record_writer import (
    START_NS,
    chassis_message,
    localization_message,
    planning_message,
    write_drive_record,
    write_record,
)
from lattune_core.io.import_settings import ImportSettings
from lattune_core.io.load import inspect, load

from conftest import ROOT

Chassis = chassis_pb2.Chassis
RATE_HZ = 100.0  # Apollo's localization and chassis rate, and its controller's
AT_100_HZ = ImportSettings(rate_hz=RATE_HZ)


class Drive:
    """A car weaving about a road at ``RATE_HZ``: the arrays a record is written from."""

    def __init__(self, duration_s: float = 40.0) -> None:
        self.t = np.arange(0.0, duration_s, 1.0 / RATE_HZ)
        self.road = _road()
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.road, axis=0).T))])
        self.speed_of = 8.0 + 2.0 * np.sin(2 * np.pi * self.t / 30.0)
        s = 5.0 + np.concatenate([[0.0], np.cumsum(self.speed_of[:-1] / RATE_HZ)])
        self.offset = 0.4 * np.sin(2 * np.pi * self.t / 12.0)  # the planted lateral error d
        tangent = np.gradient(self.road, axis=0)
        road_heading = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
        heading_r = np.interp(s, arc, road_heading)
        cx, cy = np.interp(s, arc, self.road[:, 0]), np.interp(s, arc, self.road[:, 1])
        self.x = cx - self.offset * np.sin(heading_r)
        self.y = cy + self.offset * np.cos(heading_r)
        dx, dy = np.gradient(self.x, self.t), np.gradient(self.y, self.t)
        self.heading = np.unwrap(np.arctan2(dy, dx))
        self.speed = np.hypot(dx, dy)
        self.yaw_rate = np.gradient(self.heading, self.t)
        self.steering = 30.0 * np.sin(2 * np.pi * self.t / 7.0)  # percent

    def write(self, path: Path, **options: object) -> Path:
        write_drive_record(
            path,
            self.t,
            self.x,
            self.y,
            self.heading,
            self.speed,
            self.yaw_rate,
            self.steering,
            self.road,
            **options,  # type: ignore[arg-type]
        )
        return path

    def at(self, drive_t: np.ndarray, start_ns: int, values: np.ndarray) -> np.ndarray:
        """``values`` at an imported drive's sample times (its t from its own first sample)."""
        return np.interp(drive_t + (start_ns - START_NS) / 1e9, self.t, values)


def _road() -> np.ndarray:
    """Map points 0.25 m apart: 60 m straight heading 2.6 rad, a left turn of radius 80 m
    through 1.4 rad (the heading crosses π), 300 m straight; at UTM-sized coordinates."""
    h0, radius, turn = 2.6, 80.0, 1.4
    straight = np.arange(0.0, 60.0, 0.25)
    first = np.column_stack([straight * math.cos(h0), straight * math.sin(h0)])
    start = first[-1] + 0.25 * np.array([math.cos(h0), math.sin(h0)])
    centre = start + radius * np.array([-math.sin(h0), math.cos(h0)])
    angle = np.arange(0.0, turn, 0.25 / radius)
    arc = centre + radius * np.column_stack([np.sin(h0 + angle), -np.cos(h0 + angle)])
    h1 = h0 + angle[-1] + 0.25 / radius
    end = arc[-1] + 0.25 * np.array([math.cos(h1), math.sin(h1)])
    last = end + np.arange(0.0, 300.0, 0.25)[:, None] * np.array([math.cos(h1), math.sin(h1)])
    return np.concatenate([first, arc, last]) + np.array([440_123.5, 4_432_567.25])


@pytest.fixture(scope="module")
def drive() -> Drive:
    return Drive()


@pytest.fixture(scope="module")
def record(drive: Drive, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return drive.write(tmp_path_factory.mktemp("apollo") / "drive.record")


@pytest.fixture(scope="module")
def imported(record: Path):
    return load(record, settings=AT_100_HZ)


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# --------------------------------------------------------------------------- records in


def test_a_record_imports_as_the_drive_written(drive: Drive, imported) -> None:
    """The loader sniffs the record; d, the speed and the steering come back as written."""
    assert len(imported) == 1
    got = imported[0]
    assert got.metadata["importer"] == "lattune_core.io.apollo.record"
    assert got.metadata["steer_unit"] == "percent"
    assert got.metadata["import_time"] == "header.stamp"
    assert got.metadata["chassis_gear"] == "GEAR_DRIVE"
    assert got.metadata["chassis_driving_mode"] == "COMPLETE_AUTO_DRIVE"
    assert len(got.t) > 0.95 * len(drive.t)  # every pose along the reference, at 100 Hz
    assert np.allclose(got.d, drive.at(got.t, got.start_time_ns, drive.offset), atol=5e-3)
    assert np.allclose(got.v, drive.at(got.t, got.start_time_ns, drive.speed), atol=1e-4)
    assert got.steer is not None
    # steering_percentage is a float32 in chassis.proto
    assert np.allclose(got.steer, drive.at(got.t, got.start_time_ns, drive.steering), atol=1e-5)
    notes = "\n".join(got.notes)
    assert "snapshots stitched into one path" in notes


def test_the_heading_across_pi_is_unwrapped(drive: Drive, imported) -> None:
    """Apollo's headings wrap at ±π in the turn; the drive's heading runs on through it."""
    got = imported[0]
    wrapped = (drive.heading + math.pi) % (2 * math.pi) - math.pi
    assert np.any(np.abs(np.diff(wrapped)) > 6.0)  # the record's headings do wrap
    heading = drive.at(got.t, got.start_time_ns, drive.heading)
    turns = np.round((got.theta[0] - heading[0]) / (2 * math.pi))
    assert np.allclose(got.theta - 2 * math.pi * turns, heading, atol=2e-3)


def test_inspect_names_apollos_channels(record: Path) -> None:
    info = inspect(record)
    assert info.kind == "apollo"
    assert info.roles == {
        "pose": "/apollo/localization/pose",
        "reference": "/apollo/planning",
        "steering": "/apollo/canbus/chassis",
    }
    counts = {topic.topic: topic.count for topic in info.topics}
    assert counts["/apollo/localization/pose"] == 4000
    assert counts["/apollo/planning"] == 400
    assert info.problems == ()


def test_a_folder_of_parts_is_one_drive(drive: Drive, imported, tmp_path: Path) -> None:
    """Apollo's recorder splits a drive into parts; the folder imports as the whole record."""
    folder = tmp_path / "split"
    folder.mkdir()
    half = len(drive.t) // 2
    first, second = Drive(), Drive()
    for part, keep in ((first, slice(0, half)), (second, slice(half, None))):
        for name in ("t", "x", "y", "heading", "speed", "yaw_rate", "steering"):
            setattr(part, name, getattr(drive, name)[keep])
    # the later part first by name: the parts are ordered by their headers' begin times
    second.write(folder / "a.record.00000", start_ns=START_NS)
    first.write(folder / "b.record.00001", start_ns=START_NS)
    (folder / "notes.txt").write_text("not a record\n")
    assert [Path(p).name for p in record_files(folder) or []] == [
        "a.record.00000",
        "b.record.00001",
    ]
    pieces = load(folder, settings=AT_100_HZ)
    assert len(pieces) == 1
    assert np.allclose(pieces[0].d, imported[0].d, atol=2e-3)
    assert abs(len(pieces[0].t) - len(imported[0].t)) <= 2


def test_a_folder_of_separate_recordings_is_refused(drive: Drive, tmp_path: Path) -> None:
    """Two drives an hour apart are no one recording: stitched, they would make one bad path."""
    folder = tmp_path / "two"
    folder.mkdir()
    drive.write(folder / "morning.record")
    drive.write(folder / "noon.record", start_ns=START_NS + 3600 * 10**9)
    before = _listing(folder)
    with pytest.raises(DriveLogError, match=r"noon\.record begins 3560\.0 s after morning\.record"):
        load(folder, settings=AT_100_HZ)
    assert _listing(folder) == before


def test_a_navigation_mode_record_is_put_on_the_map(drive: Drive, imported, tmp_path: Path) -> None:
    """Apollo's relative map plans in the car's frame: each snapshot is placed at the car's
    pose as it arrives, so the drive is the one a map-frame record of it gives."""
    path = drive.write(tmp_path / "relative.record", navigation_mode=True)
    pieces = load(path, settings=AT_100_HZ)
    assert len(pieces) == 1
    assert "in the car's frame (Apollo's navigation mode)" in "\n".join(pieces[0].notes)
    assert "navigation mode" not in "\n".join(imported[0].notes)
    assert len(pieces[0].t) == len(imported[0].t)
    assert np.allclose(pieces[0].d, imported[0].d, atol=1e-6)
    assert np.allclose(pieces[0].s, imported[0].s, atol=1e-6)
    assert np.allclose(pieces[0].theta, imported[0].theta, atol=1e-9)


def test_manual_and_reverse_stretches_are_cut_with_a_note(drive: Drive, tmp_path: Path) -> None:
    mode = np.full(len(drive.t), Chassis.COMPLETE_AUTO_DRIVE)
    gear = np.full(len(drive.t), Chassis.GEAR_DRIVE)
    mode[(drive.t >= 10.0) & (drive.t < 15.0)] = Chassis.COMPLETE_MANUAL
    gear[(drive.t >= 25.0) & (drive.t < 28.0)] = Chassis.GEAR_REVERSE
    mode[drive.t >= 35.0] = Chassis.AUTO_STEER_ONLY  # Apollo steers: kept
    path = drive.write(tmp_path / "cuts.record", driving_mode=mode, gear=gear)
    pieces = load(path, settings=AT_100_HZ)
    assert len(pieces) == 3
    starts = [(p.start_time_ns - START_NS) / 1e9 for p in pieces]
    ends = [start + p.t[-1] for start, p in zip(starts, pieces, strict=True)]
    assert starts[0] < 1.0 and 9.9 < ends[0] < 10.0
    assert 15.0 <= starts[1] < 15.1 and 24.9 < ends[1] < 25.0
    assert 28.0 <= starts[2] < 28.1
    assert pieces[1].metadata["chassis_driving_mode"] == "COMPLETE_AUTO_DRIVE"
    assert pieces[2].metadata["chassis_driving_mode"] == "COMPLETE_AUTO_DRIVE, AUTO_STEER_ONLY"
    notes = "\n".join(pieces[0].notes)
    assert "500 of 4000 poses not steered by Apollo (driving_mode COMPLETE_MANUAL)" in notes
    assert "300 of 4000 poses in reverse gear" in notes
    assert "reference: 30 snapshot(s) in reverse gear left out" in notes


def test_a_gap_in_the_localization_splits_the_drive(drive: Drive, tmp_path: Path) -> None:
    keep = (drive.t < 20.0) | (drive.t >= 22.0)
    gapped = Drive()
    for name in ("t", "x", "y", "heading", "speed", "yaw_rate", "steering"):
        setattr(gapped, name, getattr(drive, name)[keep])
    pieces = load(gapped.write(tmp_path / "gap.record"), settings=AT_100_HZ)
    assert len(pieces) == 2
    assert any("split at a gap of 2.010 s" in note for note in pieces[1].notes)


def test_the_writer_is_deterministic(drive: Drive, record: Path, tmp_path: Path) -> None:
    again = drive.write(tmp_path / "again.record")
    assert again.read_bytes() == record.read_bytes()
    assert is_cyber_record(record)


def test_other_files_are_no_record(tmp_path: Path, test_track_path: Path) -> None:
    text = tmp_path / "conf.pb.txt"
    text.write_text("ts: 0.01\n")
    assert not is_cyber_record(test_track_path)
    assert not is_cyber_record(text)
    assert record_files(tmp_path) is None
    assert record_files(text) is None


# --------------------------------------------------------------------------- bad records


def _refusal(path: Path, match: str) -> str:
    before = _listing(path.parent)
    with pytest.raises(DriveLogError, match=match) as caught:
        load(path, settings=AT_100_HZ)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(str(path))
    assert _listing(path.parent) == before  # nothing written
    return message


def _messages(drive: Drive, n: int = 300):
    stamps = [START_NS + round(t * 1e9) for t in drive.t[:n]]
    poses = [
        (ns, localization_message(ns / 1e9, drive.x[k], drive.y[k], drive.heading[k], 8.0, 0.0))
        for k, ns in enumerate(stamps)
    ]
    reports = [(ns, chassis_message(ns / 1e9, 8.0, 0.0)) for ns in stamps]
    road = drive.road[:400]
    zeros = np.zeros(len(road))
    plan = [
        (stamps[0], planning_message(stamps[0] / 1e9, *road.T, zeros, zeros, zeros, zeros, zeros))
    ]
    return poses, reports, plan


def test_a_record_without_localization_is_refused(drive: Drive, tmp_path: Path) -> None:
    _, reports, plan = _messages(drive)
    write_record(tmp_path / "no_pose.record", chassis=reports, planning=plan)
    _refusal(tmp_path / "no_pose.record", "no localization: looked for apollo.localization")


def test_a_record_without_planning_is_refused(drive: Drive, tmp_path: Path) -> None:
    poses, reports, _ = _messages(drive)
    write_record(tmp_path / "no_plan.record", localization=poses, chassis=reports)
    _refusal(tmp_path / "no_plan.record", "no planning: looked for apollo.planning.ADCTrajectory")


def test_a_record_in_reverse_only_is_refused(drive: Drive, tmp_path: Path) -> None:
    gear = np.full(len(drive.t), Chassis.GEAR_REVERSE)
    path = drive.write(tmp_path / "reverse.record", gear=gear)
    _refusal(path, r"in reverse gear only: its \d+ planning snapshot\(s\) all plan in reverse")
    poses, _, plan = _messages(drive)
    reverse = [
        (ns, chassis_message(ns / 1e9, 1.0, 0.0, gear=Chassis.GEAR_REVERSE)) for ns, _ in poses
    ]
    write_record(
        tmp_path / "reverse_chassis.record", localization=poses, chassis=reverse, planning=plan
    )
    _refusal(tmp_path / "reverse_chassis.record", "in reverse gear only")


def test_a_record_driven_by_hand_only_is_refused(drive: Drive, tmp_path: Path) -> None:
    poses, _, plan = _messages(drive)
    manual = [
        (ns, chassis_message(ns / 1e9, 8.0, 0.0, driving_mode=Chassis.COMPLETE_MANUAL))
        for ns, _ in poses
    ]
    write_record(tmp_path / "manual.record", localization=poses, chassis=manual, planning=plan)
    _refusal(
        tmp_path / "manual.record", r"not steered by Apollo \(driving_mode COMPLETE_MANUAL\) only"
    )


# A Python without cyber_record: its import refused, as where the apollo extra is not installed
WITHOUT_CYBER_RECORD = """
import sys

class Absent:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "cyber_record":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)

sys.meta_path.insert(0, Absent())
from lattune_tui.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_cyber_record_missing_is_one_clear_message(record: Path, tmp_path: Path) -> None:
    """``--batch`` on a record in a Python without cyber_record: the loader's one line, with
    the install command, and no result file."""
    out = tmp_path / "weights.json"
    before = _listing(tmp_path)
    done = subprocess.run(
        [sys.executable, "-c", WITHOUT_CYBER_RECORD, "--batch", str(record), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode != 0
    lines = done.stderr.strip().splitlines()
    assert lines == [
        f"lattune-tui: {record}: an Apollo cyber record; reading it needs the cyber_record "
        f"package, which is not installed: pip install -e '{ROOT}[apollo]'"
    ]
    assert _listing(tmp_path) == before  # nothing written


def test_a_cut_off_record_imports_its_complete_chunks(record: Path, tmp_path: Path) -> None:
    """A recording cut off has no index (written last): its complete 20 s chunks are read."""
    cut = tmp_path / "cut.record"
    cut.write_bytes(record.read_bytes()[: record.stat().st_size * 3 // 4])
    pieces = load(cut, settings=AT_100_HZ)
    assert len(pieces) == 1
    assert 19.5 < pieces[0].t[-1] <= 20.0  # the first chunk of two, complete
    assert "its index is unreadable" in "\n".join(pieces[0].notes)


def test_a_record_head_on_other_bytes_is_refused(record: Path, tmp_path: Path) -> None:
    fake = tmp_path / "fake.record"
    noise = np.random.default_rng(27).integers(0, 256, 100_000, dtype=np.uint8).tobytes()
    fake.write_bytes(record.read_bytes()[: 16 + 2048] + noise)
    assert is_cyber_record(fake)
    _refusal(fake, "not a readable cyber record")


def test_a_damaged_chunk_is_refused(record: Path, tmp_path: Path) -> None:
    data = bytearray(record.read_bytes())
    middle = len(data) // 3
    data[middle : middle + 64] = b"\xff" * 64
    damaged = tmp_path / "damaged.record"
    damaged.write_bytes(bytes(data))
    _refusal(damaged, "the record is damaged")


# --------------------------------------------------------------------------- confs in and out


@pytest.fixture(scope="module")
def apollo(shared_data: Path) -> Path:
    return shared_data / "apollo"


@pytest.fixture(scope="module")
def shipped(apollo: Path) -> Path:
    return apollo / "control_conf.pb.txt"


def _lateral_section(text: str) -> str:
    """The text inside ``lat_controller_conf { … }``, one level less indented: the section alone."""
    start = text.index("lat_controller_conf {\n") + len("lat_controller_conf {\n")
    body = text[start : text.index("\n}\n", start) + 1]
    return "".join(line.removeprefix("  ") for line in body.splitlines(keepends=True))


def _schedule(gain) -> list[tuple[float, float]]:
    return [(point.speed, point.ratio) for point in gain.scheduler]


def test_the_shipped_confs_read_as_apollos_messages(apollo: Path, shipped: Path) -> None:
    conf = read_control_conf(shipped)
    assert isinstance(conf, ControlConf)
    lat = lateral_conf(conf)
    assert list(lat.matrix_q) == [0.05, 0.0, 1.0, 0.0]
    assert (lat.ts, lat.cf, lat.mass_fl, lat.max_iteration, lat.eps) == (
        0.01, 155494.663, 520, 150, 0.01
    )  # fmt: skip
    assert _schedule(lat.lat_err_gain_scheduler) == [
        (4.0, 1.0), (8.0, 0.6), (12.0, 0.2), (20.0, 0.1), (25.0, 0.05)
    ]  # fmt: skip
    assert _schedule(lat.heading_err_gain_scheduler) == [
        (4.0, 1.0), (8.0, 0.6), (12.0, 0.4), (20.0, 0.2), (25.0, 0.1)
    ]  # fmt: skip
    assert conf.minimum_speed_protection == 0.1 and conf.enable_gain_scheduler
    tests_conf = lateral_conf(read_control_conf(apollo / "testdata/conf/control_conf.pb.txt"))
    assert list(tests_conf.matrix_q) == [0.005, 0.0, 1.0, 0.0]
    assert tests_conf.max_iteration == 100 and tests_conf.enable_steer_mrac_control
    vehicle = read_vehicle_param(apollo / "vehicle_param.pb.txt")
    assert (vehicle.wheel_base, vehicle.steer_ratio, vehicle.max_steer_angle) == (
        2.8448, 16.0, 8.20304748437
    )  # fmt: skip
    assert vehicle.steering_latency_param.dead_time == pytest.approx(0.1)
    assert vehicle.steering_latency_param.rise_time == pytest.approx(0.17)


def test_the_lateral_section_alone_reads_as_itself(shipped: Path, tmp_path: Path) -> None:
    alone = tmp_path / "lat_controller_conf.pb.txt"
    alone.write_text(_lateral_section(shipped.read_text()))
    conf = read_control_conf(alone)
    assert isinstance(conf, LatControllerConf)
    assert conf == read_control_conf(shipped).lat_controller_conf


def test_a_conf_written_back_unchanged_is_the_template(
    apollo: Path, shipped: Path, tmp_path: Path
) -> None:
    """Same fields, order and values: the text after the provenance is the template's."""
    alone = tmp_path / "lat.pb.txt"
    alone.write_text(_lateral_section(shipped.read_text()))
    provenance = {"written by": "lattune 0.1.0", "drive": "a.record\nsha256 0123"}
    for k, template in enumerate((shipped, apollo / "testdata/conf/control_conf.pb.txt", alone)):
        target = write_control_conf(tmp_path / f"out{k}.pb.txt", template, {}, provenance)
        text = target.read_text()
        head = "# written by: lattune 0.1.0\n# drive: a.record sha256 0123\n"
        assert text == head + template.read_text()
        assert read_control_conf(target) == read_control_conf(template)


def test_only_the_named_values_change(shipped: Path, tmp_path: Path) -> None:
    values = {
        "matrix_q[0]": 0.08,
        "matrix_q[2]": 1.3,
        "lat_err_gain_scheduler.scheduler[2].ratio": 0.25,
        "heading_err_gain_scheduler.scheduler[4].ratio": 0.1,  # as it is: no change
        "cf": 150_000,
    }
    target = write_control_conf(tmp_path / "tuned.pb.txt", shipped, values, {"tuner": "lm"})
    expected = read_control_conf(shipped)
    lat = expected.lat_controller_conf
    lat.matrix_q[0], lat.matrix_q[2], lat.cf = 0.08, 1.3, 150_000.0
    lat.lat_err_gain_scheduler.scheduler[2].ratio = 0.25
    assert read_control_conf(target) == expected
    before = shipped.read_text().splitlines()
    after = target.read_text().splitlines()
    assert after[0] == "# tuner: lm"
    changed = [(a, b) for a, b in zip(before, after[1:], strict=True) if a != b]
    assert changed == [
        ("  cf: 155494.663", "  cf: 150000.0  # lattune: was 155494.663"),
        ("  matrix_q: 0.05", "  matrix_q: 0.08  # lattune: was 0.05"),
        ("  matrix_q: 1.0", "  matrix_q: 1.3  # lattune: was 1.0"),
        ("      ratio: 0.2", "      ratio: 0.25  # lattune: was 0.2"),
    ]


def test_a_list_sets_a_repeated_field_and_an_unset_field_is_added(
    apollo: Path, tmp_path: Path
) -> None:
    """Apollo's test conf has no look-ahead stations: the one named goes at its section's end."""
    template = apollo / "testdata/conf/control_conf.pb.txt"
    values = {"matrix_q": [0.01, 0.0, 2.0, 0.0], "lookahead_station": 1.5}
    target = write_control_conf(tmp_path / "tuned.pb.txt", template, values, {})
    expected = read_control_conf(template)
    expected.lat_controller_conf.matrix_q[:] = [0.01, 0.0, 2.0, 0.0]
    expected.lat_controller_conf.lookahead_station = 1.5
    assert read_control_conf(target) == expected
    assert "  }\n  lookahead_station: 1.5\n}\nlon_controller_conf {" in target.read_text()


def _refused(write, match: str, folder: Path) -> None:
    before = _listing(folder)
    with pytest.raises(ConfigError, match=match) as caught:
        write()
    assert "\n" not in str(caught.value)
    assert _listing(folder) == before  # nothing written


def test_a_conf_without_the_lateral_section_is_refused(shipped: Path, tmp_path: Path) -> None:
    text = shipped.read_text()
    start = text.index("lat_controller_conf {\n")
    cut = text[:start] + text[text.index("\n}\n", start) + 3 :]
    bare = tmp_path / "no_lat.pb.txt"
    bare.write_text(cut)
    _refused(lambda: read_control_conf(bare), "no lat_controller_conf section", tmp_path)
    _refused(
        lambda: write_control_conf(tmp_path / "out.pb.txt", bare, {"cf": 1.0}, {}),
        "no lat_controller_conf section",
        tmp_path,
    )


def test_a_conf_field_of_the_wrong_type_is_refused(shipped: Path, tmp_path: Path) -> None:
    text = shipped.read_text().replace("  max_iteration: 150\n", "  max_iteration: 150.5\n")
    bad = tmp_path / "bad.pb.txt"
    bad.write_text(text)
    line = text.splitlines().index("  max_iteration: 150.5") + 1
    _refused(
        lambda: read_control_conf(bad),
        rf"bad.pb.txt: line {line} \('max_iteration: 150.5'\): Couldn't parse integer: 150.5 "
        r"\(read as Apollo's apollo.control.ControlConf\)",
        tmp_path,
    )


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ({"mass_fl": 520.5}, "mass_fl: mass_fl takes an integer, not 520.5"),
        ({"matrix_q[0]": "high"}, "matrix_q takes a number, not 'high'"),
        ({"matrix_q[0]": math.nan}, "matrix_q takes a number, not nan"),
        ({"matrix_q[4]": 1.0}, r"has 4 matrix_q entries here, \[0\] to \[3\]"),
        ({"matrix_q": [1.0, 2.0]}, "has 4 entries, 2 given"),
        ({"matrix_q": [1.0] * 4, "matrix_q[1]": 2.0}, "named twice"),
        ({"matrix_r": 1.0}, "has no field 'matrix_r'"),
        ({"lat_err_gain_scheduler": 1.0}, "is a message: name a number inside it"),
        ({"lat_err_gain_scheduler.scheduler.ratio": 1.0}, r"say which, scheduler\[k\]"),
        ({"cf[0]": 1.0}, r"cf is not repeated, so takes no \[index\]"),
        ({"enable_look_ahead_back_control": 1}, "takes true or false, not 1"),
    ],
)
def test_a_bad_value_writes_nothing(
    shipped: Path, tmp_path: Path, values: dict, match: str
) -> None:
    _refused(
        lambda: write_control_conf(tmp_path / "out.pb.txt", shipped, values, {}), match, tmp_path
    )


def test_an_existing_file_is_kept_unless_overwritten(shipped: Path, tmp_path: Path) -> None:
    target = tmp_path / "out.pb.txt"
    target.write_text("mine\n")
    _refused(lambda: write_control_conf(target, shipped, {}, {}), "exists already", tmp_path)
    assert target.read_text() == "mine\n"
    write_control_conf(target, shipped, {"cf": 1.0}, {}, overwrite=True)
    assert lateral_conf(read_control_conf(target)).cf == 1.0

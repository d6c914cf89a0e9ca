"""Tuning straight from a ROS 2 bag: real rosbag2 files in, the ordinary drive out.

The bags are written by rosbags' rosbag2 writer (QoS metadata and ros2msg schemas
as ``ros2 bag record -s mcap`` writes them) from drives simulated along the real
circuits of ``../shared/data/racetracks``; these tests skip where it is absent.
"""

from __future__ import annotations

import importlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mcap.records import Schema

from lattune_bench.samples import PLANTED_WEIGHTS
from lattune_bench.samples_ros2 import (
    UTM_ORIGIN,
    BagWriter,
    SimulatedDrive,
    simulate,
    track_points,
    write_autoware_bag,
    write_nav2_bag,
)
from lattune_core import TuningProblem, tune
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.errors import DriveLogError
from lattune_core.io import ImportSettings, inspect, load, ros2
from lattune_core.io.import_settings import TRAJECTORY
from lattune_core.io.ros2 import Stitcher, read_reference_csv

SETTINGS = PlannerSettings()


def cost(drives, weights) -> float:
    return sum(closed_loop(d, SETTINGS, weights, backend="fast").cost for d in drives)


@pytest.fixture(scope="module")
def tracks(shared_data: Path) -> Path:
    return shared_data / "racetracks" / "tracks"


@pytest.fixture(scope="module")
def twin(tracks: Path) -> SimulatedDrive:
    return simulate(track_points(tracks / "Monza.csv", 1200.0, 100.0), rate_hz=10, duration_s=30)


@pytest.fixture(scope="module")
def nav2_bag(twin: SimulatedDrive, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_nav2_bag(tmp_path_factory.mktemp("bags") / "nav2", twin)


# --------------------------------------------------------------------------- the twin


def test_twin_bag_imports_to_the_frenet_drive(twin: SimulatedDrive, nav2_bag: Path) -> None:
    (drive,) = load(nav2_bag)
    frenet = twin.frenet
    assert drive.n_samples == frenet.n_samples
    np.testing.assert_array_equal(drive.t, frenet.t)
    np.testing.assert_allclose(drive.s, frenet.s, atol=2e-3)
    np.testing.assert_allclose(drive.d, frenet.d, atol=2e-3)  # a few millimetres
    theta_r = drive.references[0].sample(drive.s)[0]
    twin_theta_r = frenet.references[0].sample(frenet.s)[0]
    np.testing.assert_allclose(drive.theta - theta_r, frenet.theta - twin_theta_r, atol=1e-3)
    np.testing.assert_allclose(drive.kappa, frenet.kappa, atol=1e-6)
    assert cost([drive], P0) == pytest.approx(cost([frenet], P0), rel=0.01)


def test_twin_tunes_to_the_same_cost(twin: SimulatedDrive, nav2_bag: Path) -> None:
    imported = tune(TuningProblem(drives=tuple(load(nav2_bag))), "lm", max_iter=15)
    original = tune(TuningProblem(drives=(twin.frenet,)), "lm", max_iter=15)
    assert imported.cost_final == pytest.approx(original.cost_final, rel=0.01)
    assert imported.cost_final < 0.5 * imported.cost_initial  # the tuning did something


def test_provenance_and_notes(nav2_bag: Path) -> None:
    (drive,) = load(nav2_bag, settings=ImportSettings(rate_hz=5.0))
    meta = drive.metadata
    assert meta["imported_from"] == str(nav2_bag)
    assert len(meta["imported_sha256"]) == 64
    assert meta["import_pose_topic"] == "/odom (nav_msgs/msg/Odometry, 301 messages)"
    assert meta["import_reference"] == "/plan (nav_msgs/msg/Path, 1 message)"
    assert meta["import_rate_hz"] == "5.0"
    assert '"rate_hz": 5.0' in meta["import_settings"]
    assert drive.n_samples == 151  # 10 Hz odometry on a 5 Hz cycle: every other sample
    notes = [note.removeprefix(f"{nav2_bag}: ") for note in drive.notes]
    assert notes[:2] == [
        "pose: /odom (nav_msgs/msg/Odometry, 301 messages), detected by its type",
        "reference: /plan (nav_msgs/msg/Path, 1 message), detected by its type",
    ]
    assert "poses at 10.0 Hz resampled to the planner's 5 Hz: 151 of 301 samples" in notes


def test_the_farthest_pose_counts_those_beyond_the_reference(
    twin: SimulatedDrive, tmp_path: Path
) -> None:
    """A plan covering only the middle of the drive: the poses beyond its ends are left out
    of the drive, and the farthest of them, from the plan's nearer end, is in the provenance."""
    ego = np.array([twin.x[-len(twin.x) // 5], twin.y[-len(twin.y) // 5]])  # 4/5 of the way
    first, last = 40, int(np.hypot(*(twin.points - ego).T).argmin())
    part = replace(twin, points=twin.points[first:last])
    (drive,) = load(write_nav2_bag(tmp_path / "partial", part))
    a, b = part.points[:-1], part.points[1:]  # the plan's chords
    poses = np.column_stack([twin.x, twin.y])[:, None, :]
    t = np.clip(np.einsum("pij,ij->pi", poses - a, b - a) / np.sum((b - a) ** 2, axis=1), 0, 1)
    nearest = a + t[..., None] * (b - a)
    to_plan = np.hypot(*(poses - nearest).transpose(2, 0, 1)).min(axis=1)
    farthest = float(drive.metadata["import_farthest_m"])
    assert farthest > 5 * float(np.abs(drive.d).max())  # far beyond the ends, not along it
    assert farthest == pytest.approx(float(to_plan.max()), abs=0.05)
    notes = " ".join(drive.notes)
    assert "lie before the start of the reference" in notes
    assert "lie past the end of the reference" in notes
    assert f"the farthest pose, left out or not, {farthest:.3f} m" in notes


def test_the_rate_never_upsamples(nav2_bag: Path) -> None:
    (drive,) = load(nav2_bag, settings=ImportSettings(rate_hz=50.0))
    assert drive.n_samples == 301


def test_inspect_lists_topics_and_roles(nav2_bag: Path) -> None:
    info = inspect(nav2_bag)
    assert info.kind == "ros2"
    assert [(t.topic, t.type, t.count) for t in info.topics] == [
        ("/odom", "nav_msgs/msg/Odometry", 301),
        ("/plan", "nav_msgs/msg/Path", 1),
    ]
    assert info.roles == {"pose": "/odom", "reference": "/plan", "steering": None}
    assert info.problems == ()
    assert info.counted == "summary"


def test_inspect_reads_the_summary_only_and_a_cut_off_bag_whole(
    nav2_bag: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A finished bag's topics and counts come from its summary section without a read of
    the data; a bag cut off before its summary is read whole, counting what is there."""
    # inspect() imports the container's reader when called: patched where it is defined
    container = importlib.import_module("lattune_core.io.mcap_container")
    whole = inspect(nav2_bag)

    def no_read(*args, **kwargs):
        raise AssertionError("inspect() read the data section")

    with monkeypatch.context() as patched:
        patched.setattr(container, "scan_log", no_read)
        assert inspect(nav2_bag) == whole
    data = nav2_bag.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    info = inspect(cut)
    assert info.counted == "read" and info.kind == "ros2"
    assert [t.topic for t in info.topics] == ["/odom", "/plan"]
    odom = info.topics[0].count
    assert 0 < odom < 301, odom
    assert info.roles == whole.roles


def write_twin(directory: Path, twin: SimulatedDrive, pose_type: str, wheelbase: float = 0.0):
    """The twin's poses as ``pose_type`` (and, with a wheelbase, its steering angles)."""
    with BagWriter(directory) as bag:
        plan = bag.topic("/plan", "nav_msgs/msg/Path")
        pose = bag.topic("/pose", pose_type)
        steering = bag.topic("/steering", "autoware_vehicle_msgs/msg/SteeringReport")
        bag.write(plan, twin.t_ns[0], bag.path(twin.t_ns[0], twin.points))
        report = bag.types["autoware_vehicle_msgs/msg/SteeringReport"]
        for k, log_ns in enumerate(twin.t_ns.tolist()):
            x, y, yaw = twin.x[k], twin.y[k], twin.yaw[k]
            if pose_type == "geometry_msgs/msg/PoseStamped":
                bag.write(pose, log_ns, bag.pose_stamped(log_ns, x, y, yaw))
            elif pose_type == "geometry_msgs/msg/PoseWithCovarianceStamped":
                bag.write(pose, log_ns, bag.pose_with_covariance(log_ns, x, y, yaw))
            else:
                v, w = twin.v[k], twin.yaw_rate[k]
                bag.write(pose, log_ns, bag.odometry(log_ns, x, y, yaw, v, w))
            angle = np.arctan(twin.frenet.kappa[k] * wheelbase)
            bag.write(
                steering,
                log_ns,
                report(stamp=bag.header(log_ns, "").stamp, steering_tire_angle=angle),
            )
    return bag.file


@pytest.mark.parametrize(
    "pose_type", ["geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped"]
)
def test_poses_without_twist_get_speed_and_yaw_rate_by_differences(
    twin: SimulatedDrive, tmp_path: Path, pose_type: str
) -> None:
    """The only ego-motion topic is a pose (AMCL's /amcl_pose, a GNSS pose): v, ω by differences."""
    bag = write_twin(tmp_path / "pose", twin, pose_type)
    (drive,) = load(bag)
    assert drive.metadata["import_pose_topic"] == f"/pose ({pose_type}, 301 messages)"
    frenet = twin.frenet
    centred = slice(2, -2)  # the first and last 2 poses support the fits only
    assert drive.n_samples == frenet.n_samples - 4
    assert drive.start_time_ns == twin.t_ns[2]
    np.testing.assert_allclose(drive.d, frenet.d[centred], atol=2e-3)
    theta_r = drive.references[0].sample(drive.s)[0]
    twin_theta_r = frenet.references[0].sample(frenet.s)[0]
    np.testing.assert_allclose(
        drive.theta - theta_r, (frenet.theta - twin_theta_r)[centred], atol=1e-3
    )
    np.testing.assert_allclose(drive.v, frenet.v[centred], rtol=2e-3)
    np.testing.assert_allclose(drive.kappa, frenet.kappa[centred], atol=2e-4)


def test_curvature_from_steering(twin: SimulatedDrive, tmp_path: Path) -> None:
    bag = write_twin(tmp_path / "steering", twin, "nav_msgs/msg/Odometry", wheelbase=2.8)
    settings = ImportSettings(curvature="steering", wheelbase=2.8)
    (drive,) = load(bag, settings=settings)
    # float32 angles on the wire: κ to a few 1e-8 1/m
    np.testing.assert_allclose(drive.kappa, twin.frenet.kappa, atol=1e-6)
    assert drive.metadata["import_steering_topic"].startswith("/steering (autoware_vehicle_msgs")
    assert refusal(bag, curvature="steering") == (
        "curvature from steering needs the wheelbase ([import] wheelbase, m)"
    )


def write_jittered(directory: Path, twin: SimulatedDrive, stamps: str = "regular") -> Path:
    """The twin's /odom received 2-45 ms late (log time jitters), its header stamps as asked.

    ``stamps``: ``"regular"`` the measurement times (10 Hz exactly), ``"zero"`` unset
    (a driver that leaves them 0), ``"backwards"`` regular but two of them swapped.
    """
    rng = np.random.default_rng(3)
    delay = rng.integers(2_000_000, 45_000_000, len(twin.t_ns))
    stamp_ns = twin.t_ns.copy()
    if stamps == "backwards":
        stamp_ns[[100, 101]] = stamp_ns[[101, 100]]
    with BagWriter(directory) as bag:
        plan = bag.topic("/plan", "nav_msgs/msg/Path")
        odom = bag.topic("/odom", "nav_msgs/msg/Odometry")
        bag.write(plan, twin.t_ns[0], bag.path(twin.t_ns[0], twin.points))
        for k, log_ns in enumerate((twin.t_ns + delay).tolist()):
            stamp = 0 if stamps == "zero" else int(stamp_ns[k])
            x, y, yaw, v, w = twin.x[k], twin.y[k], twin.yaw[k], twin.v[k], twin.yaw_rate[k]
            bag.write(odom, log_ns, bag.odometry(stamp, x, y, yaw, v, w))
    return bag.file


def test_poses_are_timed_by_their_header_stamp(twin: SimulatedDrive, tmp_path: Path) -> None:
    """The recorder's log time is the receive time; the stamp is when the pose was measured."""
    bag = write_jittered(tmp_path / "jitter", twin)
    (drive,) = load(bag)
    assert drive.metadata["import_time"] == "header.stamp"
    assert not any("log time" in note for note in drive.notes)
    np.testing.assert_array_equal(drive.t, twin.frenet.t)  # 10 Hz exactly, not jittered
    np.testing.assert_allclose(drive.d, twin.frenet.d, atol=2e-3)
    np.testing.assert_allclose(drive.kappa, twin.frenet.kappa, atol=1e-6)


@pytest.mark.parametrize(
    ("stamps", "why"),
    [
        ("zero", "301 of 301 are zero"),
        ("backwards", "they go back in time at 1 message(s), first at message 101 (by 100.000 ms)"),
    ],
)
def test_unusable_header_stamps_fall_back_to_log_time(
    twin: SimulatedDrive, tmp_path: Path, stamps: str, why: str
) -> None:
    bag = write_jittered(tmp_path / stamps, twin, stamps)
    (drive,) = load(bag)
    assert drive.metadata["import_time"] == "log_time"
    assert (
        f"{bag}: poses timed by their log time (when the recorder received them), not their "
        f"header.stamp: {why}"
    ) in drive.notes
    assert np.abs(np.diff(drive.t) - 0.1).max() > 0.01  # the receive times' jitter
    np.testing.assert_allclose(drive.d, twin.frenet.d[: drive.n_samples], atol=2e-3)


def test_the_summary_spares_a_read_and_never_decides(
    nav2_bag: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Roles from the summary section: one read. No summary, or a stale one naming a wrong
    type: read as the data section says, to the very same drive."""
    reads: list[list[str]] = []
    scan_log = ros2.importer.scan_log

    def counted(path, sinks, *args, **kwargs):
        reads.append(sorted(sinks))
        return scan_log(path, sinks, *args, **kwargs)

    monkeypatch.setattr(ros2.importer, "scan_log", counted)
    (drive,) = load(nav2_bag)
    assert reads == [["/odom", "/plan"]]
    hint = ros2.importer.summary_hint(nav2_bag)
    assert hint is not None
    odom = next(c for c in hint.channels.values() if c.topic == "/odom")
    text, _ = BagWriter(nav2_bag.parent / "unused").store.generate_msgdef(
        "geometry_msgs/msg/PoseStamped", ros_version=2
    )
    pose_stamped = Schema(
        id=odom.schema_id,
        name="geometry_msgs/msg/PoseStamped",
        encoding="ros2msg",
        data=text.encode(),
    )
    stale = replace(hint, schemas=hint.schemas | {odom.schema_id: pose_stamped})
    for given, expected in ((None, [[], ["/odom", "/plan"]]), (stale, None)):
        reads.clear()
        monkeypatch.setattr(ros2.importer, "summary_hint", lambda *args, given=given: given)
        (again,) = load(nav2_bag)
        if expected is not None:
            assert reads == expected
        else:  # the stale type fails to decode, or decodes and is then found wrong
            assert reads[0] == ["/odom", "/plan"] and reads[-2:] == [[], ["/odom", "/plan"]]
        assert again.notes == drive.notes and again.metadata == drive.metadata
        for name in ("t", "s", "v", "d", "theta", "kappa"):
            np.testing.assert_array_equal(getattr(again, name), getattr(drive, name))


def test_progress_is_reported_up_to_one(nav2_bag: Path) -> None:
    seen: list[float] = []
    load(nav2_bag, progress=seen.append)
    assert seen[-1] == 1.0 and seen == sorted(seen) and len(seen) > 3


# --------------------------------------------------------------------------- Autoware style


def test_autoware_bag_tunes_to_the_planted_cost(
    tracks: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """Snapshots at 10 Hz, odometry at 30 Hz with GNSS/INS noise, UTM-sized coordinates."""
    points = track_points(tracks / "Silverstone.csv", 1000.0)
    drive = simulate(points, rate_hz=10, duration_s=30, origin=UTM_ORIGIN, start_offset=1.0)
    bag = write_autoware_bag(tmp_path_factory.mktemp("bags") / "autoware", drive)
    drives = load(bag)
    notes = [note.removeprefix(f"{bag}: ") for note in drives[0].notes]
    assert "reference: 301 snapshots stitched into one path" in notes
    assert "poses at 30.0 Hz resampled to the planner's 10 Hz: 301 of 901 samples" in notes
    planted = cost(drives, PLANTED_WEIGHTS)
    assert cost(drives, P0) > 2 * planted  # p₀ is far off, so reaching it means something
    result = tune(TuningProblem(drives=tuple(drives)), "lm", max_iter=30)
    assert result.cost_final <= 1.05 * planted


def test_older_autoware_auto_trajectory(twin: SimulatedDrive, tmp_path: Path) -> None:
    """autoware_auto_planning_msgs, republished every second from 20 m behind the ego."""
    with BagWriter(tmp_path / "auto") as bag:
        odom = bag.topic("/localization/kinematic_state", "nav_msgs/msg/Odometry")
        plan = bag.topic("/trajectory", "autoware_auto_planning_msgs/msg/Trajectory")
        g = twin.geometry
        for k, log_ns in enumerate(twin.t_ns.tolist()):
            if k % 10 == 0:
                along = np.arange(max(twin.frenet.s[k] - 20.0, 0.0), g.length, 2.0)[:200]
                xy = np.column_stack([np.interp(along, g.s, g.x), np.interp(along, g.s, g.y)])
                snapshot = bag.trajectory(
                    log_ns, xy + g.origin, 20.0, package="autoware_auto_planning_msgs"
                )
                bag.write(plan, log_ns, snapshot)
            message = bag.odometry(
                log_ns, twin.x[k], twin.y[k], twin.yaw[k], twin.v[k], twin.yaw_rate[k]
            )
            bag.write(odom, log_ns, message)
    (drive,) = load(bag.file)
    assert drive.metadata["import_reference"].startswith(
        "/trajectory (autoware_auto_planning_msgs/msg/Trajectory, 31 messages)"
    )
    np.testing.assert_allclose(drive.d, twin.frenet.d[: drive.n_samples], atol=0.01)


def test_a_trajectory_republished_unchanged_is_not_decoded_again(
    twin: SimulatedDrive, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A snapshot sent again with only a new stamp is counted, not decoded: the same drive."""
    xy = twin.points[:300]
    with BagWriter(tmp_path / "again") as bag:
        odom = bag.topic("/odom", "nav_msgs/msg/Odometry")
        plan = bag.topic("/trajectory", TRAJECTORY)
        for k, log_ns in enumerate(twin.t_ns.tolist()):
            if k % 10 == 0:  # every second; a new one (a point shorter) every 10 s
                bag.write(plan, log_ns, bag.trajectory(log_ns, xy[k // 100 :], 20.0))
            message = bag.odometry(
                log_ns, twin.x[k], twin.y[k], twin.yaw[k], twin.v[k], twin.yaw_rate[k]
            )
            bag.write(odom, log_ns, message)
    decoded: list[str] = []
    decode = ros2._Decoder.__call__

    def counting(self: ros2._Decoder, log_time: int, data: bytes):
        decoded.append(self.type)
        return decode(self, log_time, data)

    monkeypatch.setattr(ros2._Decoder, "__call__", counting)
    (drive,) = load(bag.file)
    assert decoded.count(TRAJECTORY) == 4  # at 0, 10, 20 and 30 s
    assert any("31 snapshots stitched" in note for note in drive.notes)
    monkeypatch.setattr(ros2._Decoder, "after_header", lambda self, data: None)
    decoded.clear()
    (every,) = load(bag.file)
    assert decoded.count(TRAJECTORY) == 31
    assert drive.notes == every.notes
    for name in ("t", "s", "v", "d", "theta", "kappa"):
        np.testing.assert_array_equal(getattr(drive, name), getattr(every, name))


# --------------------------------------------------------------------------- s never jumps


def test_closed_track_overlapping_its_start(
    tracks: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """The centre line goes once round Monza and 300 m on; the drive crosses the start."""
    loop = np.loadtxt(tracks / "Monza.csv", delimiter=",", usecols=(0, 1))
    lap = float(np.hypot(*np.diff(np.vstack([loop, loop[:1]]), axis=0).T).sum())
    points = track_points(tracks / "Monza.csv", lap + 300.0)
    drive = simulate(points, rate_hz=10, duration_s=20, start_s=lap - 200.0)
    bag = write_nav2_bag(tmp_path_factory.mktemp("bags") / "overlap", drive)
    (imported,) = load(bag)
    assert np.all(np.diff(imported.s) > 0)
    assert imported.s[0] > lap - 201 and imported.s[-1] > lap + 100
    np.testing.assert_allclose(imported.s, drive.frenet.s, atol=2e-3)


def test_route_crossing_itself(tmp_path_factory: pytest.TempPathFactory) -> None:
    phi = np.linspace(0.0, 2 * np.pi, 600)
    points = np.column_stack([150 * np.sin(phi), 90 * np.sin(2 * phi)])  # a figure eight
    drive = simulate(points, rate_hz=10, duration_s=30, origin=UTM_ORIGIN)
    bag = write_nav2_bag(tmp_path_factory.mktemp("bags") / "eight", drive)
    (imported,) = load(bag)
    assert np.all(np.diff(imported.s) > 0)
    np.testing.assert_allclose(imported.s, drive.frenet.s, atol=2e-3)
    np.testing.assert_allclose(imported.d, drive.frenet.d, atol=2e-3)


def write_replanning(directory: Path, twin: SimulatedDrive, again: str = "") -> Path:
    """A Nav2 planner replanning /plan at 1 Hz: 150 m of the road from the ego's last point.

    ``again``: every plan is also republished unchanged half a second later, with
    the top header's stamp new (``"header"``) or every stamp new (``"stamps"``).
    """
    points = twin.points
    with BagWriter(directory) as bag:
        odom = bag.topic("/odom", "nav_msgs/msg/Odometry")
        plan = bag.topic("/plan", "nav_msgs/msg/Path")
        for k, log_ns in enumerate(twin.t_ns.tolist()):
            message = bag.odometry(
                log_ns, twin.x[k], twin.y[k], twin.yaw[k], twin.v[k], twin.yaw_rate[k]
            )
            bag.write(odom, log_ns, message)
            if k % 10 == 0:
                near = np.hypot(points[:, 0] - twin.x[k], points[:, 1] - twin.y[k])
                first = int(np.argmin(near)) - 1  # the road's point behind the ego
                xy = points[max(first, 0) : first + 31]
                bag.write(plan, log_ns + 1, bag.path(log_ns, xy))
            elif k % 10 == 5 and again:
                sent = bag.path(log_ns - 500_000_000 if again == "header" else log_ns, xy)
                sent = type(sent)(header=bag.header(log_ns, "map"), poses=sent.poses)
                bag.write(plan, log_ns + 1, sent)
    return bag.file


def test_a_replanned_path_is_stitched_into_one_reference(
    twin: SimulatedDrive, tmp_path: Path
) -> None:
    """Each plan covers 150 m of a 600 m drive; together they are the road the twin drove."""
    bag = write_replanning(tmp_path / "replan", twin)
    (drive,) = load(bag)
    notes = [note.removeprefix(f"{bag}: ") for note in drive.notes]
    assert "reference: 31 snapshots stitched into one path" in notes
    assert drive.n_samples == twin.frenet.n_samples
    assert np.all(np.diff(drive.s) > 0)
    np.testing.assert_allclose(np.diff(drive.s), np.diff(twin.frenet.s), atol=1e-3)
    np.testing.assert_allclose(drive.s, twin.frenet.s, atol=2e-3)
    np.testing.assert_allclose(drive.d, twin.frenet.d, atol=2e-3)
    theta_r = drive.references[0].sample(drive.s)[0]
    twin_theta_r = twin.frenet.references[0].sample(twin.frenet.s)[0]
    np.testing.assert_allclose(drive.theta - theta_r, twin.frenet.theta - twin_theta_r, atol=1e-3)
    np.testing.assert_allclose(drive.kappa, twin.frenet.kappa, atol=1e-6)


@pytest.mark.parametrize("again", ["header", "stamps"])
def test_a_path_republished_unchanged_changes_nothing(
    twin: SimulatedDrive, tmp_path: Path, again: str
) -> None:
    """The same plan sent again (a new header, or new stamps throughout): the same drive."""
    (once,) = load(write_replanning(tmp_path / "once", twin))
    bag = write_replanning(tmp_path / "twice", twin, again)
    (twice,) = load(bag)
    assert any("61 snapshots stitched" in note for note in twice.notes)
    for name in ("t", "s", "v", "d", "theta", "kappa"):
        np.testing.assert_array_equal(getattr(twice, name), getattr(once, name))
    np.testing.assert_array_equal(twice.references[0].s, once.references[0].s)
    np.testing.assert_array_equal(twice.references[0].kappa, once.references[0].kappa)


def test_stitched_snapshots_follow_the_latest() -> None:
    stitcher = Stitcher()
    line = np.column_stack([np.arange(0.0, 50.0), np.zeros(50)])
    stitcher.add(line, None)
    # A replanned snapshot 0.5 m to the left from x = 19 on; the ego is at x = 20.
    stitcher.add(line[19:] + np.array([0.0, 0.5]), (20.0, 0.0))
    path = stitcher.path()
    assert np.all(np.diff(path[:, 0]) > 0)
    np.testing.assert_array_equal(path[:21, 1], 0.0)
    np.testing.assert_array_equal(path[21:, 1], 0.5)
    stitcher.add(line[19:] + np.array([0.0, 0.5]), (21.0, 0.0))  # republished unchanged
    np.testing.assert_array_equal(stitcher.path(), path)


def test_stitching_a_plan_that_loops_back_past_the_ego() -> None:
    """A plan round a loop passes the ego twice: it is cut where the ego is, not a lap on."""
    phi = np.arange(0.0, 2 * np.pi + 0.3, 0.05)
    r = 20.0 - 0.1 * phi  # a spiral: the second pass runs 0.6 m inside the first
    loop = np.column_stack([r * np.sin(phi), 20 - r * np.cos(phi)])  # starts at (0, 0)
    stitcher = Stitcher()
    stitcher.add(loop, None)
    # The ego 3 m on, 0.8 m left: nearer the second pass (0.24 m) than the first (0.56 m).
    stitcher.add(loop[3:] + np.array([0.0, 0.6]), (3.0, 0.8))
    path = stitcher.path()
    steps = np.hypot(*np.diff(path, axis=0).T)
    assert steps.max() < 1.1 and len(path) < len(loop) + 2  # one lap, no jump back
    np.testing.assert_array_equal(path[:4], loop[:4])


def test_stitching_short_and_stale_snapshots() -> None:
    """A one-point plan, and a plan wholly behind the ego: kept in order, nothing breaks."""
    line = np.column_stack([np.arange(0.0, 50.0), np.zeros(50)])
    stitcher = Stitcher()
    stitcher.add(line[:30], None)
    stitcher.add(line[5:15], (20.0, 0.0))  # late: all of it behind the ego at x = 20
    stitcher.add(line[40:41], (22.0, 0.0))  # one point ahead
    stitcher.add(line[41:], (25.0, 0.0))
    path = stitcher.path()
    assert stitcher.snapshots == 4
    np.testing.assert_array_equal(path[:, 0], np.r_[0:21, 40:50])
    assert np.all(np.diff(path[:, 0]) > 0)


# --------------------------------------------------------------------------- bad input


def refusal(path: Path, **settings: object) -> str:
    with pytest.raises(DriveLogError) as info:
        load(path, settings=ImportSettings(**settings))  # type: ignore[arg-type]
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    return message.removeprefix(f"{path}: ")


@pytest.fixture(scope="module")
def bad_bags(twin: SimulatedDrive, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("bad")
    bags = {}
    with BagWriter(out / "far") as bag:  # a straight plan in 'map', poses 480 m off in 'odom'
        plan = bag.topic("/plan", "nav_msgs/msg/Path")
        odom = bag.topic("/odom", "nav_msgs/msg/Odometry")
        line = np.column_stack([np.arange(0.0, 500.0, 5.0), np.zeros(100)])
        bag.write(plan, twin.t_ns[0], bag.path(twin.t_ns[0], line))
        for k, log_ns in enumerate(twin.t_ns[:50].tolist()):
            bag.write(odom, log_ns, bag.odometry(log_ns, 10 + 1.5 * k, 480.0, 0.0, 15, 0, "odom"))
    bags["far"] = bag.file
    short = replace(twin, t_ns=twin.t_ns[:20], x=twin.x[:20], y=twin.y[:20])
    for name in ("odom_only", "plan_only", "two_odom", "degenerate", "garbage", "idl"):
        with BagWriter(out / name) as bag:
            odom = bag.topic("/odom", "nav_msgs/msg/Odometry") if name != "plan_only" else None
            if name == "two_odom":
                second = bag.topic("/odom_ekf", "nav_msgs/msg/Odometry")
            if name in ("plan_only", "degenerate", "garbage", "idl"):
                plan = bag.topic("/plan", "nav_msgs/msg/Path")
                xy = short.points[:50] if name != "degenerate" else np.ones((40, 2))
                bag.write(plan, short.t_ns[0], bag.path(short.t_ns[0], xy))
            if name == "idl":
                broken = bag.writer.add_connection(
                    "/pose",
                    "geometry_msgs/msg/PoseStamped",
                    msgdef="=" * 80 + "\nIDL: x\nstruct {",
                    rihs01="RIHS01_" + "0" * 64,
                )
                bag.raw(broken, short.t_ns[0], b"\x00\x01\x00\x00")
            for k, log_ns in enumerate(short.t_ns.tolist()):
                if odom is not None and name != "garbage":
                    message = bag.odometry(log_ns, short.x[k], short.y[k], short.yaw[k], 15.0, 0.0)
                    bag.write(odom, log_ns, message)
                    if name == "two_odom":
                        bag.write(second, log_ns, message)
                elif odom is not None:
                    bag.raw(odom, log_ns, b"\x00\x01\x00\x00\xff")
        bags[name] = bag.file
    return bags


def test_no_reference(bad_bags: dict[str, Path]) -> None:
    assert refusal(bad_bags["odom_only"]) == (
        "no reference path: looked for nav_msgs/msg/Path, autoware_planning_msgs/msg/Trajectory "
        "or autoware_auto_planning_msgs/msg/Trajectory; give the reference as a CSV of map "
        "points with --reference FILE.csv"
    )


def test_no_pose(bad_bags: dict[str, Path]) -> None:
    assert refusal(bad_bags["plan_only"]) == (
        "no pose topic: looked for nav_msgs/msg/Odometry, geometry_msgs/msg/PoseStamped or "
        "geometry_msgs/msg/PoseWithCovarianceStamped (it has /plan (nav_msgs/msg/Path, "
        "1 message))"
    )


def test_ambiguous_pose(bad_bags: dict[str, Path]) -> None:
    assert refusal(bad_bags["two_odom"], reference_csv="unused.csv") == (
        "2 pose topics of equal rank: /odom (nav_msgs/msg/Odometry, 20 messages), /odom_ekf "
        "(nav_msgs/msg/Odometry, 20 messages); pick one with --pose-topic T"
    )


def test_far_from_the_reference(bad_bags: dict[str, Path]) -> None:
    assert refusal(bad_bags["far"]) == (
        "the poses are 480 m from the reference: different frames? (poses in 'odom', "
        "reference in 'map')"
    )


def test_degenerate_reference(bad_bags: dict[str, Path]) -> None:
    assert refusal(bad_bags["degenerate"]) == (
        "the reference path has 1 distinct point(s) of 40; a reference needs at least 3"
    )


def test_wrong_type_and_missing_topic(bad_bags: dict[str, Path]) -> None:
    assert refusal(bad_bags["degenerate"], pose_topic="/plan") == (
        "--pose-topic /plan: its type nav_msgs/msg/Path is no pose type (nav_msgs/msg/Odometry, "
        "geometry_msgs/msg/PoseStamped or geometry_msgs/msg/PoseWithCovarianceStamped)"
    )
    assert refusal(bad_bags["degenerate"], reference_topic="/path") == (
        "--reference-topic /path: no such topic (it has /odom (nav_msgs/msg/Odometry, "
        "20 messages), /plan (nav_msgs/msg/Path, 1 message))"
    )


def test_message_that_does_not_decode(bad_bags: dict[str, Path]) -> None:
    message = refusal(bad_bags["garbage"])
    assert message.startswith(
        "topic /odom, message 0 (log_time 1700000000000000000 ns): does not decode as "
        "nav_msgs/msg/Odometry ("
    ), message


def test_idl_schema_the_decoder_cannot_read(bad_bags: dict[str, Path]) -> None:
    message = refusal(bad_bags["idl"], pose_topic="/pose")
    assert message.startswith(
        "topic /pose: the IDL schema of geometry_msgs/msg/PoseStamped cannot be read by the "
        "decoder ("
    ), message


def test_third_party_bags_are_refused_cleanly(shared_data: Path) -> None:
    files = sorted((shared_data / "rosbag2-mcap").glob("*.mcap"))
    files += sorted((shared_data / "mcap-conformance").glob("*/*.mcap"))
    assert len(files) == 7 + 416
    for path in files:
        with pytest.raises(DriveLogError) as info:
            load(path)
        message = str(info.value)
        assert message.startswith(f"{path}: ") and "\n" not in message, message
    talker = shared_data / "rosbag2-mcap" / "talker.mcap"
    assert refusal(talker).startswith("no pose topic: looked for nav_msgs/msg/Odometry")


def test_real_nav2_bag_without_reference(shared_data: Path) -> None:
    bag = shared_data / "ros2-real" / "nav2_turtlebot.mcap"
    assert refusal(bag).startswith("no reference path: looked for nav_msgs/msg/Path")


def test_real_nav2_bag_with_a_reference_csv(shared_data: Path, tmp_path: Path) -> None:
    """The TurtleBot's own /amcl_pose track, every 0.5 m, as its reference CSV."""
    bag = shared_data / "ros2-real" / "nav2_turtlebot.mcap"
    odom = load_odometry_track(bag)
    csv = tmp_path / "route.csv"
    csv.write_text(
        "# the route, map frame\nx,y,speed\n" + "".join(f"{x},{y},0.5\n" for x, y in odom)
    )
    drives = load(bag, settings=ImportSettings(reference_csv=str(csv), min_speed=0.1))
    assert drives and all(d.n_samples >= 2 for d in drives)
    for drive in drives:  # slow, turning on the spot at times, but s never jumps
        assert np.abs(np.diff(drive.s)).max() < 0.5
        assert np.abs(drive.d).max() < 0.5
    assert drives[0].metadata["import_reference"] == str(csv)


def test_poses_decoded_as_columns_are_the_one_by_one_import(
    shared_data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The real TurtleBot bag's /odom decoded in batches as columns imports the very drive
    its messages decoded one by one give (to 1e-12; the headings by NumPy's atan2)."""
    from lattune_core.io.ros2.decode import _Reading

    bag = shared_data / "ros2-real" / "nav2_turtlebot.mcap"
    csv = tmp_path / "route.csv"
    csv.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in load_odometry_track(bag)))
    settings = ImportSettings(reference_csv=str(csv), min_speed=0.1)
    batched = []
    columns = _Reading.columns

    def counted(self, datas):
        out = columns(self, datas)
        batched.append(out is not None)
        return out

    monkeypatch.setattr(_Reading, "columns", counted)
    drives = load(bag, settings=settings)
    assert sum(batched) >= 2  # all but the first batch as columns
    monkeypatch.setattr(_Reading, "columns", lambda self, datas: None)
    alone = load(bag, settings=settings)
    assert len(drives) == len(alone) > 1
    for drive, one in zip(drives, alone, strict=True):
        assert drive.notes == one.notes and drive.n_samples == one.n_samples
        for name in ("t", "s", "v", "d", "theta", "kappa"):
            np.testing.assert_allclose(getattr(drive, name), getattr(one, name), rtol=0, atol=1e-12)


def load_odometry_track(bag: Path) -> np.ndarray:
    """The /odom positions of a bag every 0.5 m, through the importer's own decoding."""
    from lattune_core.io.mcap_container import scan_file
    from lattune_core.io.ros2 import _Decoder, _Poses

    first = scan_file(bag, {})
    channel = next(c for c in first.channels.values() if c.topic == "/odom")
    poses = _Poses(_Decoder(str(bag), "/odom", first.schemas[channel.schema_id]))
    scan_file(bag, {"/odom": poses})
    _, _, x, y, *_ = poses.arrays()
    xy = np.column_stack([x, y])
    step = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return xy[np.unique(np.searchsorted(step, np.arange(0.0, step[-1], 0.5)))]


def test_reference_csv_format(tmp_path: Path) -> None:
    path = tmp_path / "ref.csv"
    path.write_text("# centre line\n# x_m,y_m\n1.5,2.5,9\n3.0,4.0,9\n\n5,6,9\n")
    np.testing.assert_array_equal(read_reference_csv(path), [[1.5, 2.5], [3.0, 4.0], [5, 6]])
    path.write_text("id,y_m,x_m\n0,1,2\n1,3,4\n")
    np.testing.assert_array_equal(read_reference_csv(path), [[2, 1], [4, 3]])
    path.write_text("a,b\n0,1\n")
    with pytest.raises(DriveLogError, match=r"line 1: the header names no x and y columns"):
        read_reference_csv(path)
    path.write_text("1,2\n3,oops\n")
    with pytest.raises(DriveLogError, match=r"ref.csv: line 2: column 2 holds oops, not a number"):
        read_reference_csv(path)


def test_fixture_bags_are_real_rosbag2_and_reproducible(
    twin: SimulatedDrive, nav2_bag: Path, tmp_path: Path
) -> None:
    from lattune_core.io.mcap_container import scan_file

    scan = scan_file(nav2_bag, {})
    assert scan.profile == "ros2"
    assert {s.encoding for s in scan.schemas.values()} == {"ros2msg"}
    assert all("offered_qos_profiles" in c.metadata for c in scan.channels.values())
    assert (nav2_bag.parent / "metadata.yaml").is_file()
    again = write_nav2_bag(tmp_path / "nav2", twin)
    assert again.read_bytes() == nav2_bag.read_bytes()

"""Noisy recordings imported robustly: a grid planner's staircase, 50 Hz poses with noise.

One human-like drive (the preview driver of ``lattune_bench.samples``, 60 s on a
road of arcs and clothoids, with a production sensor's slow error) is written as
three real rosbag2 bags with rosbags: Nav2 style (``/odom`` at 10 Hz and a clean
``/plan``), with the plan of a grid planner on a 5 cm costmap, and with AMCL-style
poses at 50 Hz (1 cm and 0.1° of white noise, no twist). Each is compared with
the drive's lattune-layout twin on the road's exact reference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lattune_bench.samples import PreviewDriver, random_road
from lattune_bench.samples_ros2 import (
    START_NS,
    BagWriter,
    RecordedDrive,
    grid_plan,
    recorded_drive,
    write_noisy_pose_bag,
    write_twin_odometry_bag,
)
from lattune_core import TuningProblem, tune
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.errors import DriveLogError
from lattune_core.io import ImportSettings, load

SETTINGS = PlannerSettings()
TUNING = {"max_iter": 30}


def cost(drives, weights) -> float:
    return sum(closed_loop(d, SETTINGS, weights, backend="fast").cost for d in drives)


@pytest.fixture(scope="module")
def drive() -> RecordedDrive:
    road = random_road(np.random.default_rng(17), 1600.0)
    return recorded_drive(
        road, duration_s=60.0, driver=PreviewDriver(start_offset=1.0, merge_time=3.0)
    )


@pytest.fixture(scope="module")
def twin_tuned(drive: RecordedDrive):
    return tune(TuningProblem(drives=(drive.twin,)), "lm", **TUNING)


@pytest.fixture(scope="module")
def bags(drive: RecordedDrive, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("noisy")
    return {
        "clean": write_twin_odometry_bag(out / "clean", drive, drive.points(1.0)),
        "grid": write_twin_odometry_bag(out / "grid", drive, grid_plan(drive)),
        "poses": write_noisy_pose_bag(out / "poses", drive),
    }


def notes_of(bag: Path, drive) -> list[str]:
    return [note.removeprefix(f"{bag}: ") for note in drive.notes]


def test_the_clean_bag_costs_what_its_twin_does_at_the_tuned_weights(
    drive: RecordedDrive, twin_tuned, bags: dict[str, Path]
) -> None:
    (imported,) = load(bags["clean"])
    assert np.all(np.diff(imported.s) >= 0)
    twin = drive.twin
    assert twin_tuned.cost_final < 0.7 * cost([twin], P0)  # the weights matter on this drive
    assert cost([imported], P0) == pytest.approx(cost([twin], P0), rel=0.005)
    assert cost([imported], twin_tuned.weights) == pytest.approx(twin_tuned.cost_final, rel=0.02)
    assert (
        "reference: 1650 points (1.00 m apart) fitted by a smoothing spline (cross-validation)"
        in " ".join(notes_of(bags["clean"], imported))
    )


@pytest.mark.parametrize("name", ["grid", "poses"])
def test_a_noisy_bag_tunes_to_the_twins_cost(
    drive: RecordedDrive, twin_tuned, bags: dict[str, Path], name: str
) -> None:
    """J at the start weights within 5 % of the twin's; the weights tuned on the bag within 5 %
    of the twin's own tuned cost, evaluated on the twin."""
    imported = load(bags[name])
    assert len(imported) == 1 and np.all(np.diff(imported[0].s) >= 0)
    twin = drive.twin
    assert cost(imported, P0) == pytest.approx(cost([twin], P0), rel=0.05)
    tuned = tune(TuningProblem(drives=tuple(imported)), "lm", **TUNING)
    assert cost([twin], tuned.weights) == pytest.approx(twin_tuned.cost_final, rel=0.05)


@pytest.mark.slow
def test_a_short_noisy_pose_recording_tunes_to_its_clean_twins_weights(
    tmp_path: Path,
) -> None:
    """20 s of the same driver: the noisy poses' first sample is where the closed loop starts,
    and a Savitzky–Golay slope at the edge of its window put 2.4e-3 1/m of error on κ₀ there
    (5e-4 inside); those weights scored 17 % above the twin's own tuned cost on the twin."""
    road = random_road(np.random.default_rng(17), 600.0)
    short = recorded_drive(
        road, duration_s=20.0, driver=PreviewDriver(start_offset=1.0, merge_time=3.0)
    )
    (imported,) = load(write_noisy_pose_bag(tmp_path / "poses", short))
    assert imported.t[0] == 0.0 and imported.start_time_ns == short.twin.start_time_ns + 10**8
    assert imported.theta[0] == pytest.approx(short.twin.theta[1], abs=2e-3)
    twin = tune(TuningProblem(drives=(short.twin,)), "lm", **TUNING)
    assert twin.cost_final < 0.3 * twin.cost_initial
    tuned = tune(TuningProblem(drives=(imported,)), "lm", **TUNING)
    assert cost([short.twin], tuned.weights) == pytest.approx(twin.cost_final, rel=0.05)


def test_the_grid_plan_is_averaged_and_smoothed(drive: RecordedDrive, bags: dict[str, Path]):
    plan = grid_plan(drive)
    steps = np.hypot(*np.diff(plan, axis=0).T)
    assert steps.max() < 0.08 and np.all(np.round(plan / 0.05) * 0.05 == plan)  # a staircase
    (imported,) = load(bags["grid"])
    notes = notes_of(bags["grid"], imported)
    fitted = next(n for n in notes if "fitted by a smoothing spline" in n)
    assert fitted.startswith(f"reference: {len(plan)} points averaged to ")
    reference = imported.references[0]
    truth = drive.twin.references[0]
    s = np.linspace(20.0, reference.s[-1] - 20.0, 500)  # the spline's ends aside
    offset = float(np.median(imported.s - drive.twin.s))  # where the averaged start lies
    theta, kappa, _ = reference.sample(s)
    true_theta, true_kappa, _ = truth.sample(s - offset)
    assert np.sqrt(np.mean((theta - true_theta) ** 2)) < 2e-3
    assert np.sqrt(np.mean((kappa - true_kappa) ** 2)) < 0.1 * np.sqrt(np.mean(true_kappa**2))


def test_poses_without_twist_note_their_estimated_noise(bags: dict[str, Path]) -> None:
    (imported,) = load(bags["poses"])
    note = next(n for n in notes_of(bags["poses"], imported) if "Savitzky–Golay" in n)
    assert note.startswith(
        "poses without twist: speed, heading and yaw rate by Savitzky–Golay fits (quadratic "
        "over 11 poses, 0.22 s); the poses' noise about them is "
    )
    position, heading = note.split(" is ")[1].split(" and ")
    centimetres, degrees = float(position.split()[0]), float(heading.split("°")[0])
    assert centimetres == pytest.approx(1.0, rel=0.1)  # the 1 cm the bag was written with
    assert degrees == pytest.approx(0.1, rel=0.1)
    assert (
        "poses without twist: the first and last 5 poses support the fits only (a fit at the "
        "edge of its window is several times noisier), so the drive starts 0.10 s after the "
        "first pose" in notes_of(bags["poses"], imported)
    )


def test_a_smoothing_given_as_a_wavelength(bags: dict[str, Path]) -> None:
    (imported,) = load(bags["clean"], settings=ImportSettings(smoothing=10.0))
    assert "fitted by a smoothing spline (10 m wavelength)" in " ".join(imported.notes)


# --------------------------------------------------------------------------- notes, refusals


def straight_bag(
    directory: Path, plan: np.ndarray, poses: np.ndarray, pose_type: str = "nav_msgs/msg/Odometry"
) -> Path:
    """``poses`` (x, y, yaw, v per row) at 10 Hz along ``plan``."""
    with BagWriter(directory) as bag:
        path = bag.topic("/plan", "nav_msgs/msg/Path")
        topic = bag.topic("/pose", pose_type)
        bag.write(path, START_NS, bag.path(START_NS, plan))
        for k, (x, y, yaw, v) in enumerate(poses):
            log_ns = START_NS + k * 100_000_000
            if pose_type == "nav_msgs/msg/Odometry":
                bag.write(topic, log_ns, bag.odometry(log_ns, x, y, yaw, v, 0.0))
            else:
                bag.write(topic, log_ns, bag.pose_stamped(log_ns, x, y, yaw))
    return bag.file


def line(n: int = 200, spacing: float = 1.0) -> np.ndarray:
    return np.column_stack([np.arange(n) * spacing, np.zeros(n)])


def test_a_tangled_reference_is_refused(tmp_path: Path) -> None:
    plan = line()
    plan[1::2, 1] += 2.0  # a zig-zag of 2 m every metre: no road
    poses = [(10.0 + 1.5 * k, 0.0, 0.0, 15.0) for k in range(50)]
    bag = straight_bag(tmp_path / "tangle", plan, poses)
    with pytest.raises(DriveLogError) as refused:
        load(bag, settings=ImportSettings(smoothing=0.1))
    message = str(refused.value)
    assert message.startswith(
        f"{bag}: the reference path cannot be made smooth: after smoothing its curvature is "
        "still beyond 1 1/m (a radius under 1 m) over "
    )
    assert "first at s=" in message and "try a larger [import] smoothing" in message


def test_a_reference_turning_faster_than_a_road_is_noted_with_where(tmp_path: Path) -> None:
    corner = np.vstack([line(60), np.column_stack([np.full(60, 59.0), np.arange(1.0, 61.0)])])
    poses = [(2.0 + 1.0 * k, 0.0, 0.0, 10.0) for k in range(40)]
    bag = straight_bag(tmp_path / "corner", corner, poses)
    (imported, *_) = load(bag)
    notes = " ".join(notes_of(bag, imported))
    assert "reference: its curvature exceeds 0.2 1/m (a radius under 5 m) over " in notes
    assert "first at s=5" in notes and "(map x=5" in notes  # the corner at x = 59 m
    assert "reference: its curvature changes faster than 0.05 1/m² (a road's transition)" in notes


def test_reversing_poses_are_counted_before_the_speed_is_clipped(tmp_path: Path) -> None:
    x = np.concatenate([np.arange(0.0, 30.0, 1.0), 29.0 - np.arange(1.0, 6.0) * 0.3])
    x = np.concatenate([x, x[-1] + np.arange(1.0, 31.0)])  # forward again
    poses = [(px + 5.0, 0.0, 0.0, 0.0) for px in x]
    bag = straight_bag(tmp_path / "reverse", line(), poses, "geometry_msgs/msg/PoseStamped")
    drives = load(bag)
    notes = " ".join(notes_of(bag, drives[0]))
    # at t = 3.0 s of the recording; the drive starts at its third pose (the fits' support)
    assert "pose(s) reversing (v < -0.1 m/s), first at t=2.8" in notes
    assert "s steps back along the reference at " in notes
    assert all(np.all(np.diff(d.s) >= 0) for d in drives)

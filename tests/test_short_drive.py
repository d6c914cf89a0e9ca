"""A short drive whose reference ends within the planner's horizon, as an Autoware bag and in
the lattune layout: both imports keep every sample and give the same closed loop.

The drive is NGSIM-like: 8.3 s at 10 Hz (84 samples) on a straight motorway at 16-20 m/s, a
human-like lane change out of the reference's lane into the one on its left (J about 560 at
p₀, the planner staying in its lane), and the road known only as far as the driver went, so
the reference ends at the last sample and the horizon (6 s, over 100 m) passes its end from
the third second on. The bag records it as Autoware does: odometry at 30 Hz on whole
nanoseconds and trajectory snapshots that stop where the road does.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lattune_bench.samples import PreviewDriver, clothoid_road
from lattune_bench.samples_ros2 import (
    TWIN_HZ,
    RecordedDrive,
    SimulatedDrive,
    recorded_drive,
    write_autoware_bag,
)
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.drive import DriveLog
from lattune_core.io import load, write_drive_log
from lattune_core.io.projection import PathGeometry
from lattune_core.reference import ReferencePath

SETTINGS = PlannerSettings()
DURATION_S = 8.3
LANE_M = 3.5
# Merging into the lane ahead from LANE_M to its right: the lane change, seen from the new lane.
DRIVER = PreviewDriver(start_offset=-LANE_M, merge_time=4.0)


def short_drive(road_end: float, speeds=None) -> RecordedDrive:
    """The lane change relative to the lane it leaves, the road cut at ``road_end`` m (at
    ``speeds``, :func:`~lattune_bench.samples_ros2.recorded_drive`'s)."""
    road = clothoid_road([(400.0, 0.0)])
    keep = road.s < road_end
    road = ReferencePath(
        np.append(road.s[keep], road_end), np.zeros(keep.sum() + 1), np.zeros(keep.sum() + 1)
    )
    ahead = recorded_drive(road, duration_s=DURATION_S, driver=DRIVER, speeds=speeds)
    g = ahead.geometry  # the new lane; the reference is the lane LANE_M to its right
    lane = PathGeometry(
        g.origin,
        g.s,
        g.x + LANE_M * np.sin(g.theta),
        g.y - LANE_M * np.cos(g.theta),
        g.theta,
        g.kappa,
    )
    twin = dataclasses.replace(ahead.twin, d=ahead.twin.d + LANE_M)
    offset = np.array([LANE_M, 0.0, 0.0, 0.0])
    return RecordedDrive(
        lane, twin, ahead.fine_t, ahead.fine_s, ahead.fine_v, ahead.fine_states + offset
    )


@pytest.fixture(scope="module")
def drive() -> RecordedDrive:
    """The drive with the road ending where the driver's last sample is (on the 0.1 m grid
    the road is laid out on, :func:`~lattune_bench.samples_ros2.laid_out`)."""
    return short_drive(np.ceil(10 * short_drive(400.0).twin.s[-1]) / 10)


def both_formats(drive: RecordedDrive, out) -> dict[str, DriveLog]:
    """The drive as a lattune-layout log and as an Autoware bag (clean 30 Hz odometry,
    trajectory snapshots a metre apart), each loaded."""
    write_drive_log(out / "short.mcap", drive.twin)
    t_ns, x, y, yaw, v, yaw_rate = drive.poses(TWIN_HZ)
    recording = SimulatedDrive(
        drive.points(1.0), drive.geometry, drive.twin, t_ns, x, y, yaw, v, yaw_rate
    )
    bag = write_autoware_bag(out / "short_aw", recording, noise=None)
    (layout,) = load(out / "short.mcap")
    bags = load(bag)
    assert len(bags) == 1
    return {"layout": layout, "bag": bags[0]}


@pytest.fixture(scope="module")
def imported(drive: RecordedDrive, tmp_path_factory: pytest.TempPathFactory) -> dict[str, DriveLog]:
    return both_formats(drive, tmp_path_factory.mktemp("short"))


def test_the_reference_ends_at_the_last_sample_within_the_horizon(
    drive: RecordedDrive, imported: dict[str, DriveLog]
) -> None:
    twin = drive.twin
    assert twin.n_samples == 84 and 0 <= twin.references[0].s[-1] - twin.s[-1] < 0.1
    for log in imported.values():
        run = closed_loop(log, SETTINGS, P0, backend="fast")
        reach = log.s + log.v * SETTINGS.ts * SETTINGS.horizon
        first = int(np.flatnonzero(reach > log.references[0].s[-1])[0])
        note = f"horizon runs past the end of the reference from sample {first} "
        assert first < 30 and note in " ".join(run.notes)


def test_the_bag_keeps_the_samples_at_the_ends(imported: dict[str, DriveLog]) -> None:
    """The 30 Hz odometry's last pose falls 300 ns before the 10 Hz grid's last point, and the
    last pose lies where the reference ends: neither is left out, as the layout keeps them."""
    bag, layout = imported["bag"], imported["layout"]
    assert bag.n_samples == layout.n_samples == 84
    np.testing.assert_allclose(bag.t, layout.t, rtol=0, atol=1e-6)
    np.testing.assert_allclose(bag.s, layout.s, rtol=0, atol=1e-5)
    np.testing.assert_allclose(bag.d, layout.d, rtol=0, atol=1e-5)
    assert not any(" lie past the end" in note or "before the start" in note for note in bag.notes)


def test_both_formats_give_the_same_run(imported: dict[str, DriveLog]) -> None:
    """Neither diverges, and J agrees to 1e-6 (the bag lost its last sample, 3.5 m off the
    planner's path, and 2 % of J with it)."""
    runs = {name: closed_loop(log, SETTINGS, P0, backend="fast") for name, log in imported.items()}
    assert all(run.failure is None for run in runs.values())
    assert runs["layout"].cost > 400  # the driver 3.5 m off the planner's lane for seconds
    assert runs["bag"].cost == pytest.approx(runs["layout"].cost, rel=1e-6)
    np.testing.assert_allclose(
        runs["bag"].states[:, 0], runs["layout"].states[:, 0], rtol=0, atol=1e-6
    )


def converted_bag(drive: RecordedDrive, out, jitter: float, seed: int) -> DriveLog:
    """The drive as a converter writes NGSIM's trajectories into an Autoware bag: 10 Hz poses
    with ``jitter`` m of lateral noise (NGSIM's positions scatter by centimetres), the heading
    of each from the position differences to the next and the yaw rate from the differences of
    those headings, the trajectory snapshots on the road; loaded."""
    twin = drive.twin
    d = twin.d + jitter * np.random.default_rng(seed).standard_normal(twin.n_samples)
    psi = np.arctan2(np.diff(d), np.diff(twin.s))
    psi = np.append(psi, psi[-1])  # relative to the straight road
    yaw_rate = np.append(np.diff(psi) / np.diff(twin.t), 0.0)
    poses = dataclasses.replace(
        twin,
        d=d,
        theta=twin.references[0].sample(twin.s)[0] + psi,
        kappa=yaw_rate / twin.v,  # written as the odometry's yaw rate v κ
    )
    t_ns = twin.start_time_ns + np.rint(twin.t * 1e9).astype(np.int64)
    recording = SimulatedDrive(drive.points(1.0), drive.geometry, poses, t_ns, *(np.empty(0),) * 5)
    (bag,) = load(write_autoware_bag(out / "converted", recording, odometry_hz=10.0, noise=None))
    assert abs(poses.kappa[0]) > SETTINGS.x_max[2]  # the first yaw rate's κ: beyond the bound
    return bag


def test_a_yaw_rate_differenced_from_jittery_positions_starts_the_run_on_the_road(
    drive: RecordedDrive, imported: dict[str, DriveLog], tmp_path
) -> None:
    """NGSIM's positions in a bag: 3 cm of jitter differenced twice puts the first sample's yaw
    rate / speed at 0.057 1/m, past the planner's curvature bound, and the run it starts went
    off the road at sample 9 (−7 m), where the lattune layout's drive runs (a real NGSIM
    driver: sample 73, −7.4 m, against J 11 in the layout). The noisy readings are taken
    through their smoothing spline: the run stays on the road and J is the layout's to 1 %."""
    bag = converted_bag(drive, tmp_path, jitter=0.03, seed=3)
    run = closed_loop(bag, SETTINGS, P0, backend="fast")
    assert run.failure is None
    layout = closed_loop(imported["layout"], SETTINGS, P0, backend="fast")
    assert run.cost == pytest.approx(layout.cost, rel=0.01)
    assert abs(bag.kappa[0]) < SETTINGS.x_max[2]
    (note,) = [note for note in bag.notes if "yaw rate / speed is noisy" in note]
    assert "where the re-simulation starts, +0.05" in note
    assert not any("yaw rate / speed is noisy" in note for note in imported["bag"].notes)


def test_a_crawl_past_the_trajectorys_last_point_keeps_its_samples(tmp_path) -> None:
    """A driver slowing from 3 to 1.5 m/s to where the road ends: the snapshots' points, a
    metre apart, stop up to a metre short of it, and the last pose (7 cm past the stitched
    path's last point, its points 25 cm apart) was left out. Within the path's point spacing
    the reference goes on straight, as the planner extends it: every sample is kept and J
    agrees with the layout's."""
    speeds = (3.0, ((2.0, 5.0, 1.5),))
    road_end = np.ceil(10 * short_drive(400.0, speeds).twin.s[-1]) / 10
    logs = both_formats(short_drive(road_end, speeds), tmp_path)
    bag, layout = logs["bag"], logs["layout"]
    assert bag.n_samples == layout.n_samples == 84
    assert bag.references[0].s[-1] >= bag.s[-1] > road_end - 0.2
    (note,) = [note for note in bag.notes if "extended straight" in note]
    assert "1 pose(s) lie up to 0.07 m" in note
    assert not any(" lie past the end" in note for note in bag.notes)
    runs = {name: closed_loop(log, SETTINGS, P0, backend="fast") for name, log in logs.items()}
    assert runs["bag"].cost == pytest.approx(runs["layout"].cost, rel=1e-6)


def test_a_crawl_stitched_denser_than_its_snapshots_keeps_its_last_sample(tmp_path) -> None:
    """At 1.5 m/s throughout (real NGSIM drivers crawl so in a queue), each 10 Hz snapshot is
    cut where the ego is, so the stitched path is a point every 15 cm; the last snapshot's
    points are still a metre apart and stop up to a metre short of the road's end. The last
    pose, 0.2 m past the stitched path's end, was left out by the path's own 0.15 m spacing:
    the snapshots' spacing counts, and the bag keeps the layout's 84 samples and its J."""
    speeds = (1.5, ())
    road_end = np.ceil(10 * short_drive(400.0, speeds).twin.s[-1]) / 10
    logs = both_formats(short_drive(road_end, speeds), tmp_path)
    bag, layout = logs["bag"], logs["layout"]
    assert bag.n_samples == layout.n_samples == 84
    (note,) = [note for note in bag.notes if "extended straight" in note]
    assert "within the 1.00 m its points are apart" in note
    runs = {name: closed_loop(log, SETTINGS, P0, backend="fast") for name, log in logs.items()}
    assert runs["bag"].cost == pytest.approx(runs["layout"].cost, rel=1e-6)

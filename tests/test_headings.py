"""Headings wrapped into ±π are unwrapped on loading; a drive against its reference is refused.

The files are real lattune-layout logs, written with the wrapped or reversed
headings a logger can produce and read back by the loader.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType

from lattune_bench.samples import PLANTED_NOISE, PLANTED_WEIGHTS, clothoid_road, planted_drive
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.errors import DriveLogError
from lattune_core.io import load_drive_log, write_drive_log
from lattune_core.io.write import _write_mcap
from lattune_core.reference import ReferencePath

from conftest import fastest_backend


def wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


@pytest.fixture(scope="module")
def arc_drive():
    """60 s on an R 100 m arc at 12 m/s: the heading turns through 7 rad, past ±π twice."""
    road = clothoid_road([(20.0, 0.0), (20.0, 0.01), (740.0, 0.01)])
    t = np.arange(601) * 0.1
    drive, _ = planted_drive(
        road,
        t,
        (12.0, ()),
        0.3,
        PLANTED_WEIGHTS,
        PLANTED_NOISE,
        np.random.default_rng(3),
        backend=fastest_backend(),
    )
    return drive


def write_unchecked(path: Path, drive) -> None:
    """The drive as a lattune-layout log, without the writer's refusals: what a bad logger makes."""
    columns = {name: getattr(drive, name) for name in ("s", "v", "d", "theta", "kappa")}
    log_ns = drive.start_time_ns + np.rint(drive.t * 1e9).astype(np.int64)
    with path.open("wb") as stream:
        _write_mcap(
            stream,
            log_ns,
            columns,
            drive.references,
            drive.reference_index,
            {},
            CompressionType.NONE,
            1 << 20,
        )


def cost(drive) -> float:
    return closed_loop(drive, PlannerSettings(), P0, backend=fastest_backend()).cost


def test_wrapped_headings_give_the_unwrapped_cost(arc_drive, tmp_path: Path) -> None:
    ref = arc_drive.references[0]
    assert arc_drive.theta.max() > np.pi and ref.theta.max() > 2 * np.pi  # it does wrap
    wrapped = replace(
        arc_drive,
        theta=wrap(arc_drive.theta),
        references=(ReferencePath(ref.s, wrap(ref.theta), ref.kappa),),
    )
    path = tmp_path / "wrapped.mcap"
    write_drive_log(path, wrapped)
    loaded = load_drive_log(path)
    assert cost(loaded) == pytest.approx(cost(arc_drive), rel=1e-9)
    assert np.abs(np.diff(loaded.theta)).max() < 0.1  # continuous
    notes = [note.removeprefix(f"{path}: ") for note in loaded.notes]
    jumps = np.flatnonzero(np.abs(np.diff(wrap(ref.theta))) > np.pi)
    first_jump = int(jumps[0]) + 1
    assert notes[0] == (
        f"channel /lattune/reference, reference 0: theta jumps by about 2π at {jumps.size} "
        "point(s), first "
        f"at s={ref.s[first_jump]:.3f} m (a heading wrapped into ±π): unwrapped"
    )
    assert notes[1].startswith("channel /lattune/vehicle, sample ")
    assert "theta differs from the reference's by whole turns (2π) at" in notes[1]


def test_an_unwrapped_log_is_read_bit_for_bit_without_a_note(arc_drive, tmp_path: Path) -> None:
    path = tmp_path / "plain.mcap"
    write_drive_log(path, arc_drive)
    loaded = load_drive_log(path)
    np.testing.assert_array_equal(loaded.theta, arc_drive.theta)
    np.testing.assert_array_equal(loaded.references[0].theta, arc_drive.references[0].theta)
    assert loaded.notes == ()


def test_a_drive_against_its_reference_is_refused_with_where(arc_drive, tmp_path: Path) -> None:
    theta = arc_drive.theta.copy()
    theta[200:215] += np.pi  # 1.4 s heading the other way
    path = tmp_path / "against.mcap"
    write_unchecked(path, replace(arc_drive, theta=theta))
    with pytest.raises(DriveLogError) as refused:
        load_drive_log(path)
    assert str(refused.value).startswith(
        f"{path}: channel /lattune/vehicle, sample 200 (t=20.000 s, log_time "
    )
    assert "from t=20.000 s to t=21.400 s, samples 200..214" in str(refused.value)
    assert "the vehicle drives against its reference" in str(refused.value)


def test_a_short_heading_spike_is_left_to_the_cost(arc_drive, tmp_path: Path) -> None:
    theta = arc_drive.theta.copy()
    theta[200:205] += np.pi  # 0.4 s: a glitch, not a drive the other way
    path = tmp_path / "spike.mcap"
    write_drive_log(path, replace(arc_drive, theta=theta))
    loaded = load_drive_log(path)
    np.testing.assert_allclose(np.abs(loaded.theta - arc_drive.theta)[200:205], np.pi)
    np.testing.assert_array_equal(loaded.theta[205:], arc_drive.theta[205:])

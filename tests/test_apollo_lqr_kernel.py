"""The compiled Apollo LQR against the NumPy reference: the gains per speed, as
``SolveLQRProblem`` iterates them, and whole closed-loop runs to 1e-9."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from apollo_drives import speed_sweep

from lattune_core.components.apollo_lqr import fast
from lattune_core.components.apollo_lqr import kernels as kn
from lattune_core.components.apollo_lqr.loop import (
    at_samples,
    reference_loop,
    steering_plant,
)
from lattune_core.components.apollo_lqr.reference import LatController
from lattune_core.components.apollo_lqr.settings import LqrSettings
from lattune_core.drive import DriveLog
from lattune_core.reference import ReferencePath


def drive_at_speeds(v: np.ndarray, rate: float = 10.0) -> DriveLog:
    """A straight drive whose recorded speed samples are ``v``."""
    t = np.arange(len(v)) / rate
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    path_s = np.linspace(0.0, s[-1] + 100.0, 50)
    path = ReferencePath(path_s, np.zeros(50), np.zeros(50))
    zeros = np.zeros(len(t))
    return DriveLog(t, s, v, zeros, zeros, zeros, (path,), np.zeros(len(t), dtype=int))


def test_the_gains_are_the_sources_iteration_per_speed() -> None:
    """K and the iteration count at each distinct recorded speed as the reference's
    ``SolveLQRProblem``: at low speed the 150 iterations run out, from about 12 m/s the
    stopping rule fires (|max ΔP| < eps) at a count of its own, which the kernel keeps."""
    settings = LqrSettings()
    speeds = np.concatenate([[0.0, 0.05], np.linspace(0.5, 30.0, 37)])
    inputs = fast.prepare(drive_at_speeds(speeds), settings)
    np.testing.assert_array_equal(inputs.speeds, speeds)
    n = len(speeds)
    k, count = np.empty((n, 4)), np.empty(n, dtype=np.int64)
    q = fast.q_diagonal(inputs, settings)
    none = np.zeros(0, dtype=np.int64)
    dad, dbd = np.empty((n, 0, 4, 4)), np.empty((0, 4))
    kn.gains(
        inputs.ad, inputs.bd, q, 1.0, 0.01, 150, none, dad, dbd, k, np.empty((n, 4, 0)),
        np.empty((n, 4, 0)), count,
    )  # fmt: skip
    expected, counts = [], []
    for v in speeds:
        controller = LatController(settings)
        expected.append(controller.gain(float(v))[0])
        counts.append(controller.iterations)
    assert count.tolist() == counts
    assert min(counts) < 150 == max(counts)
    np.testing.assert_allclose(k, np.array(expected), rtol=1e-12, atol=1e-15)


def assert_same_run(
    drive: DriveLog, settings: LqrSettings, controller: LqrSettings | None = None
) -> None:
    """The kernel's whole run equals the reference's to 1e-9 of each series' range; the
    car is ``settings``' and the controller ``controller``'s (default: the same)."""
    plant = steering_plant(settings)
    inputs = fast.prepare(drive, settings)
    controller = controller or settings
    ran = fast.run(drive, inputs, controller, plant)
    trace = reference_loop(drive, controller, plant, inputs.loop)
    expected = np.column_stack([trace.xi, trace.delta])
    scale = np.abs(expected).max(axis=0)
    assert np.all(np.abs(ran.grid - expected) <= 1e-9 * scale)
    np.testing.assert_allclose(
        fast.at_samples(drive, inputs, ran),
        at_samples(drive, trace, controller, inputs.loop),
        rtol=0,
        atol=1e-9 * np.abs(expected).max(),
    )


def test_a_run_across_the_schedulers_speeds_is_the_references() -> None:
    """From 1 m/s (lead-lag augment below the 3 m/s switch speed, blended out over its
    window) up to 20 m/s (through every scheduler knot but the last, gains that stop by
    eps) and back, along a winding path: 800 control steps."""
    drive = speed_sweep(8.0, 1.0, 20.0)
    inputs = fast.prepare(drive, LqrSettings())
    assert len(inputs.speeds) == len(np.unique(drive.v[:-1]))
    assert_same_run(drive, LqrSettings())


@pytest.mark.parametrize(
    "change",
    [
        {"enable_look_ahead_back_control": False, "enable_gain_scheduler": False},
        {"set_steer_limit": False, "enable_maximum_steer_rate_limit": True},
        {"state_transform_to_com_drive": False, "enable_reverse_leadlag_compensation": False},
        {"max_lateral_acceleration": 0.5, "query_forward_time_point_only": True},
    ],
    ids=["no-look-ahead-no-scheduler", "rate-limit", "rear-axle-no-leadlag", "tight-limit"],
)
def test_the_switches_are_the_references(change: dict) -> None:
    """Each switch of the conf the compiled loop reads, on a drive that stops (the
    steering locks below ``lock_steer_speed``) and starts again."""
    drive = speed_sweep(2.0, 0.0, 6.0, d0=0.8)
    assert_same_run(drive, replace(LqrSettings(), **change))


def test_a_controller_whose_stiffnesses_are_not_the_cars_is_the_references() -> None:
    """Tuned cf, cr are the controller's model (A_d, B_d, kv): the car keeps the conf's."""
    drive = speed_sweep(3.0, 2.0, 12.0)
    car = LqrSettings()
    assert_same_run(drive, car, replace(car, cf=120000.0, cr=180000.0))


def test_a_drive_on_more_paths_is_the_references() -> None:
    """A drive whose reference changes part-way: each tick sees its own path's plane."""
    first = speed_sweep(3.0, 4.0, 8.0)
    path_b = ReferencePath(first.references[0].s, first.references[0].theta + 0.05,
                           first.references[0].kappa)  # fmt: skip
    index = np.where(first.t < 1.5, 0, 1)
    drive = replace(first, references=(first.references[0], path_b), reference_index=index)
    assert_same_run(drive, LqrSettings())


PREVIEW = {"preview_window": 3, "matrix_q": (0.05, 0.0, 1.0, 0.0, 0.02, 0.01, 0.005)}


@pytest.mark.parametrize(
    "change",
    [
        PREVIEW,
        {"enable_navigation_mode_error_filter": True, "mean_filter_window_size": 4},
        {"trajectory_transform_to_com_drive": True},
    ],
    ids=["preview", "error-filter", "trajectory-at-com"],
)
def test_what_the_reference_has_beyond_the_shipped_conf_is_the_references(change: dict) -> None:
    """The preview window (the compound LQR of UpdateMatrixCompound), the navigation-mode
    mean filter on the errors, the trajectory moved to the centre of mass: each on a drive
    through the lead-lag's speeds and the schedulers' first knots."""
    assert_same_run(speed_sweep(3.0, 1.0, 9.0), replace(LqrSettings(), **change))


def test_the_preview_windows_gains_are_the_compound_lqrs() -> None:
    """With a preview window K has 4 + N entries (the preview states' are 0 in the loop):
    the kernel's first four and its counts are the reference's SolveLQRProblem's, and they
    differ from the plain LQR's (the preview states share the input)."""
    settings = replace(LqrSettings(), **PREVIEW)
    speeds = np.array([0.5, 3.0, 8.0, 15.0, 25.0])
    inputs = fast.prepare(drive_at_speeds(speeds), settings)
    ran = fast.run(drive_at_speeds(speeds), inputs, settings, steering_plant(settings))
    expected, counts = [], []
    for v in speeds:
        controller = LatController(settings)
        expected.append(controller.gain(float(v))[0])
        counts.append(controller.iterations)
    assert ran.iterations.tolist() == counts
    np.testing.assert_allclose(ran.gains, np.array(expected)[:, :4], rtol=1e-12, atol=1e-15)
    plain = fast.run(drive_at_speeds(speeds), fast.prepare(drive_at_speeds(speeds), LqrSettings()),
                     LqrSettings(), steering_plant(settings))  # fmt: skip
    assert np.abs(plain.gains - ran.gains).max() > 1e-3 * np.abs(plain.gains).max()

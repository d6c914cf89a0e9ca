"""Apollo's LQR: the exact forward sensitivities of a run against central differences."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from apollo_drives import speed_sweep

from lattune_core.components.apollo_lqr import fast, tuned
from lattune_core.components.apollo_lqr.loop import steering_plant
from lattune_core.components.apollo_lqr.settings import LqrSettings
from lattune_core.drive import DriveLog
from lattune_core.plants import DynamicBicycle

NAMES = (*tuned.NAMES, *fast.PLANT_PARAMETERS)


def outputs(drive: DriveLog, inputs: fast.FastInputs, settings: LqrSettings, plant) -> np.ndarray:
    return fast.at_samples(drive, inputs, fast.run(drive, inputs, settings, plant))


def central(
    drive: DriveLog,
    inputs: fast.FastInputs,
    settings: LqrSettings,
    plant: DynamicBicycle,
    name: str,
) -> np.ndarray:
    """d[d, ψ, κ, steering %]/dp by differences: central for the controller's parameters
    and the lag, right-sided for the dead time (a whole number of control periods, where
    the delay's interpolation weight has a kink)."""
    if name in fast.PLANT_PARAMETERS:
        value = getattr(plant, name)
        h = 1e-6
        plus = outputs(drive, inputs, settings, replace(plant, **{name: value + h}))
        if name == "dead_time":
            return (plus - outputs(drive, inputs, settings, plant)) / h
        minus = outputs(drive, inputs, settings, replace(plant, **{name: value - h}))
        return (plus - minus) / (2 * h)
    value = tuned.values_of(settings)[name]
    h = 1e-4 * max(abs(value), 1e-2)
    plus = outputs(drive, inputs, tuned.with_values(settings, {name: value + h}), plant)
    minus = outputs(drive, inputs, tuned.with_values(settings, {name: value - h}), plant)
    return (plus - minus) / (2 * h)


@pytest.fixture(scope="module")
def sweep():
    """From 2 to 11 m/s and back (the lead-lag below 3 m/s, the scheduler's first three
    knots), where every speed's solve runs all 150 iterations: the gains are smooth in
    the parameters there."""
    drive = speed_sweep(6.0, 2.0, 11.0)
    settings = replace(LqrSettings(), matrix_q=(0.05, 0.01, 1.0, 0.02))
    inputs = fast.prepare(drive, settings)
    plant = steering_plant(settings)
    ran = fast.run(drive, inputs, settings, plant, NAMES)
    assert set(ran.iterations.tolist()) == {150}
    return drive, settings, inputs, plant, fast.sensitivities_at_samples(drive, inputs, ran)


@pytest.mark.parametrize("name", NAMES)
def test_each_sensitivity_is_the_central_difference(sweep, name: str) -> None:
    """Through the 150 Riccati iterations, the filter, the lead-lag, the actuator and the
    dynamic bicycle: each column of d[d, ψ, κ, steering %]/dp to 1e-4 of its largest."""
    drive, settings, inputs, plant, sens = sweep
    column = sens[:, :, NAMES.index(name)]
    expected = central(drive, inputs, settings, plant, name)
    largest = np.abs(expected).max()
    assert largest > 0
    assert np.abs(column - expected).max() <= 1e-4 * largest


def test_the_run_with_sensitivities_is_the_run(sweep) -> None:
    drive, settings, inputs, plant, _ = sweep
    plain = fast.run(drive, inputs, settings, plant)
    with_tangents = fast.run(drive, inputs, settings, plant, NAMES)
    np.testing.assert_array_equal(plain.grid, with_tangents.grid)


def test_without_the_scheduler_its_ratios_move_nothing(sweep) -> None:
    drive, settings, _, plant, _ = sweep
    off = replace(settings, enable_gain_scheduler=False)
    inputs = fast.prepare(drive, off)
    ran = fast.run(drive, inputs, off, plant, NAMES)
    sens = fast.sensitivities_at_samples(drive, inputs, ran)
    ratios = [NAMES.index(n) for n in tuned.LAT_RATIO + tuned.HEADING_RATIO]
    assert np.all(sens[:, :, ratios] == 0.0)
    q0 = NAMES.index("matrix_q_0")
    np.testing.assert_allclose(
        sens[:, :, q0], central(drive, inputs, off, plant, "matrix_q_0"), rtol=0,
        atol=1e-4 * np.abs(sens[:, :, q0]).max(),
    )  # fmt: skip


@pytest.mark.parametrize(
    "change",
    [
        {"preview_window": 2, "matrix_q": (0.05, 0.01, 1.0, 0.02, 0.03, 0.01)},
        {"enable_navigation_mode_error_filter": True, "mean_filter_window_size": 5},
        {"trajectory_transform_to_com_drive": True},
    ],
    ids=["preview", "error-filter", "trajectory-at-com"],
)
def test_the_sensitivities_with_what_the_shipped_conf_leaves_off(change: dict) -> None:
    """The compound LQR's tangents (Q's and the model's through its iterations), the mean
    filter's and those along the moved trajectory, each against central differences."""
    drive = speed_sweep(3.0, 2.0, 8.0)
    settings = replace(LqrSettings(), **({"matrix_q": (0.05, 0.01, 1.0, 0.02)} | change))
    inputs = fast.prepare(drive, settings)
    plant = steering_plant(settings)
    names = ("matrix_q_0", "matrix_q_3", "heading_err_ratio_1", "cf", "tau")
    ran = fast.run(drive, inputs, settings, plant, names)
    assert set(ran.iterations.tolist()) == {150}
    sens = fast.sensitivities_at_samples(drive, inputs, ran)
    for p, name in enumerate(names):
        expected = central(drive, inputs, settings, plant, name)
        assert np.abs(sens[:, :, p] - expected).max() <= 1e-4 * np.abs(expected).max(), name

"""The steering actuator identified on import: from an Autoware bag's control_cmd to its
steering report, dead time and lag by least squares, reported in the drive's notes and
metadata; and the fit alone on a lag simulated finely from a known plant."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lattune_core.io.actuator import fit_delay_lag
from lattune_core.io.ros2 import import_drive


def test_an_autoware_bag_with_control_cmd_reports_its_actuator(autoware_sample) -> None:
    simulated, bag = autoware_sample(15.0)
    drive = import_drive(bag.parent)
    (note,) = [n for n in drive.notes if "steering actuator" in n]
    assert "/control/command/control_cmd to the steering report" in note
    fit = json.loads(drive.metadata["import_actuator_fit"])
    plant = simulated.plant
    assert abs(fit["delay_s"] - plant.dead_time) <= 0.006  # on the 0.01 s grid
    assert fit["tau_s"] == pytest.approx(plant.tau, rel=0.03)
    assert fit["r2"] > 0.999 and f"dead time {fit['delay_s']:.2f} s" in note


def test_the_fit_recovers_a_planted_dead_time_and_lag_through_sensor_noise() -> None:
    rng = np.random.default_rng(3)
    delay, tau, fine = 0.35, 0.18, 1e-4
    command_t = np.arange(0.0, 20.0, 0.03)
    command = np.repeat(rng.uniform(-0.3, 0.3, len(command_t) // 20 + 1), 20)[: len(command_t)]
    t = np.arange(0.0, 20.0, fine)  # the continuous lag, by exact steps of 0.1 ms
    held = np.clip(np.searchsorted(command_t, t - delay, side="right") - 1, 0, None)
    a = math.exp(-fine / tau)
    steer = np.empty(len(t))
    steer[0] = command[0]
    for k in range(1, len(t)):
        steer[k] = a * steer[k - 1] + (1 - a) * command[held[k - 1]]
    report_t = np.arange(0.0, 20.0, 1 / 30)
    report = np.interp(report_t, t, steer) + 0.001 * rng.standard_normal(len(report_t))
    fit = fit_delay_lag(command_t, command, report_t, report)
    assert fit is not None
    assert abs(fit.delay_s - delay) <= 0.006 and fit.tau_s == pytest.approx(tau, rel=0.05)
    assert fit.rms_rad < 0.002 and fit.r2 > 0.99


def test_no_fit_without_overlap_or_movement() -> None:
    t = np.arange(0.0, 0.5, 0.03)
    assert fit_delay_lag(t, np.zeros_like(t), t, np.zeros_like(t)) is None  # shorter than 1 s
    long = np.arange(0.0, 10.0, 0.03)
    assert fit_delay_lag(long, np.ones_like(long), long, np.ones_like(long)) is None

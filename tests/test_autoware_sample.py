"""The Autoware sample bag: what it records, that it imports, that the planted cost is reachable."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from scipy.optimize import least_squares

from lattune_bench.samples_autoware import (
    PLANTED_AUTOWARE_WEIGHTS,
    PLANTED_SETTINGS,
    STEERING_NOISE,
)
from lattune_bench.samples_ros2 import typestore
from lattune_core.bounds import TanhBounds
from lattune_core.components.autoware_mpc.kernels import (
    kernel_inputs,
    kernel_run,
    kernel_sensitivities,
)
from lattune_core.components.autoware_mpc.port import DEFAULT_FREE, PARAMETERS, DelayLagPlant
from lattune_core.io import load

SECONDS = 15.0


@pytest.fixture(scope="module")
def sample(autoware_sample):
    return autoware_sample(SECONDS)


def messages(bag: Path, topic: str) -> list:
    with AnyReader([bag.parent], default_typestore=typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [
            (log_ns, reader.deserialize(raw, c.msgtype))
            for c, log_ns, raw in reader.messages(connections=connections)
        ]


def test_the_bag_records_steering_and_commands_as_autoware_does(sample) -> None:
    drive, bag = sample
    reports = messages(bag, "/vehicle/status/steering_status")
    assert len(reports) == round(30 * SECONDS) + 1  # 30 Hz
    t = np.array([r.stamp.sec + 1e-9 * r.stamp.nanosec for _, r in reports])
    angle = np.array([r.steering_tire_angle for _, r in reports])
    truth = np.interp(t - t[0], drive.trace.ticks, drive.trace.grid[:, 2])
    assert np.std(angle - truth) == pytest.approx(STEERING_NOISE, rel=0.15)
    assert np.abs(truth).max() > 0.05  # it steers through the bends
    commands = messages(bag, "/control/command/control_cmd")
    assert len(commands) == len(drive.trace.commands)
    sent = np.array([c.lateral.steering_tire_angle for _, c in commands])
    np.testing.assert_allclose(sent, drive.trace.commands, atol=1e-6)  # float32 in the message


def test_the_bag_imports_onto_the_simulated_drive(sample) -> None:
    drive, bag = sample
    (imported,) = load(bag)
    grid_t = drive.trace.ticks
    d = np.interp(imported.t, grid_t, drive.trace.grid[:, 0])
    assert np.abs(imported.d - d).max() < 0.06  # GNSS/INS noise of a few cm
    assert imported.d[0] == pytest.approx(0.6, abs=0.06)


def test_tuning_from_the_defaults_reaches_the_planted_cost(sample) -> None:
    _, bag = sample
    (drive,) = load(bag)
    inputs = kernel_inputs(drive, PLANTED_SETTINGS, DelayLagPlant())
    measured = np.column_stack([drive.d, drive.theta, drive.kappa])
    defaults = {p.name: p.default for p in PARAMETERS}
    free = list(DEFAULT_FREE)
    by_name = {p.name: p for p in PARAMETERS}
    bounds = TanhBounds(
        np.array([by_name[n].lower for n in free]), np.array([by_name[n].upper for n in free])
    )

    def weights(p_tilde: np.ndarray) -> dict[str, float]:
        return {**defaults, **dict(zip(free, bounds.to_weights(p_tilde).tolist(), strict=True))}

    def residuals(w: dict[str, float]) -> np.ndarray:
        states, _, failure = kernel_run(drive, inputs, w)
        assert failure is None
        return (states - measured)[1:].ravel()

    def jacobian(p_tilde: np.ndarray) -> np.ndarray:
        _, _, sens, _ = kernel_sensitivities(drive, inputs, weights(p_tilde), free)
        return sens[1:, :3, :].reshape(-1, len(free)) * bounds.jacobian(p_tilde)

    planted = float(np.sum(residuals(PLANTED_AUTOWARE_WEIGHTS) ** 2))
    start = float(np.sum(residuals(defaults) ** 2))
    assert start > 5 * planted  # the defaults are far off, so reaching it means something
    p0 = bounds.to_free(np.array([defaults[n] for n in free]))
    result = least_squares(
        lambda p: residuals(weights(p)), p0, jac=jacobian, method="lm", max_nfev=40
    )
    assert float(np.sum(result.fun**2)) <= 1.05 * planted

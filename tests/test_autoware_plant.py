"""The car Autoware's MPC steers: its sample vehicle by default (the component's
default_plant, with its steering-rate limit), the `ideal` plant as the controller's own
model, and `[plant] steer_bias`, a steering report that is off, through config and backend."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
import tomli_w

from lattune_core.components import get_component
from lattune_core.components.autoware_mpc.backend import FAST, plant_of
from lattune_core.components.autoware_mpc.port import (
    PARAMETERS,
    STEER_RATE_LIM,
    MpcSettings,
)
from lattune_core.config import TuningConfig, config_from_dict
from lattune_core.drive import straight_drive
from lattune_core.errors import ConfigError
from lattune_core.plants import IDEAL, Plant
from lattune_core.sim import Simulation
from lattune_tui.cli import _config

from conftest import ROOT

DEFAULTS = ROOT / "sample_logs" / "autoware" / "lateral_controller_defaults.param.yaml"
SAMPLE_VEHICLE = get_component("autoware_mpc").default_plant
THETA = np.array([p.default for p in PARAMETERS])


def test_a_new_set_up_drives_autowares_sample_vehicle_with_its_rate_limit() -> None:
    assert get_component("paper_mpc").default_plant == IDEAL  # the paper's own model
    config = TuningConfig(component="autoware_mpc")
    assert config.plant == SAMPLE_VEHICLE
    assert (SAMPLE_VEHICLE.model, SAMPLE_VEHICLE.delay_s, SAMPLE_VEHICLE.tau_s) == (
        "delay_lag", 0.24, 0.27,
    )  # fmt: skip
    car = plant_of(config.simulation(), THETA)  # the backend's actuator, in rad/s of steering
    assert car.rate_limit == pytest.approx(STEER_RATE_LIM, rel=1e-15) == pytest.approx(5.0)
    assert (car.dead_time, car.tau) == (0.24, 0.27)
    # --params FILE from the paper planner's defaults: the file's component, its default car
    assert _config(None, None, None, None, None, {}, None, params=DEFAULTS).plant == SAMPLE_VEHICLE
    # saved and read back: the same car, and no [plant] at all is the default too
    saved = config.to_dict()
    assert config_from_dict(tomllib.loads(tomli_w.dumps(saved))).plant == SAMPLE_VEHICLE
    assert config_from_dict({"component": "autoware_mpc"}).plant == SAMPLE_VEHICLE


def test_a_plant_table_takes_the_vehicle_only_where_it_gives_no_actuator() -> None:
    def plant(table: dict) -> Plant:
        return config_from_dict({"component": "autoware_mpc", "plant": table}).plant

    tuned = plant({"model": "delay_lag", "tuned": ["delay_s", "tau_s"]})
    assert tuned == Plant("delay_lag", 0.24, 0.27, SAMPLE_VEHICLE.rate_limit, ("delay_s", "tau_s"))
    own = plant({"model": "delay_lag", "delay_s": 0.1, "tau_s": 0.2})  # the user's car, as given
    assert (own.delay_s, own.tau_s, own.rate_limit) == (0.1, 0.2, math.inf)
    assert plant({"model": "ideal"}) == IDEAL
    # the ideal plant is the controller's own model: the file's input_delay and steer_tau
    settings = MpcSettings(input_delay=0.3, steer_tau=0.2)
    car = plant_of(Simulation(settings, IDEAL, component="autoware_mpc"), THETA)
    assert (car.dead_time, car.tau, car.rate_limit) == (0.3, 0.2, None)
    paper = config_from_dict({"plant": {"model": "delay_lag"}})
    assert paper.plant == Plant("delay_lag")  # the paper planner has no vehicle of its own


def test_a_biased_steering_report_reaches_the_node_and_the_steering_channel() -> None:
    biased = config_from_dict(
        {"component": "autoware_mpc", "plant": {"model": "delay_lag", "steer_bias": 0.01}}
    )
    assert biased.plant == Plant("delay_lag", 0.24, 0.27, SAMPLE_VEHICLE.rate_limit, (), 0.01)
    assert config_from_dict(biased.to_dict()).plant == biased.plant
    settings = MpcSettings(qp_solver_type="unconstraint_fast")
    drive = straight_drive(80)  # 8 s at 10 m/s: the offset estimator learns (v > 5.56 m/s)
    unbiased = FAST.run(drive, Simulation(settings, SAMPLE_VEHICLE, component="autoware_mpc"),
                        THETA, None)  # fmt: skip
    trace = FAST.run(drive, Simulation(settings, biased.plant, component="autoware_mpc"),
                     THETA, None)  # fmt: skip
    assert trace.failure is None and unbiased.failure is None
    # δ is the report: the wheels' angle plus the bias
    np.testing.assert_allclose(trace.states[:-1, 3] - 0.01, trace.inputs, rtol=0, atol=1e-15)
    # the node reads the biased report: the car steers otherwise
    assert np.abs(trace.inputs - unbiased.inputs).max() > 1e-3
    with pytest.raises(ConfigError, match="ideal plant has no dead time, lag or steering offset"):
        Plant(steer_bias=0.01)
    paper = Simulation(plant=Plant("delay_lag", 0.1, 0.1, steer_bias=0.01))
    with pytest.raises(ConfigError, match="steers by curvature and has no steering report"):
        paper.plant.prepare(drive, np.zeros(drive.n_samples))

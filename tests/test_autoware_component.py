"""Autoware's MPC as a registered component: both backends behind the seam, exact gradients
through the evaluator, its cost channels (the steering report among them), and every tuner
but the ukf tuning it from an imported Autoware bag."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lattune_bench.samples_autoware import (
    PLANTED_AUTOWARE_WEIGHTS,
)
from lattune_core.closed_loop import closed_loop
from lattune_core.components import get_component
from lattune_core.components.autoware_mpc.port import PARAMETER_NAMES, MpcSettings
from lattune_core.components.paper_mpc.settings import PlannerSettings
from lattune_core.cost import CostScales, channel_costs, with_cost_scales
from lattune_core.errors import ConfigError
from lattune_core.evaluate.evaluator import GRADIENT, SerialEvaluator
from lattune_core.io import load
from lattune_core.parameters import Schedule
from lattune_core.plants import Plant
from lattune_core.problem import TuningProblem
from lattune_core.repair import segment
from lattune_core.sim import Simulation
from lattune_core.tuning import tune

SECONDS = 15.0
SPEC = get_component("autoware_mpc")
PLANTED = np.array([PLANTED_AUTOWARE_WEIGHTS[n] for n in PARAMETER_NAMES])


@pytest.fixture(scope="module")
def drive(autoware_sample):
    """The Autoware sample bag (planted weights, delay_lag plant, sensor noise), imported."""
    (imported,) = load(autoware_sample(SECONDS)[1])
    return imported


def test_the_bag_imports_its_steering_report_as_the_drives_steering_channel(drive) -> None:
    assert drive.steer is not None and drive.steer.shape == drive.t.shape
    assert np.abs(drive.steer).max() > 0.05  # it steers through the bends
    # the report is what reached the wheels: κ from the yaw rate agrees with tan(δ)/L
    kappa = np.tan(drive.steer) / 2.79
    assert np.median(np.abs(kappa - drive.kappa)) < 2e-3
    part = segment(drive, 50, 120, ())  # a log split at a gap keeps each sample's angle
    np.testing.assert_array_equal(part.steer, drive.steer[50:120])


@pytest.mark.slow
def test_both_backends_run_the_same_loop_behind_the_seam(drive) -> None:
    sim = Simulation(component="autoware_mpc")
    assert isinstance(sim.planner, MpcSettings)  # the paper's default stands for its own
    assert sim.planner.qp_solver_type == "osqp"  # Autoware's, which the fast backend solves
    fast = closed_loop(drive, sim, SPEC.p0, backend="fast")
    # OSQP run to the optimum the fast backend's active-set solve finds exactly
    converged = Simulation(dataclasses.replace(sim.planner, osqp_eps=1e-7), component=SPEC.name)
    reference = closed_loop(drive, converged, SPEC.p0, backend="reference")
    assert fast.ok and reference.ok
    assert fast.states.shape == (drive.n_samples, 4)  # d, θ, κ, δ: its cost channels
    np.testing.assert_allclose(fast.states, reference.states, rtol=0, atol=1e-6)
    assert fast.cost == pytest.approx(reference.cost, rel=1e-5)


def test_the_evaluators_gradient_is_exact_for_weights_and_plant(drive) -> None:
    plant = Plant("delay_lag", delay_s=0.2, tau_s=0.3, tuned=("delay_s", "tau_s"))
    # the command kept double: its float32 cast moves J in steps central differences see
    settings = MpcSettings(float32_command=False)
    sim = Simulation(settings, plant=plant, component="autoware_mpc")
    theta = np.concatenate([PLANTED, [0.2, 0.3]])
    evaluator = SerialEvaluator()
    evaluator.prepare([drive], sim, "fast")
    gradient = evaluator.evaluate(theta, want=GRADIENT)[0].gradient
    names = sim.parameter_names
    floor = 1e-6 * np.abs(gradient).max()  # central differences' rounding on a tiny entry
    for name in ("lat_error", "lat_jerk", "terminal_heading_error", "delay_s", "tau_s"):
        i = names.index(name)
        h = 1e-5 * theta[i]
        up, down = theta.copy(), theta.copy()
        up[i] += h
        down[i] -= h
        costs = [e.cost for e in evaluator.evaluate(np.vstack([up, down]))]
        assert gradient[i] == pytest.approx((costs[0] - costs[1]) / (2 * h), rel=1e-4, abs=floor), (
            name
        )
    # the low-curvature weights cannot move the run below a threshold of 0: exactly 0
    assert gradient[names.index("low_curvature_lat_error")] == 0.0


def test_only_the_free_tangents_are_carried_and_each_is_the_full_jacobians(drive) -> None:
    """A tuning's free columns (Want.columns) are the only tangents the kernel carries: each
    equals the full Jacobian's column, the others come back 0, and a set of which no entry
    can move the run (a low-curvature weight with the threshold at 0) costs a plain run."""
    plant = Plant("delay_lag", delay_s=0.2, tau_s=0.3, tuned=("delay_s",))
    sim = Simulation(MpcSettings(), plant=plant, component="autoware_mpc")
    fast = SPEC.backend("fast")
    assert fast.sensitivity_columns
    theta = np.concatenate([PLANTED, [0.2]])[None, :]
    names = list(sim.parameter_names)
    free = [i for i, n in enumerate(names) if n not in SPEC.held_default]
    [(trace, full)] = fast.sensitivities(drive, sim, theta, None)
    [(same, some)] = fast.sensitivities(drive, sim, theta, None, columns=free)
    np.testing.assert_array_equal(same.states, trace.states)
    scale = np.abs(full).max()
    np.testing.assert_allclose(some[:, :, free], full[:, :, free], rtol=0, atol=1e-12 * scale)
    held = [i for i in range(len(names)) if i not in free]
    assert np.all(some[:, :, held] == 0.0) and np.any(full[:, :, held] != 0.0)
    [(plain, none)] = fast.sensitivities(
        drive, sim, theta, None, columns=[names.index("low_curvature_lat_error")]
    )
    np.testing.assert_array_equal(plain.states, trace.states)
    assert not none.any()


def test_the_steering_channel_weighs_where_the_drive_has_a_report(drive) -> None:
    sim = Simulation(component="autoware_mpc")
    run = closed_loop(drive, sim, PLANTED)
    parts = channel_costs(run.states, drive, SPEC.channels)
    assert list(parts) == ["d", "theta", "kappa", "steer"]
    assert parts["steer"] > 0 and run.cost == pytest.approx(sum(parts.values()), rel=1e-12)
    (off,) = with_cost_scales([drive], CostScales(steering="off"), SPEC.channels)
    assert closed_loop(off, sim, PLANTED).cost == pytest.approx(run.cost - parts["steer"])
    without = dataclasses.replace(drive, steer=None)  # it starts from atan(L κ₀) then
    blind = closed_loop(without, sim, PLANTED)
    blind_parts = channel_costs(blind.states, without, SPEC.channels)
    assert blind_parts["steer"] == 0.0 and blind.cost == pytest.approx(sum(blind_parts.values()))
    with pytest.raises(ConfigError, match="has no steer recording"):
        with_cost_scales([without], CostScales(steering="on"), SPEC.channels)


@pytest.mark.slow
def test_tuning_from_autowares_defaults_reaches_the_planted_cost(drive) -> None:
    problem = TuningProblem(drive, component="autoware_mpc")
    assert problem.held == SPEC.held_default and "steering_input" in problem.held
    free = [n for n, f in zip(problem.names, problem.free_mask, strict=True) if f]
    assert free == ["lat_error", "heading_error", "heading_error_squared_vel",
                    "steering_input_squared_vel", "lat_jerk"]  # fmt: skip
    planted = problem.evaluate(PLANTED)[0].cost
    result = tune(problem, method="lm", explain=False)
    assert result.cost_initial > 5 * planted  # the defaults are far off
    assert result.cost_final <= 1.05 * planted
    held = ~problem.free_mask
    np.testing.assert_array_equal(result.weights[held], SPEC.p0[held])  # held as the file says


@pytest.mark.parametrize("method", ["gd", "ml", "de", "cmaes"])
def test_every_other_tuner_lowers_the_cost(drive, method: str) -> None:
    """de's first population (75 sets) is larger than the session's memo of 64."""
    problem = TuningProblem(drive, component="autoware_mpc")
    result = tune(problem, method=method, max_iter=2, explain=False)
    assert result.cost_final < result.cost_initial
    assert np.all(np.isfinite(result.weights))


def test_what_autowares_mpc_refuses(drive) -> None:
    with pytest.raises(
        ConfigError,
        match=r"ukf cannot tune autoware_mpc \(fast\): it needs a one-step function and a step "
        r"model, which autoware_mpc \(fast\) has not; use cmaes, de, gd, lm, ml$",
    ):
        tune(TuningProblem(drive, component="autoware_mpc"), method="ukf")
    with pytest.raises(ConfigError, match="cannot be scheduled over speed"):
        Simulation(schedule=Schedule((5.0, 10.0)), component="autoware_mpc")
    with pytest.raises(ConfigError, match="autoware_mpc takes MpcSettings, not PlannerSettings"):
        Simulation(PlannerSettings(horizon=5), component="autoware_mpc")
    with pytest.raises(ConfigError, match="unknown backend 'casadi' for autoware_mpc"):
        TuningProblem(drive, component="autoware_mpc", backend="casadi")


def test_a_result_says_the_plants_rate_limit_in_the_steerings_unit(drive) -> None:
    """Autoware steers by angle: the plant's |κ̇| limit is also said in rad/s of steering
    (the wheel base's factor, as the set-up shows it), in the result and the export's
    header, where it read '|κ̇| ≤ 1.79211 1/(m·s)', a unit its engineer never sets."""
    from lattune_core.export import yaml_comments

    plant = Plant("delay_lag", delay_s=0.24, tau_s=0.27, rate_limit=1.8)
    problem = TuningProblem(drive, component="autoware_mpc", plant=plant)
    result = tune(problem, method="gd", max_iter=1, explain=False)
    record = result.simulation["plant"]
    scale = SPEC.steer_rate_scale(problem.settings)
    assert scale == pytest.approx(problem.settings.wheelbase) and scale > 1
    assert record["steer_rate_limit"] == pytest.approx(1.8 * scale, rel=1e-12)
    (line,) = [x for x in yaml_comments(result, [drive]) if x.startswith("re-simulated")]
    assert line.endswith(f"lag 0.27 s, steering rate ≤ {1.8 * scale:g} rad/s")

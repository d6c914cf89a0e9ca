"""Apollo's LQR as a component: its record, and its backends run by the engine's own
simulation, evaluation and tuning problem (found by its entry point, as any plugin)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from apollo_drives import speed_sweep

from lattune_bench.apollo import sweep_drive
from lattune_core import components
from lattune_core.components.apollo_lqr import COMPONENT, fast, tuned
from lattune_core.components.apollo_lqr.backend import FAST, REFERENCE, plant_of, settings_of
from lattune_core.components.apollo_lqr.loop import steering_plant
from lattune_core.components.apollo_lqr.sample_record import planted_settings
from lattune_core.components.apollo_lqr.settings import LqrSettings
from lattune_core.errors import ConfigError
from lattune_core.evaluate.evaluator import JACOBIAN, Want
from lattune_core.plants import Plant
from lattune_core.problem import TuningProblem
from lattune_core.sim import Simulation, run_from_trace
from lattune_core.tuning import TuningSession, tune


@pytest.fixture
def registered() -> None:
    """The component, found by its entry point as any plugin is."""
    assert components.installed("apollo_lqr")


def test_the_record_starts_from_the_shipped_conf_inside_its_bounds() -> None:
    start = dict(zip(COMPONENT.weight_names, COMPONENT.p0, strict=True))
    assert start == tuned.values_of(LqrSettings())
    assert start["matrix_q_0"] == 0.05 and start["heading_err_ratio_2"] == 0.4
    assert np.all(COMPONENT.p_min <= COMPONENT.p0) and np.all(COMPONENT.p0 <= COMPONENT.p_max)
    # a weight whose range includes 0 is searched linearly, the others in log space
    assert COMPONENT.weight_log == tuple(bool(lo > 0) for lo in COMPONENT.p_min)
    assert set(COMPONENT.held_default) <= set(COMPONENT.weight_names)
    assert COMPONENT.channel_names == ("d", "theta", "kappa", "steer")


def test_each_parameter_names_its_field_in_the_conf() -> None:
    assert tuned.conf_field("matrix_q_2") == "matrix_q[2]"
    assert tuned.conf_field("lat_err_ratio_3") == "lat_err_gain_scheduler.scheduler[3].ratio"
    assert tuned.conf_field("heading_err_ratio_0") == (
        "heading_err_gain_scheduler.scheduler[0].ratio"
    )
    assert tuned.conf_field("cr") == "cr"
    with pytest.raises(ConfigError, match="not a parameter"):
        tuned.conf_field("mass_fl")


def test_a_scheduler_of_another_size_is_refused() -> None:
    three = replace(LqrSettings(), lat_err_gain_scheduler=((4.0, 1.0), (8.0, 0.5), (12.0, 0.2)))
    with pytest.raises(ConfigError, match="lat_err_gain_scheduler has 3 entries"):
        tuned.values_of(three)


def test_the_scale_between_matrix_q_and_its_ratios_is_held() -> None:
    """q₀ × c with every lateral ratio / c is the same controller: the first ratio of each
    scheduler is held by default, which pins that scale."""
    drive = speed_sweep(2.0, 3.0, 9.0)
    settings = LqrSettings()
    inputs = fast.prepare(drive, settings)
    plant = steering_plant(settings)
    values = tuned.values_of(settings)
    scaled = {"matrix_q_0": values["matrix_q_0"] * 4} | {n: values[n] / 4 for n in tuned.LAT_RATIO}
    one = fast.run(drive, inputs, settings, plant).grid
    other = fast.run(drive, inputs, tuned.with_values(settings, scaled), plant).grid
    np.testing.assert_allclose(one, other, rtol=1e-9, atol=1e-12)
    assert {tuned.LAT_RATIO[0], tuned.HEADING_RATIO[0]} <= set(tuned.HELD_DEFAULT)


def test_the_backends_run_the_simulation_alike(registered) -> None:
    drive = speed_sweep(3.0, 2.0, 8.0)
    sim = Simulation(planner=LqrSettings(), component="apollo_lqr")
    theta = COMPONENT.p0.copy()
    theta[tuned.NAMES.index("matrix_q_2")] = 2.0
    fast_trace = FAST.run(drive, sim, theta, None)
    reference_trace = REFERENCE.run(drive, sim, theta, None)
    assert fast_trace.states.shape == (drive.n_samples, 4)
    np.testing.assert_allclose(
        fast_trace.states,
        reference_trace.states,
        rtol=0,
        atol=1e-9 * np.abs(fast_trace.states).max(),
    )
    np.testing.assert_array_equal(fast_trace.inputs, fast_trace.states[:-1, 3])
    assert settings_of(sim, theta).matrix_q == (0.05, 0.0, 2.0, 0.0)
    run = run_from_trace(drive, sim, fast_trace)
    assert run.ok and np.isfinite(run.cost) and run.cost > 0


def test_the_steering_channel_compares_percent_with_the_chassis(registered) -> None:
    """A drive with a recorded steering (percent, as Apollo's chassis reports it): the
    steering channel adds (Δ% · wheel rad per %)² per sample."""
    drive = speed_sweep(2.0, 4.0, 6.0)
    sim = Simulation(planner=LqrSettings(), component="apollo_lqr")
    trace = FAST.run(drive, sim, COMPONENT.p0, None)
    without = run_from_trace(drive, sim, trace).cost
    recorded = replace(drive, steer=trace.states[:, 3] + 10.0)
    with_steering = run_from_trace(recorded, sim, trace).cost
    rad_per_percent = 8.20304748437 / 16 / 100
    assert with_steering - without == pytest.approx(
        drive.n_samples * (10.0 * rad_per_percent) ** 2, rel=1e-9
    )


def test_the_plants(registered) -> None:
    settings = LqrSettings()
    ideal = plant_of(Simulation(planner=settings, component="apollo_lqr"), COMPONENT.p0)
    assert ideal == steering_plant(settings)  # vehicle_param's steering latency
    lagged = Simulation(
        planner=settings, plant=Plant("delay_lag", 0.2, 0.1, tuned=("delay_s", "tau_s")),
        component="apollo_lqr",
    )  # fmt: skip
    theta = np.concatenate([COMPONENT.p0, [0.25, 0.05]])
    assert (plant_of(lagged, theta).dead_time, plant_of(lagged, theta).tau) == (0.25, 0.05)
    limited = Simulation(
        planner=settings, plant=Plant("delay_lag", 0.1, 0.1, rate_limit=0.5),
        component="apollo_lqr",
    )  # fmt: skip
    with pytest.raises(ConfigError, match="no steering-rate limit"):
        plant_of(limited, COMPONENT.p0)
    biased = Simulation(
        planner=settings, plant=Plant("delay_lag", 0.1, 0.1, steer_bias=0.01),
        component="apollo_lqr",
    )  # fmt: skip
    with pytest.raises(ConfigError, match="no steering offset"):
        plant_of(biased, COMPONENT.p0)


def test_the_sensitivities_through_the_backend(registered) -> None:
    """Every column of θ, the plant's tuned dead time and lag included, or only those
    asked for (the others 0), each equal to the kernel's own."""
    drive = speed_sweep(3.0, 2.0, 8.0)
    sim = Simulation(
        planner=LqrSettings(), plant=Plant("delay_lag", 0.1, 0.08, tuned=("delay_s", "tau_s")),
        component="apollo_lqr",
    )  # fmt: skip
    theta = np.concatenate([COMPONENT.p0, [0.1, 0.08]])
    [(trace, full)] = FAST.sensitivities(drive, sim, theta[None, :], None)
    np.testing.assert_array_equal(trace.states, FAST.run(drive, sim, theta, None).states)
    inputs = fast.prepare(drive, sim.planner)
    names = [*tuned.NAMES, "dead_time", "tau"]
    ran = fast.run(drive, inputs, settings_of(sim, theta), plant_of(sim, theta), names)
    np.testing.assert_array_equal(full, fast.sensitivities_at_samples(drive, inputs, ran))
    free = [i for i, n in enumerate(sim.parameter_names) if n not in tuned.HELD_DEFAULT]
    [(_, some)] = FAST.sensitivities(drive, sim, theta[None, :], None, columns=free)
    np.testing.assert_allclose(some[:, :, free], full[:, :, free], rtol=1e-12, atol=1e-12)
    held = [i for i in range(len(names)) if i not in free]
    assert np.all(some[:, :, held] == 0.0) and np.any(full[:, :, held] != 0.0)


def test_a_tuning_problem_evaluates_it(registered) -> None:
    drive = speed_sweep(2.0, 3.0, 6.0)
    problem = TuningProblem(drives=(drive,), component="apollo_lqr", backend="fast")
    assert problem.names == tuned.NAMES
    assert not problem.free_mask[list(tuned.NAMES).index("matrix_q_1")]
    # matrix_q_1 and _3 start on their lower bound 0 and are held: they stay there
    assert problem.bounds.p0[1] == 0.0
    [run] = problem.evaluate(problem.bounds.p0)
    assert run.ok and np.isfinite(run.cost)


def test_a_car_that_leaves_the_road_ends_the_run(registered) -> None:
    """Behind a steering 0.9 s late the shipped gains overcorrect and the car swings off
    the road: the run fails where it first passes the 5 m corridor, with its sample."""
    drive = speed_sweep(20.0, 10.0, 14.0, d0=0.8)
    late = Plant("delay_lag", 0.9, 0.3)
    sim = Simulation(planner=LqrSettings(), plant=late, component="apollo_lqr")
    run = run_from_trace(drive, sim, FAST.run(drive, sim, COMPONENT.p0, None))
    assert not run.ok and run.cost == float("inf")
    assert "diverged" in run.failure and "beyond ±5 m" in run.failure
    k = int(run.failure.split()[1])
    assert abs(run.states[k, 0]) > 5.0 >= np.abs(run.states[:k, 0]).max()


def test_a_tunings_jacobian_carries_the_free_tangents_only(registered) -> None:
    """A tuning session asks the evaluator for its free columns (Want.columns) and the
    kernel carries only those tangents: each equals the full Jacobian's column to 1e-12,
    and the held ones come back 0 (where the full Jacobian has them non-zero)."""
    drive = speed_sweep(2.0, 3.0, 8.0)
    problem = TuningProblem(drives=(drive,), component="apollo_lqr", backend="fast")
    session = TuningSession(problem)
    asked: list[Want] = []
    original = session.evaluator.evaluate

    def spied(weights, *, want, **kwargs):
        asked.append(want)
        return original(weights, want=want, **kwargs)

    session.evaluator.evaluate = spied
    some = session.residual_jacobian(session.q0)
    free = tuple(int(i) for i in np.flatnonzero(problem.free_mask))
    assert [w.columns for w in asked] == [free]
    (full,) = original(problem.bounds.p0, want=JACOBIAN)
    (lean,) = original(problem.bounds.p0, want=replace(JACOBIAN, columns=free))
    np.testing.assert_allclose(lean.jacobian[:, free], full.jacobian[:, free], rtol=0,
                               atol=1e-12 * np.abs(full.jacobian).max())  # fmt: skip
    held = np.flatnonzero(~problem.free_mask)
    assert np.all(lean.jacobian[:, held] == 0.0) and np.any(full.jacobian[:, held] != 0.0)
    np.testing.assert_allclose(
        some, full.jacobian[:, free] * session._jacobian_of_p(session.q0), rtol=1e-12
    )


@pytest.mark.slow
def test_lm_tunes_through_the_eps_rules_steps(registered) -> None:
    """On a 2–22 m/s sweep the eps rule stops SolveLQRProblem short of 150 iterations
    above about 17 m/s, at counts that move with the weights: J is a staircase of smooth
    pieces. The exact Jacobian is the piece's (the counts held), and lm from the shipped
    conf still reaches the planted weights' J on a noisy recording of them."""
    drive = sweep_drive(2.0, 10.0)
    settings = LqrSettings()
    inputs = fast.prepare(drive, settings)
    planted = planted_settings(settings)
    ran = fast.run(drive, inputs, settings, steering_plant(settings))
    assert 100 < ran.iterations.min() < 150 == ran.iterations.max()
    clean = fast.at_samples(
        drive, inputs, fast.run(drive, inputs, planted, steering_plant(settings))
    )
    noisy = clean + np.random.default_rng(1).standard_normal(clean.shape) * [0.01, 1e-3, 2e-4, 0.1]
    drive = replace(drive, d=noisy[:, 0], theta=noisy[:, 1], kappa=noisy[:, 2], steer=noisy[:, 3])
    problem = TuningProblem(drives=(drive,), component="apollo_lqr", backend="fast")
    values = tuned.values_of(planted)
    (at_planted,) = problem.evaluate(np.array([values[n] for n in problem.names]))
    exact = tune(problem, "lm", {}, explain=False)
    assert exact.cost_final <= at_planted.cost < 0.5 * exact.cost_initial

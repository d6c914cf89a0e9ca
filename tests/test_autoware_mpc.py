"""Autoware's lateral MPC: the NumPy reference against mpc.cpp's checks, the kernel against it."""

from __future__ import annotations

import dataclasses
import math
import re
import sys

import numpy as np
import pytest
from scipy import signal

from lattune_bench.samples import PLANTED_ROAD, clothoid_road, speed_profile
from lattune_core.components.autoware_mpc.kernels import (
    kernel_inputs,
    kernel_loop,
    kernel_run,
    kernel_sensitivities,
)
from lattune_core.components.autoware_mpc.params import read_params
from lattune_core.components.autoware_mpc.port import (
    DEFAULT_FREE,
    DEFAULT_HELD,
    PARAMETER_NAMES,
    PARAMETERS,
    AutowareMpc,
    Butterworth2dFilter,
    DelayLagPlant,
    MpcSettings,
    discrete_matrices,
    initial_steer,
    prepare_reference,
    reference_loop,
    reference_run,
    round_half_away,
    weights_from_params,
)
from lattune_core.errors import ConfigError
from lattune_core.io import drive_from_arrays
from lattune_core.reference import ReferencePath

from conftest import ROOT

SOLVERS = ("unconstraint_fast", "osqp")


@pytest.fixture(scope="module")
def params(shared_data):
    return read_params(shared_data / "autoware" / "lateral_controller_defaults.param.yaml")


def test_the_weights_and_their_defaults_are_the_parameter_files(params) -> None:
    assert weights_from_params(params) == {p.name: p.default for p in PARAMETERS}
    assert {p.key for p in PARAMETERS} == {
        key for key in vars(params) if "weight" in key and key.startswith("mpc_")
    }
    assert all(p.lower <= p.default <= p.upper and p.lower < p.upper for p in PARAMETERS)
    assert set(DEFAULT_FREE) | set(DEFAULT_HELD) <= set(PARAMETER_NAMES)
    settings = MpcSettings.from_params(params.replace({"input_delay": 0.25}))
    assert settings.delay_steps == 8 and settings.input_delay == pytest.approx(0.24)


# -- test_mpc.cpp's checks, transcribed ------------------------------------------------

TEST_MPC_WEIGHTS = {
    "lat_error": 1.0,
    "heading_error": 1.0,
    "heading_error_squared_vel": 1.0,
    "terminal_lat_error": 1.0,
    "terminal_heading_error": 0.1,
    "low_curvature_lat_error": 0.1,
    "low_curvature_heading_error": 0.0,
    "low_curvature_heading_error_squared_vel": 0.3,
    "steering_input": 1.0,
    "steering_input_squared_vel": 0.25,
    "lat_jerk": 0.0,
    "steer_rate": 0.0,
    "steer_acc": 0.000001,
    "low_curvature_steering_input": 1.0,
    "low_curvature_steering_input_squared_vel": 0.25,
    "low_curvature_lat_jerk": 0.0,
    "low_curvature_steer_rate": 0.0,
    "low_curvature_steer_acc": 0.000001,
}


def mpc_test_settings(solver: str) -> MpcSettings:
    """MPCTest::initParam and initializeMPC (wheelbase 2.7 m, steer_tau 0.1 s, 35°, 150°/s)."""
    return MpcSettings(
        horizon=50,
        prediction_dt=0.1,
        zero_ff_steer_deg=0.5,
        input_delay=0.0,
        min_prediction_length=5.0,
        steer_tau=0.1,
        low_curvature_thresh_curvature=0.0,
        steer_rate_lim_by_curvature=((0.0, 2.61799),),
        steer_rate_lim_by_velocity=((0.0, 2.61799),),
        steering_lpf_cutoff_hz=3.0,
        qp_solver_type=solver,
        wheelbase=2.7,
        steer_lim=0.610865,
        ctrl_period=0.03,
    )


def first_step(path: ReferencePath, s0: float, solver: str):
    """calculateMPC once for the car at arc length s0, on the path, heading along it, 1 m/s."""
    t = 0.1 * np.arange(3)
    drive = drive_from_arrays(
        t,
        s=s0 + t,
        v=np.ones(3),
        d=np.zeros(3),
        theta=np.zeros(3),
        kappa=np.zeros(3),
        reference=path,
    )
    settings = mpc_test_settings(solver)
    ref = prepare_reference(drive, settings)
    mpc = AutowareMpc(settings, TEST_MPC_WEIGHTS, 0.0)  # neutral_steer
    return mpc.step(np.array([0.0, 0.0 - ref.heading_now[0], 0.0]), ref.step(0), 1.0)


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_straight_path_gives_zero_steering_and_rate(solver) -> None:
    straight = ReferencePath(s=np.array([0.0, 4.0]), theta=np.zeros(2), kappa=np.zeros(2))
    result = first_step(straight, 0.0, solver)
    assert result.ok
    assert abs(result.command) < 1e-12 and abs(result.rate) < 1e-12


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_right_turn_gives_negative_steering_and_rate(solver) -> None:
    # dummy_right_turn_trajectory: (-1, -1) → (0, 0) → (1, -1) → (2, -2), the corner of
    # 90° at the origin turned over the metre around it; the car at the origin, yaw 0.
    r2 = math.sqrt(2.0)
    corner = ReferencePath(
        s=np.array([0.0, r2 - 0.5, r2 + 0.5, 3.0 * r2]),
        theta=np.array([math.pi / 4, math.pi / 4, -math.pi / 4, -math.pi / 4]),
        kappa=np.array([0.0, -math.pi / 2, -math.pi / 2, 0.0]),
    )
    result = first_step(corner, r2, solver)
    assert result.ok
    assert result.command < 0.0 and result.rate < 0.0


# -- pieces checked against independent formulas --------------------------------------


def test_the_steering_filter_is_scipys_second_order_butterworth() -> None:
    lpf = Butterworth2dFilter(0.03, 3.0)
    b, a = signal.butter(2, 3.0, fs=1.0 / 0.03)
    np.testing.assert_allclose([lpf.b0, lpf.b1, lpf.b2], b, rtol=1e-12)
    np.testing.assert_allclose([-lpf.a1, -lpf.a2], a[1:], rtol=1e-12)


def test_osqp_keeps_the_steering_rate_limit_and_unconstraint_fast_does_not(params) -> None:
    settings = MpcSettings.from_params(
        params.replace(
            {"steer_rate_lim_dps_list_by_velocity": [5.0, 5.0, 5.0], "qp_solver_type": "osqp"}
        )
    )
    drive = chicane(seconds=3.0, offset=0.8)
    limit = math.radians(5.0) * settings.ctrl_period
    for solver, bounded in (("osqp", True), ("unconstraint_fast", False)):
        s = MpcSettings(**{**vars(settings), "qp_solver_type": solver})
        ref = prepare_reference(drive, s)
        mpc = AutowareMpc(s, weights_from_params(params), 0.0)
        raws = [mpc.prev]
        x0 = np.array([drive.d[0], drive.theta[0] - ref.heading_now[0], 0.0])
        for j in range(5):
            raws.append(mpc.step(x0, ref.step(j), float(ref.v_now[j])).raw)
        steps = np.abs(np.diff(raws))
        assert (steps <= limit + 1e-6).all() == bounded


def test_asking_for_osqp_without_the_package_says_how_to_install_it(monkeypatch, params) -> None:
    monkeypatch.setitem(sys.modules, "osqp", None)  # what an environment without it imports
    hint = f"pip install -e '{ROOT}[autoware]' (or choose unconstraint_fast)"
    with pytest.raises(ConfigError, match=re.escape(hint)):
        AutowareMpc(MpcSettings.from_params(params), weights_from_params(params), 0.0)


# -- the closed loop, and the kernel against the reference ----------------------------


def chicane(seconds: float, offset: float, start_s: float = 110.0, heading: float = 0.01):
    """The planted sample's S-curve from before its first bend, 10 → 14 m/s, ``offset`` m
    left of it and ``heading`` rad off its direction."""
    road = clothoid_road(PLANTED_ROAD)
    t = 0.1 * np.arange(round(seconds / 0.1) + 1)
    v = speed_profile(t, 10.0, ((1.0, 3.0, 14.0),))
    s = start_s + np.concatenate([[0.0], np.cumsum(np.diff(t) * (v[1:] + v[:-1]) / 2)])
    theta_r, kappa_r, _ = road.sample(s)
    d = np.zeros_like(t)
    d[0] = offset
    return drive_from_arrays(
        t, s=s, v=v, d=d, theta=theta_r + heading, kappa=kappa_r, reference=road
    )


def busy_weights(params) -> dict[str, float]:
    """Every kind of term switched on: heading, steer rate, both weight sets in use."""
    weights = weights_from_params(params)
    weights.update(heading_error=0.2, steer_rate=0.05, low_curvature_lat_jerk=0.05)
    return weights


@pytest.fixture(scope="module")
def busy_settings(params) -> MpcSettings:
    """Both weight sets in use; the command kept double, as central differences need (the
    float32 cast is a step of ~1e-8 rad, far above their step's effect)."""
    settings = MpcSettings.from_params(
        params.replace(
            {"qp_solver_type": "unconstraint_fast", "mpc_low_curvature_thresh_curvature": 0.005}
        )
    )
    return dataclasses.replace(settings, float32_command=False)


PLANT = DelayLagPlant(dead_time=0.25, rate_limit=0.5)  # between two ticks, rate-limited


def test_the_loop_holds_a_straight_road_with_zero_steering(params) -> None:
    drive = chicane(seconds=2.0, offset=0.0, start_s=0.0, heading=0.0)  # 120 m straight
    states, steer, failure = reference_run(
        drive, MpcSettings.from_params(params), weights_from_params(params)
    )
    assert failure is None
    assert np.abs(states).max() < 1e-12 and np.abs(steer).max() < 1e-12


def test_the_loop_brings_the_car_onto_the_path_and_through_the_bend(params) -> None:
    drive = chicane(seconds=8.0, offset=0.8)
    states, steer, failure = reference_run(
        drive, MpcSettings.from_params(params), weights_from_params(params), PLANT
    )
    assert failure is None
    assert abs(states[-1, 0]) < 0.1  # from 0.8 m off to within 10 cm in 8 s
    # in the left bend of R 120 m the steering settles near its feed-forward
    assert steer[-1] == pytest.approx(math.atan(PLANT.wheelbase / 120.0), rel=0.3)


def test_the_kernel_runs_the_reference_loop_to_1e9(params, busy_settings) -> None:
    drive = chicane(seconds=6.0, offset=0.5)
    weights = busy_weights(params)
    states, steer, failure = reference_run(drive, busy_settings, weights, PLANT)
    k_states, k_steer, k_failure = kernel_run(
        drive, kernel_inputs(drive, busy_settings, PLANT), weights
    )
    assert failure is None and k_failure is None
    np.testing.assert_allclose(k_states, states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(k_steer, steer, rtol=0, atol=1e-9)
    assert np.abs(steer).max() > 0.01  # the loop did steer


@pytest.mark.parametrize(
    ("plant", "input_delay"),
    [
        (DelayLagPlant(dead_time=0.0, tau=0.1), 0.0),  # no buffer at all
        (DelayLagPlant(), 0.24),  # the sample vehicle: dead time of whole periods
        (DelayLagPlant(dead_time=0.4, tau=0.5, max_steer=0.05), 0.1),  # saturating
    ],
)
def test_the_kernel_agrees_for_other_plants_and_delays(params, plant, input_delay) -> None:
    drive = chicane(seconds=3.0, offset=0.5)
    settings = MpcSettings.from_params(
        params.replace({"qp_solver_type": "unconstraint_fast", "input_delay": input_delay})
    )
    weights = busy_weights(params)
    states, steer, _ = reference_run(drive, settings, weights, plant)
    k_states, k_steer, _ = kernel_run(drive, kernel_inputs(drive, settings, plant), weights)
    np.testing.assert_allclose(k_states, states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(k_steer, steer, rtol=0, atol=1e-9)


def test_a_failed_solve_is_reported_and_the_command_held(params) -> None:
    drive = chicane(seconds=1.0, offset=0.5)
    settings = MpcSettings.from_params(params.replace({"qp_solver_type": "unconstraint_fast"}))
    # the scale does not change the MPC's answer, but unconstraint_fast refuses |det H| < 1e-9
    weights = {name: 1e-4 * value for name, value in weights_from_params(params).items()}
    states, steer, failure = reference_run(drive, settings, weights, PLANT)
    k_states, _, k_failure = kernel_run(drive, kernel_inputs(drive, settings, PLANT), weights)
    assert failure is not None and "QP failed" in failure and failure == k_failure
    np.testing.assert_allclose(k_states, states, rtol=0, atol=1e-9)
    assert np.ptp(steer) < 1e-12  # every step failed, the initial steering held


def test_the_kernels_sensitivities_are_the_central_differences(params, busy_settings) -> None:
    drive = chicane(seconds=6.0, offset=0.5)
    inputs = kernel_inputs(drive, busy_settings, PLANT)
    weights = busy_weights(params)
    names = [*DEFAULT_FREE, "steering_input", "steer_rate", "steer_acc"]
    states, _, sens, failure = kernel_sensitivities(drive, inputs, weights, names)
    assert failure is None
    np.testing.assert_array_equal(states, kernel_run(drive, inputs, weights)[0])
    for j, name in enumerate(names):
        h = 1e-5 * weights[name]
        runs = []
        for sign in (1.0, -1.0):
            shifted = {**weights, name: weights[name] + sign * h}
            run_states, run_steer, _ = kernel_run(drive, inputs, shifted)
            runs.append(np.column_stack([run_states, run_steer]))
        central = (runs[0] - runs[1]) / (2 * h)
        scale = np.abs(central).max()
        assert scale > 0
        assert np.abs(sens[:, :, j] - central).max() <= 1e-5 * scale, name


def test_the_plants_sensitivities_are_the_central_differences(params, busy_settings) -> None:
    drive = chicane(seconds=4.0, offset=0.5)
    weights = busy_weights(params)
    plant = DelayLagPlant(dead_time=0.25, tau=0.27)  # between whole periods: smooth there
    _, _, sens, _ = kernel_sensitivities(
        drive, kernel_inputs(drive, busy_settings, plant), weights, ["dead_time", "tau"]
    )
    for j, name in enumerate(("dead_time", "tau")):
        h = 1e-6
        runs = []
        for sign in (1.0, -1.0):
            shifted = dataclasses.replace(plant, **{name: getattr(plant, name) + sign * h})
            states, steer, _ = kernel_run(
                drive, kernel_inputs(drive, busy_settings, shifted), weights
            )
            runs.append(np.column_stack([states, steer]))
        central = (runs[0] - runs[1]) / (2 * h)
        assert np.abs(central).max() > 0
        assert np.abs(sens[:, :, j] - central).max() <= 1e-5 * np.abs(central).max(), name


# -- where the port follows the node to the letter (issue 29, point 5) --------------------


@pytest.mark.parametrize(
    ("input_delay", "steps"), [(0.075, 3), (0.255, 9), (0.045, 2), (0.24, 8), (0.25, 8)]
)
def test_the_delay_is_rounded_as_std_round_half_away_from_zero(params, input_delay, steps):
    settings = MpcSettings.from_params(params.replace({"input_delay": input_delay}))
    assert settings.delay_steps == steps  # 0.075 / 0.03 = 2.5 exactly: 3, where round() gives 2
    assert settings.input_delay == pytest.approx(steps * settings.ctrl_period)
    assert [round_half_away(x) for x in (2.5, -2.5, 0.5, 2.4999999, -0.4)] == [3, -3, 1, 2, 0]


def test_the_command_is_sent_as_a_float32_and_buffered_so(params) -> None:
    drive = chicane(seconds=3.0, offset=0.5)
    settings = MpcSettings.from_params(params.replace({"qp_solver_type": "unconstraint_fast"}))
    assert settings.float32_command
    double = dataclasses.replace(settings, float32_command=False)
    ref = prepare_reference(drive, settings)
    weights = busy_weights(params)
    sent, kept = AutowareMpc(settings, weights, 0.0), AutowareMpc(double, weights, 0.0)
    x0 = np.array([0.5, 0.0, 0.0])
    for j in range(3):
        cast = sent.step(x0, ref.step(j), float(ref.v_now[j])).command
        exact = kept.step(x0, ref.step(j), float(ref.v_now[j])).command
        assert cast == float(np.float32(exact)) and cast != exact
    assert sent.input_buffer[-1] == float(np.float32(kept.input_buffer[-1]))
    trace = reference_loop(drive, settings, weights, PLANT)
    np.testing.assert_array_equal(trace.commands, trace.commands.astype(np.float32))
    fast = kernel_loop(kernel_inputs(drive, settings, PLANT), weights)
    np.testing.assert_array_equal(fast.commands, fast.commands.astype(np.float32))
    np.testing.assert_allclose(fast.commands, trace.commands, rtol=0, atol=1e-9)


def test_the_filter_and_the_delay_buffer_start_at_zero(params) -> None:
    """As the node builds them: a deque of zeros and the filter at rest, whatever the
    steering; the kernel the same, from a start in the bend (steering 0.03 rad)."""
    settings = MpcSettings.from_params(params.replace({"qp_solver_type": "unconstraint_fast"}))
    drive = chicane(seconds=3.0, offset=0.2, start_s=200.0)
    ref = prepare_reference(drive, settings)
    steer0 = initial_steer(drive, PLANT)
    assert abs(steer0) > 0.02
    mpc = AutowareMpc(settings, busy_weights(params), steer0)
    assert mpc.input_buffer == [0.0] * settings.delay_steps
    x0 = np.array([0.2, 0.0, steer0])
    x = x0.reshape(3, 1)
    for i in range(settings.delay_steps):  # each buffered command zero
        ad, _, _, wd = discrete_matrices(
            float(ref.delay_v[0, i]), float(ref.delay_k[0, i]), settings.ctrl_period, settings
        )
        x = ad @ x + wd
    np.testing.assert_allclose(mpc.delay_compensated(x0, ref.step(0)), x.ravel(), rtol=1e-14)
    first = mpc.step(x0, ref.step(0), float(ref.v_now[0]))
    lpf = Butterworth2dFilter(settings.ctrl_period, settings.steering_lpf_cutoff_hz)
    assert first.command == float(np.float32(lpf.b0 * first.raw))  # from rest: b0 u
    states, steer, _ = reference_run(drive, settings, busy_weights(params), PLANT)
    k_states, k_steer, _ = kernel_run(
        drive, kernel_inputs(drive, settings, PLANT), busy_weights(params)
    )
    np.testing.assert_allclose(k_states, states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(k_steer, steer, rtol=0, atol=1e-9)


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_matrix_with_nan_or_inf_fails_the_step_as_isvalid(params, monkeypatch, solver, bad):
    """MPC::isValid before the solve: the steps whose horizon reads a bad curvature fail
    (the command held), in both backends; OSQP never sees the matrices."""
    from lattune_core.components.autoware_mpc import port

    settings = MpcSettings.from_params(params.replace({"qp_solver_type": solver}))
    settings = dataclasses.replace(settings, osqp_eps=1e-7)  # OSQP to its optimum
    drive = chicane(seconds=2.0, offset=0.5)
    good = prepare_reference(drive, settings)
    k = good.k.copy()
    k[10:13, 20] = bad
    spoilt = dataclasses.replace(good, k=k)
    monkeypatch.setattr(port, "prepare_reference", lambda *_: spoilt)
    weights = busy_weights(params)
    trace = reference_loop(drive, settings, weights, PLANT)
    np.testing.assert_array_equal(trace.failures, good.ticks[10:13])
    assert trace.commands[10] == trace.commands[11] == trace.commands[12] == trace.commands[9]
    fast = kernel_loop(kernel_inputs(drive, settings, PLANT, spoilt), weights)
    assert fast.failures == trace.failures
    np.testing.assert_allclose(fast.commands, trace.commands, rtol=0, atol=1e-6)

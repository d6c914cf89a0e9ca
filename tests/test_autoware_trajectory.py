"""Autoware's reference preparation: Autoware's own test expectations, closed-form cases.

The numbers in the first part are transcribed from autoware.universe's
control/autoware_mpc_lateral_controller/test (test_mpc_utils.cpp, and
test_lowpass_filter.cpp's MoveAverageFilter, the path filter) and from the helpers its
resampling and curvature call: autoware_utils' test of calc_curvature and
autoware_interpolation's test of spline.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lattune_core.components.autoware_mpc.kernels import kernel_inputs, kernel_run
from lattune_core.components.autoware_mpc.params import read_params
from lattune_core.components.autoware_mpc.port import (
    DelayLagPlant,
    MpcSettings,
    planned_speed,
    weights_from_params,
)
from lattune_core.components.autoware_mpc.trajectory import (
    CurvatureError,
    TrajectoryFilteringParam,
    menger_curvature,
    move_average,
    prepare_steps,
    raw_trajectory,
    smooth_velocity,
    spline,
    stop_distance,
    trajectory_curvature,
    trajectory_time,
    yaw_from_xy,
)
from lattune_core.config import config_from_dict
from lattune_core.errors import ConfigError
from lattune_core.io import drive_from_arrays
from lattune_core.reference import ReferencePath


def assert_double_eq(actual: float, expected: float) -> None:
    """gtest's EXPECT_DOUBLE_EQ: within 4 units in the last place."""
    assert abs(actual - expected) <= 4 * np.spacing(max(abs(expected), abs(actual)))


# -- test_mpc_utils.cpp: CalcStopDistance ------------------------------------------


def test_calc_stop_distance_as_autoware_tests_it() -> None:
    move, stop = 1.0, 0.0
    vx = [move, move, stop, move, move, move, stop, stop]
    x = np.arange(8.0)
    expected = [2.0, 1.0, 0.0, 3.0, 2.0, 1.0, 0.0, -1.0]
    assert [stop_distance(x, np.zeros(8), vx, i) for i in range(8)] == expected


# -- autoware_utils: calc_curvature --------------------------------------------------


@pytest.mark.parametrize(
    ("points", "expected"),
    [
        (((0.0, 0.0), (1.0, 0.0), (2.0, 0.0)), 0.0),
        (((0.0, 0.0), (1.0, 1.0), (2.0, 0.0)), -1.0),
        (((0.0, 0.0), (5.0, 5.0), (10.0, 0.0)), -0.2),
        (((0.0, 0.0), (-1.0, 1.0), (-2.0, 0.0)), 1.0),
        (((0.0, 0.0), (-5.0, 5.0), (-10.0, 0.0)), 0.2),
    ],
)
def test_calc_curvature_as_autoware_tests_it(points, expected) -> None:
    assert_double_eq(menger_curvature(*map(np.array, points)), expected)


def test_calc_curvature_refuses_coincident_points_and_the_trajectory_writes_zero() -> None:
    p1, p2 = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    for points in ((p1, p1, p1), (p1, p1, p2), (p1, p2, p1), (p1, p2, p2)):
        with pytest.raises(CurvatureError):
            menger_curvature(*points)
    # calcTrajectoryCurvature catches the throw: 0 there
    assert trajectory_curvature(np.zeros(5), np.zeros(5), 1).tolist() == [0.0] * 5


# -- test_lowpass_filter.cpp: MoveAverageFilter (the path filter) --------------------


def test_move_average_filter_as_autoware_tests_it() -> None:
    assert move_average(5, [1.0, 2.0, 3.0, 4.0]) is None
    assert move_average(0, [1.0, 3.0, 4.0, 6.0]).tolist() == [1.0, 3.0, 4.0, 6.0]
    assert move_average(1, [1.0, 3.0, 4.0, 6.0]).tolist() == [1.0, 8.0 / 3, 13.0 / 3, 6.0]
    six = [1.0, 3.0, 4.0, 6.0, 7.0, 10.0]
    expected = [1.0, 8.0 / 3, 21.0 / 5, 30.0 / 5, 23.0 / 3, 10.0]
    assert move_average(2, six).tolist() == expected
    assert move_average(3, [1.0] * 4).tolist() == [1.0] * 4
    assert move_average(4, six).tolist() == expected


# -- autoware_interpolation: spline (resampleMPCTrajectoryByDistance's) --------------

SPLINE_CASES = [
    ([0.0, 1.0, 2.0, 3.0, 4.0], [0.0, 1.5, 3.0, 4.5, 6.0], None, None),
    ([0.0, 1.0, 2.0, 3.0, 4.0], [0.0, 1.5, 3.0, 4.5, 6.0], [0.0, 0.7, 1.9, 4.0],
     [0.0, 1.05, 2.85, 6.0]),
    ([-1.5, 1.0, 5.0, 10.0, 15.0, 20.0], [-1.2, 0.5, 1.0, 1.2, 2.0, 1.0], None, None),
    ([-1.5, 1.0, 5.0, 10.0, 15.0, 20.0], [-1.2, 0.5, 1.0, 1.2, 2.0, 1.0], [0.0, 8.0, 18.0],
     [-0.076114, 1.001217, 1.573640]),
    ([0.0, 1.0], [0.0, 1.5], None, None),
    ([0.0, 1.0, 2.0], [0.0, 1.5, 3.0], None, None),
    ([-1.5, 1.0, 5.0], [-1.2, 0.5, 1.0], [-1.0, 0.0, 4.0], [-0.808769, -0.077539, 1.035096]),
    ([0.0, 1.0, 1.0001, 2.0, 3.0, 4.0], [0.0, 0.0, 0.1, 0.1, 0.1, 0.1],
     [0.0, 1.0, 1.5, 2.0, 3.0, 4.0], [0.0, 0.0, 158.738293, 0.1, 0.1, 0.1]),
]  # fmt: skip


@pytest.mark.parametrize(("keys", "values", "queries", "answers"), SPLINE_CASES)
def test_spline_as_autoware_tests_it(keys, values, queries, answers) -> None:
    queries = keys if queries is None else queries
    answers = values if answers is None else answers
    np.testing.assert_allclose(spline(keys, values, queries), answers, rtol=0, atol=1e-6)


# -- the helpers on closed-form cases --------------------------------------------------


def circle(radius: float, step: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    angle = np.arange(n) * step / radius
    return radius * np.sin(angle), radius * (1.0 - np.cos(angle))


@pytest.mark.parametrize("num", [1, 5, 15])
def test_a_20_m_circle_has_curvature_0_05_at_every_span(num) -> None:
    x, y = circle(20.0, 0.1, 200)
    np.testing.assert_allclose(trajectory_curvature(x, y, num), 0.05, rtol=1e-10)
    np.testing.assert_allclose(trajectory_curvature(x, -y, num), -0.05, rtol=1e-10)


def test_the_curvature_ends_copy_the_nearest_computed_value() -> None:
    x = np.arange(9.0)
    y = np.where(x > 4, (x - 4) ** 2, 0.0)
    k = trajectory_curvature(x, y, 2)
    assert k[0] == k[1] == k[2] and k[-1] == k[-2] == k[-3]
    # a span wider than half the trajectory is cut to ⌊(n − 1)/2⌋ = 4
    assert np.unique(trajectory_curvature(x, y, 10)).size == 1


def test_yaw_from_xy_is_the_tangent_of_a_circle() -> None:
    x, y = circle(20.0, 0.1, 50)
    yaw = yaw_from_xy(x, y, np.zeros(50))
    tangent = np.arange(50) * 0.1 / 20.0
    np.testing.assert_allclose(yaw[1:-1], tangent[1:-1], atol=1e-12)
    assert yaw[0] == yaw[1] and yaw[-1] == yaw[-2]


def test_the_trajectory_time_floors_the_speed_at_0_1_and_the_step_at_1e_4() -> None:
    x = np.array([0.0, 1.0, 2.0, 2.0, 3.0])
    t = trajectory_time(x, np.zeros(5), np.array([2.0, 0.0, 5.0, 5.0, 1.0]))
    np.testing.assert_allclose(np.diff(t), [0.5, 10.0, 1e-4, 0.2], rtol=0, atol=1e-12)


def test_the_velocity_filter_is_a_lag_of_tau_with_the_acceleration_limit() -> None:
    x = np.arange(0.0, 50.0, 0.1)
    planned = np.full_like(x, 10.0)
    v, t = smooth_velocity(x, np.zeros_like(x), planned, 3, 2.0, 2.0, 0.3)
    assert v[3] == v[4] == 2.0 and np.all(np.diff(v[4:]) >= 0) and v[-1] <= 10.0
    # the lag wants more than 2 m/s² from 2 m/s: the limit holds, dv = a dt, dt = ds / v
    dv = np.diff(v[4:40])
    np.testing.assert_allclose(dv, 2.0 * 0.1 / v[4:39], rtol=1e-12)
    # without the limit, one step of the lag: v + (1 − τ/(τ + dt)) (10 − v)
    v, _ = smooth_velocity(x, np.zeros_like(x), planned, 0, 2.0, 1e9, 0.3)
    dt = 0.1 / 2.0
    assert math.isclose(v[2], 2.0 + (1.0 - 0.3 / (0.3 + dt)) * 8.0, rel_tol=1e-12)
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)


# -- the per-step preparation ----------------------------------------------------------

PREPARE = {
    "horizon": 50,
    "prediction_dt": 0.1,
    "input_delay": 0.24,
    "min_prediction_length": 5.0,
    "ctrl_period": 0.03,
    "delay_steps": 8,
}


def curve_step(s: np.ndarray, at: float, kappa: float) -> np.ndarray:
    """θ(s) of a straight, then an arc of ``kappa`` from ``at`` (a curvature step)."""
    return np.where(s > at, (s - at) * kappa, 0.0)


def test_a_20_m_circle_gives_0_05_through_the_whole_preparation() -> None:
    s = np.arange(0.0, 300.0, 1.0)
    raw = raw_trajectory(s, s / 20.0, np.full_like(s, 8.0))
    ego = np.linspace(10.0, 200.0, 400)
    steps = prepare_steps(raw, s, s / 20.0, ego, np.full(400, 8.0), TrajectoryFilteringParam(),
                          **PREPARE)  # fmt: skip
    np.testing.assert_allclose(steps.k, 0.05, rtol=1e-5)
    np.testing.assert_allclose(steps.smooth_k, 0.05, rtol=1e-5)
    np.testing.assert_allclose(steps.delay_k, 0.05, rtol=1e-5)
    # at the planned speed throughout: DT 0.1 s, vx 8 m/s, the ego's heading, on the path
    np.testing.assert_allclose(steps.dt, 0.1)
    np.testing.assert_allclose(steps.vx, 8.0, rtol=1e-12)
    np.testing.assert_allclose(steps.heading, ego / 20.0, atol=1e-6)
    np.testing.assert_allclose(steps.lat_e, 0.0, atol=1e-6)
    np.testing.assert_allclose(steps.lat_c, 1.0, atol=1e-9)


@pytest.mark.parametrize("num", [5, 15])
def test_a_curvature_step_becomes_a_ramp_as_long_as_the_curvature_span(num) -> None:
    # knots every 0.1 m: the spline through them holds the step (with 1 m knots its own
    # curvature rings by up to 5 % of the step within a metre of it)
    s = np.arange(0.0, 300.0, 0.1)
    theta = curve_step(s, 100.0, 0.05)
    raw = raw_trajectory(s, theta, np.full_like(s, 10.0))
    param = TrajectoryFilteringParam(curvature_smoothing_num_traj=num)
    ego = np.arange(60.0, 140.0, 0.05)
    steps = prepare_steps(raw, s, theta, ego, np.full(len(ego), 10.0), param, **PREPARE)
    # κ at the ego's own point (delay_k[:, 0], the look-up at the nearest time)
    k = steps.delay_k[:, 0]
    half = num * param.traj_resample_dist
    before, after = ego < 100.0 - half - 1.0, ego > 100.0 + half + 1.0
    np.testing.assert_allclose(k[before], 0.0, atol=2e-4)
    np.testing.assert_allclose(k[after], 0.05, atol=2e-4)
    ramp = (ego > 100.0 - half + 0.3) & (ego < 100.0 + half - 0.3)
    assert np.all(np.diff(k[ramp]) > 0)
    # the ramp's ends are the span's: ±num·Δ around the step (the spline rounds the corner
    # over its 1 m knots)
    rising = ego[(k > 0.002) & (k < 0.048)]
    assert rising.min() == pytest.approx(100.0 - half, abs=0.6)
    assert rising.max() == pytest.approx(100.0 + half, abs=0.6)


def test_the_path_filter_rounds_the_step_over_its_window_and_moves_the_path() -> None:
    s = np.arange(0.0, 300.0, 1.0)
    theta = curve_step(s, 100.0, 0.05)
    raw = raw_trajectory(s, theta, np.full_like(s, 10.0))
    ego = np.arange(60.0, 140.0, 0.1)
    plain = prepare_steps(raw, s, theta, ego, np.full(len(ego), 10.0),
                          TrajectoryFilteringParam(), **PREPARE)  # fmt: skip
    smoothing = TrajectoryFilteringParam(enable_path_smoothing=True)
    smooth = prepare_steps(raw, s, theta, ego, np.full(len(ego), 10.0), smoothing, **PREPARE)
    # the average of ±2.5 m spreads the step over ±2.5 m, the curvature's ±1.5 m over ±4 m
    k, plain_k = smooth.delay_k[:, 0], plain.delay_k[:, 0]
    np.testing.assert_allclose(k[ego < 100.0 - 4.5], 0.0, atol=2e-4)
    np.testing.assert_allclose(k[ego > 100.0 + 4.5], 0.05, atol=2e-4)
    early = np.abs(ego - (100.0 - 2.2)) < 0.05
    assert np.all(k[early] > 0.002) and np.all(np.abs(plain_k[early]) < 5e-4)
    # on the arc the mean of the 2n + 1 points ±nΔ lies inside it by κ Δ² n (n + 1) / 6
    # (1 − cos φ ≈ φ²/2 averaged): the lateral error sees it
    inside = ego > 110.0
    np.testing.assert_allclose(smooth.lat_e[inside], -0.05 * 0.1**2 * 25 * 26 / 6, rtol=1e-3)
    assert np.abs(plain.lat_e).max() < 2e-3  # the spline through 1 m knots, at the corner


def test_the_horizon_is_timed_by_the_filtered_planned_speed() -> None:
    s = np.arange(0.0, 400.0, 1.0)
    raw = raw_trajectory(s, np.zeros_like(s), np.full_like(s, 15.0))
    param = TrajectoryFilteringParam()
    ego, speed = np.array([50.0]), np.array([5.0])
    steps = prepare_steps(raw, s, np.zeros_like(s), ego, speed, param, **PREPARE)
    # the same trajectory filtered by hand: 0.1 m points from the ego, ego's speed on its
    # segment, then the lag and limit; the horizon looked up at delay + i DT
    x = 50.0 + 0.1 * np.arange(1200)
    v, t = smooth_velocity(x, np.zeros_like(x), np.full_like(x, 15.0), 0, 5.0, 2.0, 0.3)
    when = 0.24 + 0.1 * np.arange(50)
    np.testing.assert_allclose(steps.vx[0], np.interp(when, t, v), rtol=1e-9)
    assert steps.vx[0, 0] > 5.0 and steps.vx[0, -1] < 15.0  # accelerating at ≤ 2 m/s²
    np.testing.assert_allclose(steps.delay_v[0], np.interp(0.03 * np.arange(8), t, v),
                               rtol=1e-9)  # fmt: skip


def test_the_last_point_stops_and_the_horizon_ends_on_it() -> None:
    s = np.arange(0.0, 201.0, 1.0)
    raw = raw_trajectory(s, np.zeros_like(s), np.full_like(s, 10.0))
    steps = prepare_steps(raw, s, np.zeros_like(s), np.array([40.0, 199.0]),
                          np.array([10.0, 3.0]), TrajectoryFilteringParam(), **PREPARE)  # fmt: skip
    # 160 m before the end the horizon ends before it: the planned 10 m/s throughout
    np.testing.assert_allclose(steps.vx[0], 10.0, rtol=1e-9)
    # 1 m before it, the horizon runs onto the point 100 s past the last one (vx 0 there):
    # the speed falls linearly, 1 % of the last point's a second, the curvature held
    assert steps.dt[1] == 0.1
    fall = np.diff(steps.vx[1, 10:]) / 0.1
    np.testing.assert_allclose(fall, fall[0], rtol=1e-6)
    assert -0.1 < fall[0] < 0.0
    np.testing.assert_allclose(fall[0] * 100.0, -steps.vx[1, 10] / (1.0 - (0.24 + 1.0 - 0.1) / 100),
                               rtol=0.05)  # fmt: skip


def test_a_low_speed_floors_the_time_at_0_1_m_s_and_stretches_dt() -> None:
    s = np.arange(0.0, 100.0, 1.0)
    raw = raw_trajectory(s, np.zeros_like(s), np.zeros_like(s))
    steps = prepare_steps(raw, s, np.zeros_like(s), np.array([20.0]), np.array([0.0]),
                          TrajectoryFilteringParam(), **PREPARE)  # fmt: skip
    # standing, planned 0: 5 m at the 0.1 m/s floor take 50 s, over 49 steps from the delay
    assert steps.dt[0] == pytest.approx((50.0 - 0.24) / 49, rel=1e-9)


def test_planned_speed_is_the_speed_at_the_first_arrival() -> None:
    t = np.arange(0.0, 10.0, 0.5)
    v = np.where(t < 4.0, 2.0, 0.0)
    s = np.concatenate([[0.0], np.cumsum(np.diff(t) * v[:-1])])
    ref = ReferencePath(np.array([0.0, 100.0]), np.zeros(2), np.zeros(2))
    drive = drive_from_arrays(t, s, v, 0 * t, 0 * t, 0 * t, ref)
    np.testing.assert_allclose(planned_speed(drive, np.array([0.0, 3.0, s[-1], 50.0])),
                               [2.0, 2.0, 0.0, 0.0])  # fmt: skip


# -- in the closed loop -------------------------------------------------------------


@pytest.fixture(scope="module")
def arc_drive():
    s_ref = np.arange(0.0, 400.0, 1.0)
    road = ReferencePath(s_ref, curve_step(s_ref, 60.0, 0.05), np.where(s_ref > 60, 0.05, 0.0))
    t = np.arange(0.0, 12.0, 1.0 / 30.0)
    v = 4.0 + 0.5 * t  # accelerating: the velocity filter's lag and limit act
    s = 20.0 + 4.0 * t + 0.25 * t**2
    theta, kappa, _ = road.sample(s)
    return drive_from_arrays(t, s, v, 0 * t + 0.3, theta, kappa, road)


def test_the_run_reads_the_param_files_trajectory_keys(arc_drive, shared_data) -> None:
    params = read_params(shared_data / "autoware" / "lateral_controller_defaults.param.yaml")
    base = params.replace({"qp_solver_type": "unconstraint_fast"})
    weights = weights_from_params(params)
    runs = {}
    for change in (
        {},
        {"traj_resample_dist": 0.2},
        {"curvature_smoothing_num_traj": 3},
        {"curvature_smoothing_num_ref_steer": 3},
        {"enable_path_smoothing": True},
        {"path_filter_moving_ave_num": 10, "enable_path_smoothing": True},
        {"mpc_acceleration_limit": 0.2},
        {"mpc_velocity_time_constant": 2.0},
    ):
        settings = MpcSettings.from_params(base.replace(change))
        inputs = kernel_inputs(arc_drive, settings, DelayLagPlant())
        runs[str(change)] = kernel_run(arc_drive, inputs, weights)[1]
    changes = [key for key in runs if key != "{}"]
    for key in changes:
        assert np.abs(runs[key] - runs["{}"]).max() > 1e-6, key


def test_the_reference_is_the_nodes_and_no_setting_names_another() -> None:
    # the earlier recorded-motion reference (the path's κ, the car's timing) is gone
    assert "reference" not in {f.name for f in dataclasses.fields(MpcSettings)}
    with pytest.raises(ConfigError, match=r"unknown setting\(s\) reference of autoware_mpc"):
        config_from_dict({"component": "autoware_mpc", "autoware_mpc": {"reference": "x"}})

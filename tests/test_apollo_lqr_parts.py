"""The controller's parts against Apollo's own unit tests, their numbers transcribed.

From wheelos/apollo-lite @ 81df115: ``control/common/interpolation_1d_test.cc``,
``common/filters/mean_filter_test.cc``, ``common/filters/digital_filter_test.cc`` and
``control/common/leadlag_controller_test.cc`` (its confs from the test conf's lon section).
``EXPECT_DOUBLE_EQ`` (4 ulp) is taken as 1e-15 relative, ``EXPECT_NEAR`` as written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lattune_core.components.apollo_lqr.filters import (
    DigitalFilter,
    LeadlagController,
    MeanFilter,
)
from lattune_core.components.apollo_lqr.interpolation import Interpolation1D
from lattune_core.components.apollo_lqr.reference import solve_lqr

ULPS = 1e-15


def test_interpolation_1d_normal() -> None:
    xy = [(0, 0), (15, 12), (30, 17)]
    estimator = Interpolation1D(xy)
    for x, y in xy:
        assert estimator.interpolate(x) == pytest.approx(y, abs=1e-10)
    assert estimator.interpolate(5) == pytest.approx(4.7777777777777777, rel=ULPS)
    assert estimator.interpolate(10) == pytest.approx(8.7777777777777786, rel=ULPS)
    assert estimator.interpolate(20) == pytest.approx(14.444444444444445, rel=ULPS)
    assert estimator.interpolate(-1) == 0
    assert estimator.interpolate(30) == 17


def test_interpolation_1d_unordered_and_the_gain_scheduler(shared_data: Path) -> None:
    xy = [(15, 12), (5, 5), (40, 25), (30, 17)]
    estimator = Interpolation1D(xy)
    for x, y in xy:
        assert estimator.interpolate(x) == pytest.approx(y, rel=ULPS)
    # interpolation_1d_test's gain_scheduler: the test conf's lateral-error scheduler
    scheduler = [(4.0, 1.0), (8.0, 0.6), (12.0, 0.4), (20.0, 0.3), (25.0, 0.2)]
    assert "ratio: 0.4" in (shared_data / "apollo/testdata/conf/control_conf.pb.txt").read_text()
    estimator = Interpolation1D(scheduler)
    for x, y in scheduler:
        assert estimator.interpolate(x) == pytest.approx(y, rel=ULPS)


def test_the_scheduler_is_linear_in_its_ratios() -> None:
    """bⱼ(v), the kernel's form of the curve, gives the curve itself."""
    estimator = Interpolation1D([(4.0, 1.0), (8.0, 0.6), (12.0, 0.2), (20.0, 0.1), (25.0, 0.05)])
    speeds = np.array([0.0, 4.0, 5.5, 9.0, 12.0, 17.3, 24.9, 25.0, 40.0])
    expected = [estimator.interpolate(v) for v in speeds]
    np.testing.assert_allclose(estimator.basis(speeds) @ estimator.y, expected, atol=1e-15)


@pytest.mark.parametrize(
    ("window", "inputs", "expected"),
    [
        (1, [4.0], 4.0),
        (2, [4.0, 1.0], 2.5),
        (5, [2.0], 2.0),
        (5, [-2.0], -2.0),
        (5, [3.0, 4.0], 3.5),
        (5, [-3.0, -4.0], -3.5),
        (5, [-3.0, 4.0], 0.5),
        (5, [-3.0, 4.0, 3.0], 3.0),
        (5, [-1.0, 0.0, 1.0, 2.0, 3.0], 1.0),
        (5, [-1.0, 0.0, 1.0, 2.0, 3.0, 4.0], 2.0),
    ],
)
def test_mean_filter(window: int, inputs: list[float], expected: float) -> None:
    mean_filter = MeanFilter(window)
    for value in inputs[:-1]:
        mean_filter.update(value)
    assert mean_filter.update(inputs[-1]) == pytest.approx(expected, rel=ULPS)


def test_mean_filter_same_number() -> None:
    mean_filter = MeanFilter(5)
    for _ in range(10):
        assert mean_filter.update(1.0) == 1.0


def test_digital_filter_moving_average() -> None:
    digital_filter = DigitalFilter([1.0, 0.0, 0.0], [0.25, 0.25, 0.25, 0.25])
    for i in range(4):
        assert digital_filter.filter(1.0) == pytest.approx((i + 1) * 0.25, rel=ULPS)
        assert list(digital_filter.x_values) == [1.0 if i >= j else 0.0 for j in range(4)]
    for _ in range(4, 100):
        assert digital_filter.filter(1.0) == pytest.approx(1.0, rel=ULPS)


def test_digital_filter_off() -> None:
    digital_filter = DigitalFilter([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    for value in [1.0] * 10 + list(np.random.default_rng(0).uniform(0, 2**31, 10)):
        assert digital_filter.filter(value) == 0.0


@pytest.mark.parametrize(
    ("conf", "inputs"),
    [
        # reverse_station_leadlag_conf: saturation 100, α 0.2, β 1, τ 0.1
        ((0.2, 1.0, 0.1, 100.0), [(0.0, 0.0), (0.1, 0.42), (-0.1, -0.42)]),
        # reverse_speed_leadlag_conf: saturation 30, α 0.35, β 1, τ 0.1
        (
            (0.35, 1.0, 0.1, 30.0),
            [(0.0, 0.0), (0.1, 0.2625), (-0.1, -0.2625), (500.0, 6.3), (-500.0, -6.3)],
        ),
    ],
)
def test_leadlag_controller(conf: tuple[float, ...], inputs: list[tuple[float, float]]) -> None:
    for error, expected in inputs:
        controller = LeadlagController(*conf, dt=0.01)  # Init then Reset
        assert controller.control(error, 0.01) == pytest.approx(expected, abs=1e-6)
    assert controller.control(100.0, 0.0) == controller.previous_output


def test_solve_lqr_stops_at_eps_or_max_iteration() -> None:
    """SolveLQRProblem: a converging P stops once its largest change is within eps, with the
    gain of the scalar DARE there; an undetectable growing one runs to max_iteration."""
    a, b, r = np.array([[0.5]]), np.array([[1.0]]), np.eye(1)
    k, converging = solve_lqr(a, b, np.array([[1.0]]), r, 1e-12, 50)
    p = (1 + 0.25 - 1 + np.sqrt((1 - 0.25 - 1) ** 2 + 4)) / 2  # P = a²P/(1 + P) + 1
    assert converging < 50
    assert k[0, 0] == pytest.approx(0.5 * p / (1 + p), rel=1e-12)
    _, growing = solve_lqr(np.array([[1.0]]), np.array([[0.0]]), np.eye(1), r, 1e-3, 50)
    assert growing == 50

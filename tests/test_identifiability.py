"""One Gauss–Newton covariance: undetermined weights come out undetermined, never best."""

from __future__ import annotations

import numpy as np
import pytest

from lattune_bench.samples import (
    PLANTED_DT,
    PLANTED_NOISE,
    PLANTED_OFFSET,
    PLANTED_ROAD,
    PLANTED_SAMPLES,
    PLANTED_SPEED,
    PLANTED_WEIGHTS,
    SensorNoise,
    clothoid_road,
    planted_drive,
)
from lattune_core import TuningProblem, tune
from lattune_core.components.paper_mpc import CHANNELS
from lattune_core.components.paper_mpc.settings import (
    P0,
    WEIGHT_NAMES,
    PlannerSettings,
    weight_bounds,
)
from lattune_core.evaluate.evaluator import SerialEvaluator
from lattune_core.explain.identifiability import (
    autocorrelation_time,
    gauss_newton_covariance,
    identifiability,
    informative_rows,
    residual_jacobian_log,
)
from lattune_core.tuners.ml import covariance_report
from lattune_core.tuning import TuningSession

from conftest import fastest_backend


def evaluator_on(drive) -> SerialEvaluator:
    evaluator = SerialEvaluator()
    evaluator.prepare([drive], PlannerSettings(), "fast")
    return evaluator


def test_a_null_direction_makes_its_weights_undetermined_and_leaves_the_rest_exact() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(200, 3))
    # θ₂ and θ₃ enter only as θ₂ + θ₃: the direction (0, 0, 1, −1) is null
    jac = np.column_stack([a[:, 0], a[:, 1], a[:, 2], a[:, 2]])
    r = rng.normal(scale=0.1, size=200)
    cov = gauss_newton_covariance(r, jac)
    assert cov.rank == 3
    np.testing.assert_array_equal(cov.determined, [True, True, False, False])
    assert np.all(np.isinf(cov.std_error[2:])) and np.all(np.isfinite(cov.std_error[:2]))
    # the determined ones: as ordinary least squares on the identifiable reparametrisation
    reduced = a
    sigma2 = float(r @ r) / (200 - 3)
    expected = np.sqrt(np.diag(sigma2 * np.linalg.inv(reduced.T @ reduced))[:2])
    np.testing.assert_allclose(cov.std_error[:2], expected, rtol=1e-10)
    assert cov.sigma2 == pytest.approx(sigma2)


def test_rows_that_measure_nothing_do_not_shrink_sigma2() -> None:
    rng = np.random.default_rng(1)
    jac = rng.normal(size=(100, 2))
    r = rng.normal(size=100)
    padded_jac = np.vstack([jac, np.zeros((300, 2))])
    padded_r = np.concatenate([r, np.zeros(300)])
    rows = np.arange(400) < 100
    a = gauss_newton_covariance(r, jac)
    b = gauss_newton_covariance(padded_r, padded_jac, rows)
    assert b.rows == 100 and b.sigma2 == pytest.approx(a.sigma2)
    np.testing.assert_allclose(b.std_error, a.std_error)


def test_informative_rows_are_the_measured_channels_after_the_start(planted) -> None:
    rows = informative_rows([planted], CHANNELS).reshape(-1, 4)
    assert not rows[0].any() and not rows[:, 3].any() and rows[1:, :3].all()


def test_a_weight_the_drive_cannot_determine_comes_out_undetermined(test_track_lm) -> None:
    """lm on the test track: the drive determines two directions of the four free weights,
    and w_kappa alone is one of the null directions; pinv used to give it the smallest
    standard error of all (9.7e-10)."""
    report = test_track_lm.extra["identifiability"]
    assert report["rank"] == 2
    assert "w_kappa" in report["not_identifiable"]
    assert report["std_error_log"]["w_kappa"] == np.inf
    for name in report["not_identifiable"]:
        assert report["std_error"][name] == np.inf
    eigenvalues = np.array(report["eigenvalues"])
    assert np.sum(eigenvalues > 1e-6 * eigenvalues[0]) == 2


def test_holding_none_never_makes_a_weight_look_better_determined(planted, planted_lm) -> None:
    """Freeing the scale adds the null direction log p + c·1: every weight loses its
    standard error; with w_u held they are all finite on the planted log."""
    weights = planted_lm.weights
    on_planted = evaluator_on(planted)
    held = identifiability(on_planted, weights, np.array(WEIGHT_NAMES) != "w_u")
    free = identifiability(on_planted, weights, np.ones(5, dtype=bool))
    assert held["not_identifiable"] == [] and held["rank"] == 4
    assert all(np.isfinite(v) for v in held["std_error_log"].values())
    assert free["not_identifiable"] == list(WEIGHT_NAMES)
    for name, se in held["std_error_log"].items():
        assert free["std_error_log"][name] >= se


def test_ml_reports_the_same_covariance_as_the_identifiability_report(planted, planted_lm):
    """At the lm optimum on the planted log, where all four free weights are determined."""
    problem = TuningProblem(planted, backend=fastest_backend())
    session = TuningSession(problem)
    report = covariance_report(session, problem.free_from_weights(planted_lm.weights), 1e-4)
    ident = planted_lm.extra["identifiability"]
    assert ident["not_identifiable"] == []
    for name, std in report["std_weights"].items():
        assert np.isfinite(std) and std == pytest.approx(ident["std_error"][name], rel=1e-6)
    # Cov(p) = D Cov(p̃) D with D = dp/dp̃, the tanh substitution's Jacobian
    cov_q = np.array(report["covariance_p_tilde"])
    cov_p = np.array(report["covariance_weights"])
    dp = problem.transform.jacobian(problem.transform.to_free(planted_lm.weights))[
        problem.free_mask
    ]
    np.testing.assert_allclose(cov_q * np.outer(dp, dp), cov_p, rtol=1e-8)


# --------------------------------------------------------------------------- correlated residuals


def test_autocorrelation_time_of_white_and_ar1_series() -> None:
    rng = np.random.default_rng(4)
    assert autocorrelation_time(rng.standard_normal(2000)) == 1.0  # white: exactly 1
    rho = 0.9
    ar = np.zeros(20000)
    kick = rng.standard_normal(ar.size)
    for k in range(1, ar.size):
        ar[k] = rho * ar[k - 1] + kick[k]
    assert autocorrelation_time(ar) == pytest.approx((1 + rho) / (1 - rho), rel=0.15)


def test_white_residuals_give_the_independent_numbers(planted, planted_lm) -> None:
    """The planted log's noise is white: at lm's optimum every τ is 1 and the report is the
    one that treats the rows as independent, bit for bit."""
    ident = planted_lm.extra["identifiability"]
    assert ident["autocorrelation_time"] == {"d": [1.0], "theta": [1.0], "kappa": [1.0]}
    assert ident["effective_rows"] == ident["rows"]
    evaluator = evaluator_on(planted)
    r, jac = residual_jacobian_log(evaluator, planted_lm.weights)
    free = TuningProblem(planted).free_mask
    independent = gauss_newton_covariance(r, jac[:, free], informative_rows([planted], CHANNELS))
    assert ident["covariance_log"] == independent.matrix.tolist()
    noise = planted_lm.diagnosis.details["noise"]
    assert noise["sigma2"] == planted_lm.cost_final / ident["rows"]


AR1_RHO = 0.95
AR1_DRAWS = 20
TRUE_WEIGHTS = PLANTED_WEIGHTS * P0[4] / PLANTED_WEIGHTS[4]  # w_u held at its start value
AR1_HELD = ("w_theta", "w_kappa", "w_u")  # w_d and w_κ̇ free: both determined by the drive


def ar1_draw(seed: int):
    """The planted chicane driven by the planted weights, recorded with AR(1) noise (ρ = 0.95
    per 0.1 s sample) of the planted log's size on d, θ, κ."""
    noise = SensorNoise(
        white=(0.0, 0.0, 0.0),
        drift=PLANTED_NOISE.white,
        drift_time=-PLANTED_DT / np.log(AR1_RHO),
    )
    t = np.arange(PLANTED_SAMPLES) * PLANTED_DT
    drive, _ = planted_drive(
        clothoid_road(PLANTED_ROAD),
        t,
        PLANTED_SPEED,
        PLANTED_OFFSET,
        PLANTED_WEIGHTS,
        noise,
        np.random.default_rng(seed),
        backend=fastest_backend(),
    )
    return drive


def test_standard_errors_cover_the_spread_of_weights_tuned_on_ar1_noise() -> None:
    """20 noise draws tuned from the true weights: the reported standard errors (from the
    residuals' autocorrelation) match the spread of the tuned log-weights, and 95 % intervals
    cover them; the independent ones are several times too small."""
    estimates, reported, independent = [], [], []
    for seed in range(AR1_DRAWS):
        drive = ar1_draw(100 + seed)
        problem = TuningProblem(
            drive, bounds=weight_bounds(p0=TRUE_WEIGHTS), held=AR1_HELD, backend=fastest_backend()
        )
        result = tune(problem, "lm", max_iter=100)
        ident = result.extra["identifiability"]
        names = [n for n, f in zip(WEIGHT_NAMES, problem.free_mask, strict=True) if f]
        estimates.append(np.log(result.weights[problem.free_mask]))
        reported.append([ident["std_error_log"][n] for n in names])
        r, jac = residual_jacobian_log(evaluator_on(drive), result.weights)
        rows = informative_rows([drive], CHANNELS)
        plain = gauss_newton_covariance(r, jac[:, problem.free_mask], rows)
        independent.append(plain.std_error)
    estimates, reported, independent = map(np.array, (estimates, reported, independent))
    spread = estimates.std(axis=0, ddof=1)
    typical = np.median(reported, axis=0)
    np.testing.assert_array_less(0.6 * typical, spread)
    np.testing.assert_array_less(spread, 1.6 * typical)
    inside = np.abs(estimates - estimates.mean(axis=0)) <= 1.96 * reported
    assert np.all(inside.mean(axis=0) >= 0.85)
    assert np.all(spread > 2.5 * np.median(independent, axis=0))

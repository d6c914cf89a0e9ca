"""Tuners lower the cost from p₀, keep the best, honour stop and limits; the planted log."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from lattune_core import TuningProblem, available_tuners, tune
from lattune_core.bounds import TanhBounds
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import (
    P0,
    P_MAX,
    P_MIN,
    WEIGHT_NAMES,
    PlannerSettings,
    weight_bounds,
)
from lattune_core.errors import ConfigError
from lattune_core.evaluate.evaluator import SerialEvaluator, Want
from lattune_core.tuning import IterationInfo, make_options

from conftest import fastest_backend

BUDGET = {
    "gd": {"max_iter": 3},
    "lm": {"max_nfev": 4},
    "ml": {"max_iter": 3},
    "ukf": {"checkpoints": 4},
    # the global tuners: two or three generations, then a short lm polish
    "de": {"max_evaluations": 150, "polish_max_nfev": 5},
    "cmaes": {"max_evaluations": 100, "polish_max_nfev": 5},
}
TUNERS = sorted(available_tuners())


def planted_weights(drive) -> np.ndarray:
    return np.array([float(drive.metadata[f"planted_{name}"]) for name in WEIGHT_NAMES])


def test_registry_lists_the_paper_tuners() -> None:
    assert {"gd", "ukf", "ml"} <= set(available_tuners())


def test_unknown_tuner_and_option_are_refused(test_track) -> None:
    problem = TuningProblem(test_track)
    with pytest.raises(ConfigError, match="unknown tuner"):
        tune(problem, "simplex")
    with pytest.raises(ConfigError, match="learning_rat"):
        tune(problem, "gd", {"learning_rat": 1.0})


def test_tanh_substitution_round_trips_and_stays_inside() -> None:
    t = TanhBounds(P_MIN, P_MAX)
    np.testing.assert_allclose(t.to_weights(t.to_free(P0)), P0, rtol=1e-9)
    for q in (-50.0, 50.0):
        p = t.to_weights(np.full(5, q))
        assert np.all(p >= P_MIN) and np.all(p <= P_MAX)


@pytest.mark.parametrize("method", TUNERS)
def test_each_tuner_lowers_the_cost_on_the_test_track(test_track, method: str) -> None:
    problem = TuningProblem(test_track, backend=fastest_backend())
    seen: list[IterationInfo] = []
    result = tune(problem, method, BUDGET.get(method), callback=seen.append)
    assert result.cost_final < result.cost_initial
    assert np.all(result.weights >= P_MIN) and np.all(result.weights <= P_MAX)
    assert np.all(np.isfinite(result.weights))
    # the reported best is the real closed-loop cost of the reported weights
    rerun = closed_loop(test_track, problem.settings, result.weights, backend=problem.backend)
    assert rerun.cost == pytest.approx(result.cost_final, rel=1e-9)
    assert seen and [i.iteration for i in seen] == list(range(1, len(seen) + 1))
    assert all(b.best_cost >= a.best_cost for a, b in zip(seen[1:], seen, strict=False))
    assert result.evaluations >= len(seen)


@pytest.mark.slow  # a few hundred iterations of gd, twice: end to end
def test_barzilai_borwein_steps_cross_the_plateau_where_the_line_search_stops(test_track):
    """On the test track steepest descent settles on a saddle plateau (J ≈ 36.33); BB steps,
    which use the curvature seen along the last step, keep going down it. When they leave
    it for J ≈ 34.6 depends on rounding (after 117 to 260 iterations for starts 1e−9
    apart), so this asserts only that they get below where the line search stopped."""
    problem = TuningProblem(test_track, backend=fastest_backend())
    armijo = tune(problem, "gd")
    assert armijo.message.startswith("converged") and armijo.cost_final > 36.0
    bb = tune(problem, "gd", {"step_rule": "bb", "tolerance": 0.0, "max_iter": 200})
    assert bb.cost_final < armijo.cost_final - 0.01
    assert np.all(bb.weights >= P_MIN) and np.all(bb.weights <= P_MAX)
    with pytest.raises(ConfigError, match="per_parameter_lr does not combine"):
        tune(problem, "gd", {"step_rule": "bb", "per_parameter_lr": True})


@pytest.mark.slow
def test_reference_backend_gradient_step_lowers_the_cost(planted) -> None:
    """The paper's path end to end: CasADi planner, numerical gradient, one GD step (on the
    shorter of the sample drives: twelve runs of the reference planner; the explanation's
    75 more, from finite differences too, are test_finite_differences' subject)."""
    problem = TuningProblem(planted, backend="casadi", held=())
    options = {"max_iter": 1, "gradient": "central", "step_rule": "fixed"}
    result = tune(problem, "gd", options, explain=False)
    assert result.cost_final < result.cost_initial
    assert result.evaluations == 1 + 10 + 1  # start, central differences of 5 weights, step


def test_planted_weights_are_recovered_to_the_noise_floor(planted, planted_lm) -> None:
    backend = fastest_backend()
    floor = closed_loop(planted, PlannerSettings(), planted_weights(planted), backend=backend).cost
    problem = TuningProblem(planted, backend=backend)
    best = min(tune(problem, "ml").cost_final, planted_lm.cost_final)
    assert best <= 2.0 * floor


def test_stop_event_keeps_the_best_so_far(test_track) -> None:
    stop = threading.Event()

    def on_iteration(info: IterationInfo) -> None:
        if info.iteration == 2:
            stop.set()

    problem = TuningProblem(test_track, backend=fastest_backend())
    result = tune(problem, "gd", {"tolerance": 0.0}, callback=on_iteration, stop=stop)
    assert result.interrupted
    assert result.iterations == 2
    assert result.cost_final <= result.cost_initial


# the global tuners' generations small: two of them are what the limit is about
SMALL_POPULATION = {"de": {"popsize": 4}, "cmaes": {"popsize": 4}}


@pytest.mark.parametrize("method", TUNERS)
def test_iteration_limit_applies_to_every_tuner(test_track, method: str) -> None:
    problem = TuningProblem(test_track, backend=fastest_backend())
    result = tune(problem, method, SMALL_POPULATION.get(method), max_iter=2)
    assert result.iterations == 2 and not result.interrupted
    assert "iteration limit" in result.message
    assert len(result.history) == 2


def test_bad_bounds_are_refused_with_the_reason() -> None:
    with pytest.raises(ConfigError, match="w_theta: need lower < start < upper"):
        weight_bounds(p0=P0, p_min=np.array([1e-6, 1.0, 1e-6, 1e-6, 1e-6]), p_max=P_MAX)


@pytest.mark.parametrize("method", ["gd", "lm", "ml", "ukf"])
def test_one_iteration_is_one_accepted_update_for_every_tuner(planted, method: str) -> None:
    """With max_iter = 1 every tuner moves once and reports that move (not the start).

    The UKF's move is its estimate at the first checkpoint, which need not cost less
    than the start (a filter does not descend); the best-so-far rule then keeps p₀."""
    from lattune_core.tuning import Status

    problem = TuningProblem(planted, backend=fastest_backend())
    seen: list[IterationInfo] = []
    result = tune(problem, method, max_iter=1, callback=seen.append)
    assert result.status == Status.ITERATION_LIMIT and not result.success
    assert result.nit == 1 and [i.iteration for i in seen] == [1]
    assert not np.array_equal(seen[0].weights, result.initial_weights)
    assert result.nfev >= 2 and result.njev >= (1 if method != "ukf" else 0)
    if method != "ukf":
        assert seen[0].cost < result.cost_initial  # the reported point is the accepted one
        assert result.cost_final == seen[0].cost


def test_a_converged_tuner_reports_success(planted_lm) -> None:
    from lattune_core.tuning import Status

    result = planted_lm
    assert result.success and result.status == Status.DONE
    assert result.nit == len(result.history) and result.nfev > result.nit


class WantsSeen(SerialEvaluator):
    """Serial, noting what every evaluation asks for."""

    def __init__(self) -> None:
        super().__init__()
        self.wants: list[Want] = []

    def _evaluate(self, weights, *, want, should_stop=None):
        self.wants.append(want)
        return super()._evaluate(weights, want=want, should_stop=should_stop)


def test_lm_steps_from_the_normal_equations_in_this_process_too(test_track) -> None:
    """With exact sensitivities lm asks every drive for JᵀJ and Jᵀr here as on a cluster,
    however short the drive (it once stepped from r and ∂r/∂q in this process, from the
    normal equations on a cluster: other steps, weights 6 % apart); finite differences keep
    r. The option that chose between the two is retired."""
    short = dataclasses.replace(
        test_track,
        **{k: getattr(test_track, k)[:120] for k in ("t", "s", "v", "d", "theta", "kappa")},
        reference_index=test_track.reference_index[:120],
    )
    exact = WantsSeen()
    result = tune(TuningProblem(short), "lm", {"max_nfev": 3}, evaluator=exact, explain=False)
    assert result.extra["normal_equations"] and result.cost_final < result.cost_initial
    sensitive = [w for w in exact.wants if w.sensitivities]
    assert sensitive and all(w.normal and not (w.jacobian or w.residuals) for w in sensitive)
    assert result.njev == len(sensitive)
    central = WantsSeen()
    tune(TuningProblem(short), "lm", {"max_nfev": 2, "gradient": "central"},
         evaluator=central, explain=False)  # fmt: skip
    assert any(w.residuals for w in central.wants)
    assert not any(w.normal for w in central.wants)
    # the retired option, in every config saved while it chose the path, loads and does nothing
    assert make_options("lm", {"normal_equations": "off", "max_nfev": 3}) == make_options(
        "lm", {"max_nfev": 3}
    )
    with pytest.raises(ConfigError, match="unknown option"):
        make_options("lm", {"normal_equation": "off"})

"""Finite-difference sensitivities for a component without its own: within the bounds, one
population through the evaluator, counted in nfev and against every budget, and giving
identifiability and a diagnosis.

The component is the paper planner's record with a backend whose ``sensitivities`` is None
(the fast kernel's runs, counted), registered at run time, so every run is a real one.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Iterator

import numpy as np
import pytest

from lattune_core import TuningProblem, tune
from lattune_core.bounds import WeightBounds
from lattune_core.components import register, unregister
from lattune_core.components.paper_mpc import COMPONENT as PAPER
from lattune_core.components.paper_mpc import fast
from lattune_core.evaluate.evaluator import (
    GRADIENT,
    JACOBIAN,
    NORMAL,
    SerialEvaluator,
    ThreadedEvaluator,
    Want,
)
from lattune_core.evaluate.finite_differences import STEP, Steps
from lattune_core.explain.identifiability import identifiability
from lattune_core.sim import Simulation
from lattune_core.tuning import Status


class Loops:
    """The closed-loop runs the backend made, and the size of each call."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.calls: list[int] = []

    def add(self, n: int) -> None:
        with self.lock:
            self.calls.append(n)

    @property
    def runs(self) -> int:
        return sum(self.calls)

    def reset(self) -> None:
        with self.lock:
            self.calls.clear()


LOOPS = Loops()


def _run(drive, sim, theta, should_stop=None):
    LOOPS.add(1)
    return fast.BACKEND.run(drive, sim, theta, should_stop)


def _run_many(drive, sim, thetas, should_stop=None):
    LOOPS.add(len(thetas))
    return fast.BACKEND.run_many(drive, sim, thetas, should_stop)


BACKEND = dataclasses.replace(
    fast.BACKEND, name="counted", run=_run, run_many=_run_many, sensitivities=None
)
NAME = "numerical_paper"
COMPONENT = dataclasses.replace(
    PAPER, name=NAME, backends={"counted": f"{__name__}:BACKEND"}, default_backend="counted"
)


@pytest.fixture(scope="module", autouse=True)
def registered() -> Iterator[None]:
    register(COMPONENT)
    yield
    unregister(NAME)


@pytest.fixture
def loops() -> Loops:
    LOOPS.reset()
    return LOOPS


def evaluator(drive, cls=SerialEvaluator, **options):
    """An evaluator of the component without sensitivities on ``drive``."""
    made = cls(**options)
    made.prepare([drive], Simulation.of(PAPER.settings(), NAME), "counted")
    return made


BOUNDS = WeightBounds(PAPER.p0, PAPER.p_min, PAPER.p_max, PAPER.weight_names)


def test_a_plan_steps_centrally_inside_and_one_sided_at_a_bound_never_beyond() -> None:
    steps = Steps.of(BOUNDS, free=np.array([True, True, True, False, True]))
    theta = PAPER.p0.copy()
    theta[1] = PAPER.p_max[1] * np.exp(-0.5 * STEP)  # closer to its upper bound than a step
    theta[2] = PAPER.p_min[2]  # on its lower bound
    plan = steps.plan(theta)
    assert list(plan.columns) == [0, 1, 2, 4] and len(plan.points) == 8
    assert np.all(plan.points >= PAPER.p_min) and np.all(plan.points <= PAPER.p_max)
    np.testing.assert_array_equal(plan.points[:, 3], theta[3])  # held: never moved
    # f(θ) = Σ cᵢ (log θᵢ)³ + θᵢ: the derivative of a smooth function to O(h²), at the bounds too
    c = np.array([0.3, -1.2, 2.0, 0.7, 1.5])

    def f(p: np.ndarray) -> float:
        return float(np.sum(c * np.log(p) ** 3 + p))

    exact = 3 * c * np.log(theta) ** 2 / theta + 1.0
    numeric = plan.derivative(np.asarray(f(theta)), [np.asarray(f(p)) for p in plan.points], 5)
    np.testing.assert_allclose(numeric[[0, 1, 2, 4]], exact[[0, 1, 2, 4]], rtol=1e-6)
    assert numeric[3] == 0.0


def test_differences_match_the_exact_sensitivities_of_the_fast_kernel(planted) -> None:
    """The paper planner has exact sensitivities: asked numerically, the same quantities
    come from differences of whole runs, to the differences' accuracy."""
    exact_evaluator = SerialEvaluator()
    exact_evaluator.prepare([planted], PAPER.settings(), "fast")
    theta = PAPER.p0 * np.array([2.0, 0.5, 1.5, 1.0, 1.0])
    for want in (JACOBIAN, GRADIENT, NORMAL):
        (exact,) = exact_evaluator.evaluate(theta, want=want)
        (numeric,) = exact_evaluator.evaluate(theta, want=dataclasses.replace(want, numerical=True))
        assert numeric.numerical and not exact.numerical and numeric.cost == exact.cost
        assert numeric.closed_loops == 1 + 2 * len(theta)  # the centre and two per parameter
        if want.jacobian:  # ∂r/∂log θ, whose columns compare (w_u's ∂r/∂θ is 10⁶ larger)
            log_exact, log_numeric = exact.jacobian * theta, numeric.jacobian * theta
            assert np.abs(log_numeric - log_exact).max() <= 1e-5 * np.abs(log_exact).max()
        if want.gradient:
            close_in_log(numeric.gradient, exact.gradient, theta)
        if want.normal:
            close_in_log(numeric.normal.jtr, exact.normal.jtr, theta)


def close_in_log(numeric: np.ndarray, exact: np.ndarray, theta: np.ndarray) -> None:
    """Equal as derivatives in log θ, to 1e−5 of the largest."""
    scale = np.abs(exact * theta).max()
    np.testing.assert_allclose(numeric * theta, exact * theta, rtol=0, atol=1e-5 * scale)


def test_the_points_go_as_one_population_and_every_evaluator_gives_the_same_numbers(
    planted, loops: Loops
) -> None:
    theta = PAPER.p0 * 1.3
    serial = evaluator(planted)
    loops.reset()
    (alone,) = serial.evaluate(theta, want=JACOBIAN)
    assert loops.calls == [1 + 2 * len(theta)]  # the centre and its points: one batch
    assert alone.numerical and alone.closed_loops == loops.runs
    with evaluator(planted, ThreadedEvaluator, threads=2) as threaded:
        (spread,) = threaded.evaluate(theta, want=JACOBIAN)
    np.testing.assert_array_equal(spread.jacobian, alone.jacobian)
    np.testing.assert_array_equal(spread.residuals, alone.residuals)
    # a centre already made is not run again
    loops.reset()
    (again,) = serial.evaluate(theta, want=JACOBIAN, centres=[alone])
    assert loops.runs == 2 * len(theta) and again.closed_loops == loops.runs
    np.testing.assert_array_equal(again.jacobian, alone.jacobian)
    assert Want(residuals=True).within(again.want)


def test_lm_spends_at_most_max_nfev_closed_loop_runs_counting_its_differences(
    planted, loops: Loops
) -> None:
    """As SciPy's MINPACK lm and approx_fprime count them: every run of a finite-difference
    Jacobian is one of max_nfev, r at the start the first."""
    problem = TuningProblem(planted, component=NAME)
    k = int(problem.free_mask.sum())
    result = tune(problem, "lm", {"max_nfev": 10}, explain=False, best_runs=True)
    # the start (1), a Jacobian (2k) and a step (1): the next Jacobian would pass 10
    assert result.nfev <= 10 < result.nfev + 2 * k
    assert loops.runs == result.nfev  # every closed loop made is counted
    assert result.njev == 1 and result.status == Status.BUDGET
    assert result.extra["gradients"].startswith("numerical: central differences")
    # a larger budget: more steps, still within it
    loops.reset()
    longer = tune(problem, "lm", {"max_nfev": 30}, explain=False, best_runs=True)
    assert loops.runs == longer.nfev <= 30 and longer.njev > 1
    assert longer.cost_final < result.cost_initial


@pytest.mark.parametrize("method", ["cmaes", "de"])
def test_a_global_search_and_its_polish_stay_within_max_evaluations(
    planted, loops: Loops, method: str
) -> None:
    problem = TuningProblem(planted, component=NAME)
    result = tune(problem, method, {"max_evaluations": 200, "popsize": 6}, explain=False)
    assert result.nfev <= 200
    assert "polish" in result.extra and result.njev >= 1
    # the closed loops made: the tuner's, and the best weights' runs made once more at the
    # end for the result (the best was found by an evaluation that kept only its cost)
    assert result.cost_final < result.cost_initial
    assert loops.runs == result.nfev + len(problem.drives)


def test_identifiability_and_diagnosis_come_from_the_differences(planted) -> None:
    theta = PAPER.p0 * np.array([2.0, 0.5, 1.5, 1.0, 1.0])
    free = np.array([True, True, True, True, False])
    numeric = identifiability(evaluator(planted), theta, free)
    exact_evaluator = SerialEvaluator()
    exact_evaluator.prepare([planted], PAPER.settings(), "fast")
    exact = identifiability(exact_evaluator, theta, free)
    assert numeric["available"] and numeric["numerical"] and not exact["numerical"]
    assert numeric["rank"] == exact["rank"]
    for name, value in exact["std_error_log"].items():
        assert numeric["std_error_log"][name] == pytest.approx(value, rel=1e-3), name
    result = tune(TuningProblem(planted, component=NAME), "lm", {"max_nfev": 20})
    assert result.extra["identifiability"]["available"]
    assert result.diagnosis is not None and result.diagnosis.details["checked"]
    assert any("matters most" in line for line in result.diagnosis.explanations)
    assert "gradients" in result.extra


def test_the_batch_output_and_the_results_notes_say_the_gradients_are_numerical(
    planted, planted_path, capsys: pytest.CaptureFixture[str]
) -> None:
    from lattune_core.config import config_from_dict
    from lattune_tui.batch import run_batch
    from lattune_tui.screens.results import result_notes

    config = config_from_dict(
        {"component": NAME, "tuner": "lm", "tuners": {"lm": {"max_nfev": 12}}}
    )
    assert run_batch([planted_path], None, config, evaluator="serial") == 0
    printed = capsys.readouterr().out.splitlines()
    said = [line for line in printed if line.startswith("gradients: numerical: central")]
    assert len(said) == 1 and "the counted backend computes no sensitivities" in said[0]
    result = tune(TuningProblem(planted, component=NAME), "lm", {"max_nfev": 12}, explain=False)
    notes = result_notes(result, [planted])
    assert f"gradients: {result.extra['gradients']}" in notes

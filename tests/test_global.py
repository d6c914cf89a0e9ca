"""Global search: from a far start de, cmaes and --starts find the planted basin, lm does not."""

from __future__ import annotations

import itertools
import threading

import numpy as np
import pytest

from lattune_core import TuningProblem, tune
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import (
    P_MAX,
    P_MIN,
    WEIGHT_NAMES,
    PlannerSettings,
    weight_bounds,
)
from lattune_core.evaluate.evaluator import ThreadedEvaluator
from lattune_core.tuners import GLOBAL_DEFAULT
from lattune_core.tuning import IterationInfo, Status

FAR = np.array([1e4, 1e-5, 1e-5, 1e-5, 2e-6])
LOCAL_BEST_ON_TEST_TRACK = 34.63  # where lm, ml and gd (bb) stop from p0


@pytest.fixture(scope="module")
def far_problem(planted) -> TuningProblem:
    return TuningProblem(planted, bounds=weight_bounds(p0=FAR))


@pytest.fixture(scope="module")
def floor(planted) -> float:
    weights = np.array([float(planted.metadata[f"planted_{n}"]) for n in WEIGHT_NAMES])
    return closed_loop(planted, PlannerSettings(), weights).cost


def test_lm_alone_stays_at_the_far_start(far_problem) -> None:
    result = tune(far_problem, "lm")
    assert result.cost_final == result.cost_initial


@pytest.mark.parametrize(
    ("method", "options", "starts"),
    [("de", {"max_evaluations": 400}, 0), ("cmaes", {"max_evaluations": 400}, 0), ("lm", {}, 4)],
)
def test_global_search_from_the_far_start_reaches_the_planted_cost(
    far_problem, floor: float, method: str, options: dict, starts: int
) -> None:
    seen: list[IterationInfo] = []
    with ThreadedEvaluator() as evaluator:
        result = tune(
            far_problem, method, options, callback=seen.append, evaluator=evaluator, starts=starts
        )
    assert result.cost_final <= 1.05 * floor < result.cost_initial
    assert np.all(result.weights > P_MIN) and np.all(result.weights < P_MAX)
    assert [i.iteration for i in seen] == list(range(1, result.nit + 1))
    assert all(b.best_cost <= a.best_cost for a, b in itertools.pairwise(seen))
    if starts:
        report = result.extra["starts"]
        assert len(report) == starts + 1 and report[0]["cost"] == report[0]["cost_initial"]
        assert result.cost_final == min(s["cost"] for s in report)
        assert [h[0] for h in result.history] == list(range(1, result.nit + 1))
    else:
        assert result.nfev <= 400 + 60 + 200  # the budget, one generation over at most, polish


@pytest.mark.slow  # 600 closed-loop runs: the global search's reason to exist, end to end
def test_the_default_global_method_beats_the_local_tuners_on_the_test_track(test_track) -> None:
    with ThreadedEvaluator() as evaluator:
        result = tune(
            TuningProblem(test_track), GLOBAL_DEFAULT, {"max_evaluations": 600}, evaluator=evaluator
        )
    assert result.cost_final < LOCAL_BEST_ON_TEST_TRACK
    assert result.status == Status.BUDGET and "polish" in result.message


def test_starts_are_reproducible_with_a_seed(far_problem) -> None:
    from lattune_core.tuning import spread_starts

    a, b = spread_starts(far_problem, 5, seed=3), spread_starts(far_problem, 5, seed=3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, spread_starts(far_problem, 5, seed=4))
    assert np.all(a[:, -1] == FAR[-1])  # the held weight keeps its start


@pytest.mark.parametrize("method", ["de", "cmaes"])
def test_global_tuners_honour_stop_and_max_iter(far_problem, method: str) -> None:
    stop = threading.Event()

    def on_iteration(info: IterationInfo) -> None:
        if info.iteration == 2:
            stop.set()

    small = {"popsize": 4}  # generations of 16 (de) and 4 (cmaes): a few are what this is about
    result = tune(far_problem, method, small, callback=on_iteration, stop=stop)
    assert result.status == Status.STOPPED and result.nit == 2
    assert result.cost_final <= result.cost_initial
    capped = tune(far_problem, method, small, max_iter=3)
    assert capped.status == Status.ITERATION_LIMIT and capped.nit == 3


def test_a_cmaes_run_ends_by_its_own_rule_when_the_population_has_collapsed(planted) -> None:
    """cma's default tolerances (1e-11) were never met by a closed-loop cost, so every run
    spent the whole budget; with tolerances for such costs a run converges, and the result
    says by which rule."""
    problem = TuningProblem(planted)
    options = {"restarts": 0, "polish": False, "max_evaluations": 3000}
    result = tune(problem, "cmaes", options)
    assert result.status == Status.DONE and result.nfev < 1000
    assert result.extra["ended_by"] == ["tolfunrel"] and result.extra["restarts_done"] == 1
    assert "1 of 1 runs ended by their own rule (tolfunrel)" in result.message
    spread = tune(problem, "cmaes", {**options, "tolfunrel": 0.0, "tolx": 0.05})
    assert spread.status == Status.DONE and "tolx" in spread.extra["ended_by"][0]
    assert spread.nfev < 1000
    budget = tune(problem, "cmaes", {**options, "max_evaluations": 40})
    assert budget.status == Status.BUDGET and budget.extra["ended_by"] == ["budget"]
    assert "0 of 1 runs ended by their own rule, then the budget" in budget.message


def test_starts_with_a_tuner_that_refuses_every_one_say_why_in_one_message(planted) -> None:
    """The ukf refuses a tuned plant; with --starts 3 that was an IndexError traceback."""
    from lattune_core.errors import ConfigError
    from lattune_core.plants import Plant

    problem = TuningProblem(planted, plant=Plant("delay_lag", 0.02, 0.05, tuned=("delay_s",)))
    with pytest.raises(
        ConfigError,
        match=r"none of the 4 starts could be tuned: .*the ukf filters the weights behind",
    ):
        tune(problem, "ukf", starts=3)

"""The evaluation seam: serial and threaded evaluators agree bit for bit; caches by content."""

from __future__ import annotations

import dataclasses
import pickle
import subprocess
import sys

import numpy as np
import pytest

from lattune_core.bounds import weights_dict
from lattune_core.components.paper_mpc import fast
from lattune_core.components.paper_mpc.settings import P0, WEIGHT_NAMES, PlannerSettings
from lattune_core.evaluate.evaluator import (
    COST,
    GRADIENT,
    JACOBIAN,
    RUNS,
    SerialEvaluator,
    ThreadedEvaluator,
    Want,
    make_evaluator,
)
from lattune_core.problem import TuningProblem
from lattune_core.sim import content_id
from lattune_core.tuning import TuningSession

SETTINGS = PlannerSettings()


def test_threaded_and_serial_give_identical_costs_and_gradients(planted, test_track) -> None:
    drives = (planted, test_track, planted)
    rng = np.random.default_rng(3)
    weights = P0 * np.exp(rng.normal(0.0, 0.5, size=(5, 5)))
    out = {}
    for evaluator in (SerialEvaluator(), ThreadedEvaluator(threads=3)):
        with evaluator:
            evaluator.prepare(drives, SETTINGS, "fast")
            plain = evaluator.evaluate(weights, want=RUNS)
            sens = evaluator.evaluate(weights[:2], want=JACOBIAN | GRADIENT)
            problem = TuningProblem(drives)
            session = TuningSession(problem, evaluator=evaluator)
            q = session.q0 + 0.1
            out[evaluator.name] = (plain, sens, session.gradient(q), session.cost(q))
    (p1, s1, g1, c1), (p2, s2, g2, c2) = out["serial"], out["threads"]
    assert [e.cost for e in p1] == [e.cost for e in p2]
    for a, b in zip(p1 + s1, p2 + s2, strict=True):
        np.testing.assert_array_equal(a.costs, b.costs)
        np.testing.assert_array_equal(a.residuals, b.residuals)
    for a, b in zip(s1, s2, strict=True):
        np.testing.assert_array_equal(a.jacobian, b.jacobian)
        np.testing.assert_array_equal(a.gradient, b.gradient)
    np.testing.assert_array_equal(g1, g2)
    assert c1 == c2
    # the campaign's cost is the sum of the drives' costs in their order
    assert p1[0].cost == p1[0].costs[0] + p1[0].costs[1] + p1[0].costs[2]


def test_per_drive_data_is_cached_by_content_not_identity(planted) -> None:
    copy = pickle.loads(pickle.dumps(planted))
    assert copy is not planted and content_id(copy) == content_id(planted)
    assert fast.drive_data(copy, SETTINGS) is fast.drive_data(planted, SETTINGS)
    shifted = pickle.loads(pickle.dumps(planted))
    shifted.d[0] += 1e-9
    assert content_id(shifted) != content_id(planted)


def test_unknown_evaluator_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown evaluator 'mpi'"):
        make_evaluator("mpi")


def test_a_casadi_tuning_run_never_imports_numba() -> None:
    code = (
        "import sys\n"
        "from lattune_core import TuningProblem, tune\n"
        "from lattune_core.drive import straight_drive\n"
        "drive = straight_drive(40)\n"  # a 4 s drive: what is imported, not how it tunes
        "problem = TuningProblem(drive, backend='casadi', held=('w_theta', 'w_kappa', "
        "'w_kappa_dot', 'w_u'))\n"
        "result = tune(problem, 'gd', {'gradient': 'central', 'max_iter': 1})\n"
        "assert result.nfev > 1\n"
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False"


def test_closed_loop_and_tuning_problem_default_to_the_same_backend(planted) -> None:
    import inspect

    from lattune_core.closed_loop import closed_loop
    from lattune_core.components import get_component

    default = inspect.signature(closed_loop).parameters["backend"].default
    assert default is None  # the component's default, as the problem's
    assert TuningProblem(planted).backend == get_component("paper_mpc").default_backend == "fast"


class CountingEvaluator(SerialEvaluator):
    """Counts the closed-loop runs and steps that pass through it."""

    def __init__(self) -> None:
        super().__init__()
        self.runs = 0
        self.steps = 0

    def evaluate(self, weights, *, want=COST, should_stop=None):
        out = super().evaluate(weights, want=want, should_stop=should_stop)
        self.runs += len(out) * len(self.drives)
        return out

    def run_on(self, drive, task, *args, should_stop=None):
        self.steps += 1
        return super().run_on(drive, task, *args, should_stop=should_stop)


@pytest.mark.parametrize("method", ["gd", "lm", "ml", "ukf", "de", "cmaes"])
def test_every_tuner_evaluates_through_the_evaluator(planted, method: str) -> None:
    from lattune_core.tuning import tune

    evaluator = CountingEvaluator()
    options = {"max_evaluations": 60} if method in ("de", "cmaes") else None
    result = tune(TuningProblem(planted), method, options, max_iter=2, evaluator=evaluator)
    # every run the result counts went through the evaluator; identifiability's one more
    assert result.nfev > 0 and evaluator.runs >= result.nfev + 1
    assert (evaluator.steps > 0) == (method == "ukf")


def test_an_evaluation_brings_back_only_what_was_asked_for(planted, test_track) -> None:
    """A cost weighs the same on a short and a long drive; the states come only when asked."""
    assert planted.n_samples != test_track.n_samples
    sizes: dict[str, list[int]] = {"cost": [], "gradient": [], "runs": []}
    for drive in (planted, test_track):
        with SerialEvaluator() as evaluator:
            evaluator.prepare([drive], SETTINGS, "fast")
            for name, want in (("cost", COST), ("gradient", GRADIENT), ("runs", RUNS)):
                (evaluation,) = evaluator.evaluate(P0, want=want)
                sizes[name].append(len(pickle.dumps(evaluation.per_drive)))
            (lean,) = evaluator.evaluate(P0)
            with pytest.raises(ValueError, match="did not ask for the residuals"):
                _ = lean.residuals
            with pytest.raises(ValueError, match="did not ask for the runs"):
                _ = lean.runs
    assert sizes["cost"][0] == sizes["cost"][1] < 300  # J and no failure, for any length
    assert sizes["gradient"][0] == sizes["gradient"][1] < sizes["cost"][0] + 300
    short, long = sizes["runs"]
    assert long / short > 0.9 * test_track.n_samples / planted.n_samples  # grows with samples


def test_each_drives_gradient_is_two_residuals_times_its_jacobian(planted, test_track) -> None:
    weights = P0 * np.exp(np.random.default_rng(5).normal(0.0, 0.3, size=(2, 5)))
    with ThreadedEvaluator(threads=2) as evaluator:
        evaluator.prepare([planted, test_track], SETTINGS, "fast")
        both = evaluator.evaluate(weights, want=JACOBIAN | GRADIENT)
        lean = evaluator.evaluate(weights, want=GRADIENT)
    for full, alone in zip(both, lean, strict=True):
        np.testing.assert_allclose(full.gradient, 2.0 * full.residuals @ full.jacobian, rtol=1e-10)
        np.testing.assert_array_equal(full.gradient, alone.gradient)
        assert full.cost == alone.cost


class WantsEvaluator(SerialEvaluator):
    """Records what each evaluation asked for, and for how many weight sets."""

    def __init__(self) -> None:
        super().__init__()
        self.asked: list[tuple[int, Want]] = []

    def evaluate(self, weights, *, want=COST, should_stop=None):
        self.asked.append((len(np.atleast_2d(weights)), want))
        return super().evaluate(weights, want=want, should_stop=should_stop)


@pytest.mark.parametrize("best_runs", [False, True])
def test_a_population_brings_back_costs_and_the_best_runs_are_made_once(
    planted, best_runs: bool
) -> None:
    from lattune_core.tuning import tune

    evaluator = WantsEvaluator()
    infos = []
    result = tune(
        TuningProblem(planted),
        "cmaes",
        {"max_evaluations": 40, "seed": 1},
        callback=infos.append,
        max_iter=3,
        evaluator=evaluator,
        explain=False,
        best_runs=best_runs,
    )
    populations = [want for m, want in evaluator.asked if m > 1]
    assert populations and all(want == COST for want in populations)
    assert result.runs_final and sum(r.cost for r in result.runs_final) == result.cost_final
    for info in infos:
        if best_runs:
            assert sum(r.cost for r in info.best_runs) == info.best_cost
        else:
            assert info.best_runs == ()
    # without a UI, runs at the start and once at the best weights at the end, if it moved
    runs_asked = sum(1 for _, want in evaluator.asked if want.runs)
    assert (runs_asked <= 2) if not best_runs else (runs_asked >= 2)


def test_starts_run_at_once_and_each_ends_where_it_would_alone(planted) -> None:
    """lm from three starts: their single evaluations go to the evaluator together, and
    every start's weights are bit for bit those of the same start tuned alone."""
    from lattune_core.tuning import tune

    problem = TuningProblem(planted)
    evaluator = WantsEvaluator()
    together = tune(
        problem, "lm", {"max_nfev": 6}, evaluator=evaluator, starts=2, seed=4, explain=False
    )
    assert max(m for m, _ in evaluator.asked) >= 2  # lm alone asks for one weight set at a time
    for start in together.extra["starts"]:
        alone_problem = dataclasses.replace(
            problem,
            bounds=dataclasses.replace(
                problem.bounds, p0=np.array([start["initial_weights"][n] for n in WEIGHT_NAMES])
            ),
        )
        alone = tune(
            alone_problem, "lm", {"max_nfev": 6}, evaluator=SerialEvaluator(), explain=False
        )
        assert start["weights"] == weights_dict(alone.weights, alone.names)
        assert (start["cost"], start["nit"], start["nfev"]) == (
            alone.cost_final,
            alone.nit,
            alone.nfev,
        )


def test_a_batching_evaluator_takes_only_its_own_drives(planted, test_track) -> None:
    from lattune_core.evaluate.evaluator import BatchingEvaluator

    with SerialEvaluator() as inner:
        inner.prepare([planted], SETTINGS, "fast")
        batched = BatchingEvaluator(inner, parties=1)
        batched.prepare([planted], SETTINGS, "fast")
        with pytest.raises(ValueError, match="share its drives"):
            batched.prepare([test_track], SETTINGS, "fast")
        (alone,) = inner.evaluate(P0)
        (via,) = batched.evaluate(P0)
        assert via.cost == alone.cost and batched.batches == 1


def test_a_want_of_some_columns_is_held_by_one_of_more() -> None:
    """Want.columns: what asks for fewer sensitivities is answered by an evaluation that
    carried more (or all), not the other way round; joining two wants joins their columns,
    and a want without sensitivities restricts nothing."""
    two, three = (
        dataclasses.replace(JACOBIAN, columns=(0, 2)),
        dataclasses.replace(GRADIENT, columns=(1, 2)),
    )
    assert two.within(JACOBIAN) and not JACOBIAN.within(two)
    assert not two.within(dataclasses.replace(JACOBIAN, columns=(0, 1)))
    joined = two | three
    assert joined.columns == (0, 1, 2) and joined.jacobian and joined.gradient
    assert two.within(joined) and three.within(joined)
    assert (two | RUNS).columns == (0, 2) and (two | JACOBIAN).columns is None
    assert COST.within(two)

"""One entry point for every tuner, shaped like ``scipy.optimize.minimize``.

``tune(problem, method=..., options=..., callback=..., stop=...)`` runs a tuner
from the registry and returns a :class:`TuningResult`. Tuners work on the free
coordinates q = p̃ (the tanh-substituted weights) through a
:class:`TuningSession`, which counts closed-loop runs, keeps the best weights
ever evaluated (so no tuner can end above the initial cost), reports each
iteration to the callback, and raises :class:`Stopped` once ``stop`` is set, so
that a UI can cancel within one closed-loop run.
"""

from __future__ import annotations

import dataclasses
import enum
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from .bounds import weights_dict
from .components import DEFAULT_COMPONENT, get_component
from .errors import ConfigError
from .evaluate.compute import ClusterLost
from .evaluate.evaluator import (
    COST,
    GRADIENT,
    JACOBIAN,
    NORMAL,
    RESIDUALS,
    RUNS,
    BatchingEvaluator,
    Evaluation,
    Evaluator,
    NormalEquations,
    SerialEvaluator,
    Want,
    make_evaluator,
)
from .evaluate.finite_differences import STEP, Steps, needed
from .explain.diagnosis import Diagnosis, diagnose, evaluator_costs
from .explain.identifiability import identifiability
from .objective import graded, objective_section
from .options import coerce
from .problem import TuningProblem, total_deviations
from .sim import ClosedLoopRun, Stopped

T = TypeVar("T")


class Status(enum.IntEnum):
    """Why a tuner ended (``TuningResult.status``); only ``DONE`` is a success."""

    DONE = 0  # the tuner's own stopping rule (converged, or its passes are complete)
    ITERATION_LIMIT = 1  # max_iter (the caller's or the tuner's own)
    BUDGET = 2  # the budget of closed-loop runs is spent
    STOPPED = 3  # the stop event was set
    FAILED = 4  # the tuner could not go on (failed planner runs, no descent found)
    LIMITS = 5  # a KPI limit cannot be met: the least-violating weights are the result


@dataclass(frozen=True)
class IterationInfo:
    """What a tuner reports after each iteration (best: lowest cost evaluated so far)."""

    iteration: int
    cost: float
    weights: np.ndarray
    best_cost: float
    best_weights: np.ndarray
    evaluations: int
    elapsed_s: float
    progress: float | None = None
    best_runs: tuple[ClosedLoopRun, ...] = ()


Callback = Callable[[IterationInfo], None]
# a caller's stopping rule on a session's history of (iteration, cost, best cost)
SettleRule = Callable[[Sequence[tuple[int, float, float]]], bool]


@dataclass(frozen=True, eq=False)
class TuningResult:
    """The outcome, shaped like ``scipy.optimize.OptimizeResult``: best weights found, why the
    tuner ended (``status``, ``success``, ``message``), its counts and the closed-loop runs.

    ``nit`` counts iterations, which mean the same for every tuner: accepted updates of
    the tuner's current weights, each reported to the callback with its cost. ``nfev``
    counts closed-loop runs (one per drive and weight set, sensitivity runs included),
    ``njev`` the weight sets at which sensitivities (a gradient or Jacobian) were taken.
    """

    method: str
    weights: np.ndarray
    initial_weights: np.ndarray
    cost_initial: float
    cost_final: float
    deviations_initial: dict[str, float]
    deviations_final: dict[str, float]
    status: Status
    message: str
    nit: int
    nfev: int
    njev: int
    wall_s: float
    history: list[tuple[int, float, float]]
    runs_initial: list[ClosedLoopRun]
    runs_final: list[ClosedLoopRun]
    options: Mapping[str, Any]
    extra: Mapping[str, Any] = field(default_factory=dict)
    diagnosis: Diagnosis | None = None
    compute: Mapping[str, Any] = field(default_factory=dict)  # Evaluator.describe()
    names: tuple[str, ...] = ()  # θ's entry names (TuningProblem.names; (): the weights')
    simulation: Mapping[str, Any] = field(default_factory=dict)  # component, plant, schedule

    def __post_init__(self) -> None:
        if not self.names:
            object.__setattr__(self, "names", self.weight_names)

    @property
    def component(self) -> str:
        return str(self.simulation.get("component", DEFAULT_COMPONENT))

    @property
    def weight_names(self) -> tuple[str, ...]:
        """The component's weights (each once, also when θ has them per knot)."""
        return get_component(self.component).weight_names

    @property
    def parameters(self) -> dict[str, float]:
        """The tuned θ by name."""
        return weights_dict(self.weights, self.names)

    @property
    def no_diagnosis(self) -> str | None:
        """Why the result carries no diagnosis, in one sentence (None when it carries one)."""
        if self.diagnosis is not None:
            return None
        if "diagnosis_failed" in self.extra:
            return f"The diagnosis could not be made: {self.extra['diagnosis_failed']}."
        if "cluster_lost" in self.extra:
            return (
                f"No diagnosis: the cluster was lost ({self.extra['cluster_lost']}), so no "
                "closed-loop run was left to explain the result with."
            )
        return "No diagnosis: the result was not explained (tune(..., explain=False))."

    @property
    def success(self) -> bool:
        return self.status == Status.DONE

    @property
    def interrupted(self) -> bool:
        return self.status == Status.STOPPED

    @property
    def iterations(self) -> int:
        """``nit`` under the result document's name."""
        return self.nit

    @property
    def evaluations(self) -> int:
        """``nfev`` under the result document's name."""
        return self.nfev

    @property
    def improvement(self) -> float:
        """Relative cost reduction, 0…1."""
        return 1.0 - self.cost_final / self.cost_initial if self.cost_initial > 0 else 0.0

    @property
    def costs_initial(self) -> np.ndarray:
        """J per drive at the start weights."""
        return np.array([run.cost for run in self.runs_initial])

    @property
    def costs_final(self) -> np.ndarray:
        """J per drive at the tuned weights."""
        return np.array([run.cost for run in self.runs_final])

    @property
    def costs_per_sample(self) -> np.ndarray:
        """J per sample of each drive at the tuned weights, so drives of any length compare."""
        return np.array([run.cost / len(run.states) for run in self.runs_final])


class TuningSession:
    """The tuner's view of a problem in free coordinates q, with bookkeeping.

    Every evaluation goes through ``evaluator`` (prepared here with the problem's
    drives); the session memoises recent evaluations by q, counts them, and keeps
    the best. ``nfev`` counts every closed-loop run an evaluation takes, the finite
    differences' too; an evaluation that would take the count past a cap
    (:meth:`capped`) raises :class:`BudgetSpent` before it runs.
    """

    def __init__(
        self,
        problem: TuningProblem,
        callback: Callback | None = None,
        stop: threading.Event | None = None,
        max_iter: int | None = None,
        evaluator: Evaluator | None = None,
        best_runs: bool = False,
        settled: SettleRule | None = None,
    ) -> None:
        self.problem = problem
        self.max_iter = max_iter
        self.settled = settled  # the caller's stopping rule on the history (inner rounds)
        self.callback = callback
        self.stop = stop or threading.Event()
        self.evaluator = evaluator or SerialEvaluator()
        self.evaluator.prepare(problem.drives, problem.simulation, problem.backend)
        # whether each reported iteration carries the best weights' runs (a UI plots them):
        # in this process single weight sets keep their runs, which costs nothing; from a
        # cluster the runs are fetched once per improvement, at the report after it (see
        # best_runs), rather than whole runs of every drive with every evaluation
        self.report_runs = best_runs
        self.nfev = 0
        self.budget: int | None = None  # closed-loop runs a budgeted tuner may spend in all
        self._caps: list[int] = []  # closed-loop runs past which no evaluation may go
        self.steps = Steps.of(problem.bounds, problem.free_mask)  # its finite differences
        # the entries of θ whose sensitivities the tuner reads (Want.columns)
        self.free_columns = tuple(int(i) for i in np.flatnonzero(problem.free_mask))
        self.njev = 0
        self.njev_numerical = 0  # of njev, those taken by finite differences
        self.nit = 0
        self.started = time.perf_counter()
        self.history: list[tuple[int, float, float]] = []
        self.q0 = problem.free_from_weights(problem.bounds.p0)
        self.best_cost = float("inf")
        self.best_q = self.q0.copy()
        self._best: Evaluation | None = None
        self.failures: list[str] = []
        self._memo: dict[bytes, Evaluation] = {}
        self._sens_memo: dict[bytes, Evaluation] = {}

    @property
    def dim(self) -> int:
        return int(self.q0.size)

    def check_stop(self) -> None:
        if self.stop.is_set():
            raise Stopped

    def evaluations_of(
        self,
        qs: Sequence[np.ndarray],
        *,
        want: Want = COST,
        stoppable: bool = True,
        steps: Steps | None = None,
    ) -> list[Evaluation]:
        """Evaluations at many q in one batch through the evaluator, each holding ``want``;
        each new one counts and may become the best, repeated ones come from the memo.
        Finite differences (``steps``: the session's) reuse an evaluation made at their
        centre; BudgetSpent if the batch would pass a cap."""
        if stoppable:
            self.check_stop()
        if want.sensitivities and want.columns is None:  # a tuner reads the free ones only
            want = dataclasses.replace(want, columns=self.free_columns)
        qs = [np.asarray(q, dtype=float) for q in qs]
        if self.report_runs and len(qs) == 1 and self.evaluator.runs_are_local:
            want = want | RUNS  # free here; each could become the best, whose runs are plotted
        memo = self._sens_memo if want.sensitivities else self._memo

        def known(key: bytes) -> bool:
            return key in memo and want.within(memo[key].want)

        todo = list({q.tobytes(): q for q in qs if not known(q.tobytes())}.values())
        # held here: recording a batch larger than the memo (a population of 5 × 15) evicts
        fresh = {q.tobytes(): memo[q.tobytes()] for q in qs if known(q.tobytes())}
        if todo:
            weights = np.array([self.problem.weights_from_free(q) for q in todo])
            steps = steps or self.steps
            centres = [self._memo.get(q.tobytes()) for q in todo]
            self._afford(sum(self.evaluator.closed_loops(want, steps, c) for c in centres))
            differenced = needed(want, self.evaluator.has_sensitivities)
            done = self.evaluator.evaluate(
                weights,
                want=want,
                should_stop=self.stop.is_set if stoppable else None,
                **({"steps": steps, "centres": centres} if differenced else {}),
            )
            for q, evaluation in zip(todo, done, strict=True):
                self._record(q, evaluation)
                fresh[q.tobytes()] = evaluation
        return [fresh[q.tobytes()] for q in qs]

    def _record(self, q: np.ndarray, evaluation: Evaluation) -> None:
        """Book one evaluation per drive at q: memo, count, failures, best."""
        key = q.tobytes()
        sensitivities = evaluation.want.sensitivities
        memos = [self._memo] + ([self._sens_memo] if sensitivities else [])
        for memo, size in zip(memos, (64, 4), strict=False):
            if key not in memo and len(memo) >= size:
                memo.pop(next(iter(memo)))
            memo[key] = evaluation
        self.nfev += evaluation.closed_loops
        self.njev += int(sensitivities)
        self.njev_numerical += int(sensitivities and evaluation.numerical)
        self.failures.extend(evaluation.failures)
        cost = evaluation.cost
        if np.isfinite(cost) and cost < self.best_cost:
            self.best_cost, self.best_q, self._best = cost, q.copy(), evaluation

    def known(self, q: np.ndarray, want: Want) -> bool:
        """Whether an evaluation at q holding ``want`` is memoised (costs no run)."""
        memo = self._sens_memo if want.sensitivities else self._memo
        made = memo.get(np.asarray(q, dtype=float).tobytes())
        return made is not None and want.within(made.want)

    @property
    def best_has_runs(self) -> bool:
        """Whether the best evaluation so far kept its runs (else :meth:`best_runs` runs)."""
        return self._best is not None and self._best.want.runs

    def best_runs(self) -> list[ClosedLoopRun]:
        """The closed-loop runs at the best weights so far, one per drive.

        An evaluation that kept only costs (a population's) is run again here with
        its runs, once, not counted among the tuner's evaluations and not stoppable.
        """
        if self._best is None:
            return []
        if not self._best.want.runs:
            weights = self.problem.weights_from_free(self.best_q)
            self._best = self.evaluator.evaluate(weights, want=RUNS)[0]
        return list(self._best.runs)

    def runs(self, q: np.ndarray, *, stoppable: bool = True) -> list[ClosedLoopRun]:
        """Closed-loop runs at q, one per drive."""
        return list(self.evaluations_of([q], want=RUNS, stoppable=stoppable)[0].runs)

    def cost(self, q: np.ndarray) -> float:
        return self.evaluations_of([q])[0].cost

    def costs(self, qs: Sequence[np.ndarray]) -> np.ndarray:
        """J at many q in one batch (see :meth:`evaluations_of`); only costs come back."""
        return np.array([e.cost for e in self.evaluations_of(qs)])

    def residuals(self, q: np.ndarray) -> np.ndarray:
        """Stacked √Q_J-weighted residuals of all drives, so that J = ‖r‖²."""
        return self.evaluations_of([q], want=RESIDUALS)[0].residuals

    def run_on(self, drive: int, task: Callable[..., T], *args: Any) -> T:
        """``task`` where drive ``drive`` lives (see :meth:`Evaluator.run_on`), stoppable."""
        self.check_stop()
        return self.evaluator.run_on(drive, task, *args, should_stop=self.stop.is_set)

    def exact_gradients(self, method: str) -> bool:
        """Whether gradients asked for with ``method`` come from exact sensitivities."""
        return _gradient_method(method) == "exact" and self.evaluator.has_sensitivities

    def _sensitivities(self, q: np.ndarray, want: Want, method: str, step: float) -> Evaluation:
        """One evaluation at q holding ``want``, its sensitivities exact where the backend
        has them and ``method`` is "exact", else by finite differences of relative ``step``."""
        if _gradient_method(method) == "central":
            want = dataclasses.replace(want, numerical=True)
        steps = self.steps
        if step != steps.relative:
            steps = dataclasses.replace(steps, relative=step)
        return self.evaluations_of([q], want=want, steps=steps)[0]

    def gradient(self, q: np.ndarray, step: float = STEP, *, method: str = "exact") -> np.ndarray:
        """∇_q J: exact through the closed loop's forward sensitivities where the backend
        has them (one run per drive, each drive's ∂J/∂p summed where it ran), else by
        finite differences in θ (2 runs per drive and free entry, relative ``step``;
        :mod:`~.evaluate.finite_differences`)."""
        evaluation = self._sensitivities(q, GRADIENT, method, step)
        if not np.isfinite(evaluation.cost):
            return np.full(self.dim, np.nan)
        return evaluation.gradient[self.problem.free_mask] * self._jacobian_of_p(q)

    def residual_jacobian(
        self, q: np.ndarray, step: float = STEP, *, method: str = "exact"
    ) -> np.ndarray:
        """∂r/∂q, exact where the backend has sensitivities, else by finite differences
        (see :meth:`gradient`)."""
        evaluation = self._sensitivities(q, JACOBIAN, method, step)
        return evaluation.jacobian[:, self.problem.free_mask] * self._jacobian_of_p(q)

    def normal_equations(self, q: np.ndarray) -> tuple[float, NormalEquations]:
        """J at q and the normal equations of ∂r/∂q (JᵀJ, Jᵀr in the free coordinates), each
        drive's summed where it ran: what lm steps from wherever it runs, not r and ∂r/∂q."""
        evaluation = self.evaluations_of([q], want=NORMAL)[0]
        total = evaluation.normal
        mask, dp_dq = self.problem.free_mask, self._jacobian_of_p(q)
        jtj = total.jtj[np.ix_(mask, mask)] * dp_dq[:, None] * dp_dq[None, :]
        return evaluation.cost, NormalEquations(jtj, total.jtr[mask] * dp_dq, total.rows)

    def _jacobian_of_p(self, q: np.ndarray) -> np.ndarray:
        """dp/dq for the free weights at q: the tanh substitution's Jacobian (diagonal)."""
        problem = self.problem
        p_tilde = problem.transform.to_free(problem.bounds.p0)
        p_tilde[problem.free_mask] = np.asarray(q, dtype=float)
        return problem.transform.jacobian(p_tilde)[problem.free_mask]

    @contextmanager
    def capped(self, limit: int | None) -> Iterator[None]:
        """No evaluation inside may take ``nfev`` past ``limit`` (None: no cap of its own)."""
        if limit is None:
            yield
            return
        self._caps.append(limit)
        try:
            yield
        finally:
            self._caps.pop()

    def _afford(self, runs: int) -> None:
        """BudgetSpent if ``runs`` more closed-loop runs would pass a cap."""
        if self._caps and self.nfev + runs > min(self._caps):
            raise BudgetSpent(min(self._caps), runs)

    def _progress(self, progress: float | None) -> float | None:
        """The tuner's own progress, else the share of the budget spent (if it has one)."""
        if progress is not None or not self.budget:
            return progress
        return min(self.nfev / self.budget, 1.0)

    def report(self, cost: float, q: np.ndarray, progress: float | None = None) -> None:
        """Record one iteration and tell the callback; then honour a stop request."""
        self.nit += 1
        self.history.append((self.nit, float(cost), self.best_cost))
        if self.callback is not None:
            self.callback(
                IterationInfo(
                    iteration=self.nit,
                    cost=float(cost),
                    weights=self.problem.weights_from_free(q),
                    best_cost=self.best_cost,
                    best_weights=self.problem.weights_from_free(self.best_q),
                    evaluations=self.nfev,
                    elapsed_s=time.perf_counter() - self.started,
                    progress=self._progress(progress),
                    best_runs=tuple(self.best_runs()) if self.report_runs else (),
                )
            )
        self.check_stop()
        if self.max_iter is not None and self.nit >= self.max_iter:
            raise IterationLimit
        if self.settled is not None and self.settled(self.history):
            raise Settled


def _gradient_method(method: str) -> str:
    if method not in ("exact", "central"):
        raise ConfigError(f"gradient method must be 'exact' or 'central', got {method!r}")
    return method


class IterationLimit(Exception):
    """Raised by :meth:`TuningSession.report` once the caller's iteration limit is reached."""


class Settled(Exception):
    """Raised by :meth:`TuningSession.report` once the caller's stopping rule holds (the
    inner tolerance of a round of :func:`.limits.tune_within`)."""


class BudgetSpent(Exception):
    """Raised before an evaluation that would take a session past its cap of runs."""

    def __init__(self, limit: int, runs: int) -> None:
        super().__init__(
            f"the budget of {limit} closed-loop runs is spent (the next evaluation takes {runs})"
        )


# a tuner returns why it ended, a message in words, and extra details for the result
TunerRun = Callable[[TuningSession, Any], tuple[Status, str, dict[str, Any]]]


@dataclass(frozen=True)
class Needs:
    """What a tuner needs of a component's backend; the CLI and the set-up screen mark a
    tuner whose needs the chosen component does not meet, with the reason
    (:func:`~lattune_core.tuners.registry.fit`)."""

    gradients: bool = False  # gradients or Jacobians: exact, else by finite differences
    exact: bool = False  # exact sensitivities: finite differences will not do
    one_step: bool = False  # a one-step function and the component's step model (the ukf's)


@dataclass(frozen=True)
class TunerSpec:
    """A tuner: its name, a one-line summary, its options dataclass, its run and its needs.

    A tuner is found by entry point (group ``lattune.tuners``, ``NAME = "module:TUNER"``,
    the built-in ones too; :mod:`~lattune_core.tuners.registry`) or registered at run
    time with :func:`register_tuner`."""

    name: str
    summary: str
    options: type
    run: TunerRun
    needs: Needs = Needs()
    # its iterations are the steps of one descent, so a best that stands still has settled
    # (a round within limits may end there); a population's generations are not
    descent: bool = False


# every tuner known in this process: the entry points' (loaded on first use) and those
# registered at run time
TUNERS: dict[str, TunerSpec] = {}


def register_tuner(
    name: str, summary: str, options: type, needs: Needs = Needs(), descent: bool = False
) -> Callable[[TunerRun], TunerRun]:
    """Decorator: add a tuner to this process's registry, which the CLI and the app list
    (an installed plugin declares an entry point instead)."""

    def add(run: TunerRun) -> TunerRun:
        TUNERS[name] = TunerSpec(name, summary, options, run, needs, descent)
        return run

    return add


def available_tuners() -> dict[str, TunerSpec]:
    """Every tuner that loads, by name (see :mod:`~lattune_core.tuners.registry`)."""
    from .tuners.registry import scan

    scan()
    return dict(TUNERS)


def make_options(method: str, options: Mapping[str, Any] | Any | None) -> Any:
    """The tuner's options dataclass as given, or coerced from a mapping (see :func:`coerce`)."""
    spec = _spec(method)
    if options is None:
        return spec.options()
    if isinstance(options, spec.options):
        return options
    return coerce(spec.options, options, f"tuners.{method}")


def _spec(method: str) -> TunerSpec:
    tuners = available_tuners()
    if method not in tuners:
        raise ConfigError(f"unknown tuner {method!r}; choose from {', '.join(sorted(tuners))}")
    return tuners[method]


def tune(
    problem: TuningProblem,
    method: str = "gd",
    options: Mapping[str, Any] | Any | None = None,
    callback: Callback | None = None,
    stop: threading.Event | None = None,
    max_iter: int | None = None,
    evaluator: Evaluator | None = None,
    starts: int = 0,
    seed: int = 0,
    explain: bool = True,
    best_runs: bool = False,
    on_start: Callable[[Sequence[ClosedLoopRun]], None] | None = None,
) -> TuningResult:
    """Tune ``problem`` with the registered tuner ``method``; see the module docstring.

    ``max_iter`` caps the iterations of any tuner (the CLI's ``--max-iter``), on
    top of the tuner's own stopping rules. ``evaluator`` runs the closed loops
    (default: a :class:`~.evaluate.ThreadedEvaluator` over every usable CPU, closed
    at the end; one passed in stays open for the caller). ``starts`` = N > 0 runs
    the tuner also from N starts spread over the bounds (see :func:`spread_starts`,
    seeded by ``seed``); the best result wins and every start is reported in
    ``extra["starts"]``; ``max_iter`` then applies to each start. The result carries the
    identifiability report (``extra``) and the :class:`~lattune_core.explain.diagnosis.Diagnosis`
    at the best weights; neither can discard the result, and neither runs after a Stop.
    ``explain=False`` leaves both out (about 60 runs), for a caller that only wants
    the weights, such as one fold of a cross-validation. ``best_runs=True`` gives each
    :class:`IterationInfo` the best weights' closed-loop runs, for a UI that plots them
    (kept with single evaluations where that is free, else fetched once per improvement);
    without it the evaluations bring back only what the tuner sums (costs, residuals,
    gradients), and the runs are made once, at the best weights, at the end. ``on_start``
    gets the start weights' runs, made once, as soon as they are known (a UI plots them
    before the first iteration). A problem with ``limits`` is tuned within them, by rounds
    of the whole tuner (:func:`.limits.tune_within`; ``starts`` spread its first round).
    """
    spec = _spec(method)
    opts = make_options(method, options)
    _refuse_unfit(spec, problem)
    if max_iter is not None and max_iter < 1:
        raise ConfigError(f"max_iter must be at least 1, got {max_iter}")
    if starts < 0:
        raise ConfigError(f"starts must be 0 or more, got {starts}")
    problem = graded(problem)
    owned = evaluator is None
    evaluator = evaluator or make_evaluator("threads")
    try:
        return _with_objective(
            problem,
            _tune_any(
                problem, method, spec, opts, callback, stop, max_iter, evaluator, starts,
                seed, explain, best_runs, on_start,
            ),
        )  # fmt: skip
    finally:
        if owned:
            evaluator.close()


def _with_objective(problem: TuningProblem, result: TuningResult) -> TuningResult:
    """A KPI-graded result with J at its start and tuned weights as ``cost_initial`` and
    ``cost_final`` (the cost the result document means) and J_kpi in ``objective``."""
    if problem.grading is None:
        return result
    section = objective_section(problem, result.runs_initial, result.runs_final)
    return dataclasses.replace(
        result,
        cost_initial=float(sum(run.cost for run in result.runs_initial)),
        cost_final=float(sum(run.cost for run in result.runs_final)),
        extra={**result.extra, "objective": section},
    )


def _tune_any(
    problem: TuningProblem,
    method: str,
    spec: TunerSpec,
    opts: Any,
    callback: Callback | None,
    stop: threading.Event | None,
    max_iter: int | None,
    evaluator: Evaluator,
    starts: int,
    seed: int,
    explain: bool,
    best_runs: bool,
    on_start: Callable[[Sequence[ClosedLoopRun]], None] | None,
) -> TuningResult:
    """The tuning :func:`tune` describes, on its evaluator."""
    if problem.limits:
        return _tune_within_limits(
            problem, method, spec, opts, callback, stop or threading.Event(), max_iter,
            evaluator, starts, seed, explain, best_runs, on_start,
        )  # fmt: skip
    if starts:
        return _tune_from_starts(
            problem, method, spec, opts, callback, stop, max_iter, evaluator, starts, seed,
            explain, best_runs, on_start,
        )  # fmt: skip
    return _tune(
        problem, method, spec, opts, callback, stop, max_iter, evaluator,
        explain=explain, best_runs=best_runs, on_start=on_start,
    )  # fmt: skip


def _tune_within_limits(
    problem: TuningProblem,
    method: str,
    spec: TunerSpec,
    opts: Any,
    callback: Callback | None,
    stop: threading.Event,
    max_iter: int | None,
    evaluator: Evaluator,
    starts: int,
    seed: int,
    explain: bool,
    best_runs: bool,
    on_start: Callable[[Sequence[ClosedLoopRun]], None] | None,
) -> TuningResult:
    """:func:`tune` of a problem with limits: every round the same tuner, the first one
    from ``starts`` too; explained as the plain problem, on an evaluator prepared for it."""
    from .limits import tune_within

    rounds = 0

    def one_round(
        round_problem: TuningProblem, relay: Callback, settled: SettleRule | None
    ) -> TuningResult:
        nonlocal rounds
        rounds += 1
        if starts and rounds == 1:
            return _tune_from_starts(
                round_problem, method, spec, opts, relay, stop, max_iter, evaluator, starts,
                seed, False, best_runs, on_start,
            )  # fmt: skip
        # a descent's iterations are steps, so a stall ends its round; a population's best
        # can stand for generations while it closes in, so it runs to its own end
        return _tune(
            round_problem, method, spec, opts, relay, stop, max_iter, evaluator,
            explain=False, best_runs=best_runs, on_start=on_start if rounds == 1 else None,
            settled=settled if spec.descent else None,
        )  # fmt: skip

    result = tune_within(problem, one_round, callback)
    plain = dataclasses.replace(problem, limits=(), penalty=None)
    evaluator.prepare(plain.drives, plain.simulation, plain.backend)
    if not explain or "cluster_lost" in result.extra:
        return result
    return _explained(result, plain, stop, evaluator)


def _refuse_unfit(spec: TunerSpec, problem: TuningProblem) -> None:
    """A clear ConfigError, before any run, for a tuner whose needs the component misses."""
    from .tuners.registry import fit

    component = problem.simulation.spec
    reason = fit(spec, component, problem.backend).reason
    if reason is not None:
        able = [n for n, s in sorted(available_tuners().items())
                if fit(s, component, problem.backend).reason is None]  # fmt: skip
        raise ConfigError(
            f"{spec.name} cannot tune {component.name} ({problem.backend}): {reason}; "
            f"use {', '.join(able) or 'another component'}"
        )


def spread_starts(problem: TuningProblem, n: int, seed: int = 0) -> np.ndarray:
    """n start weight sets (n×5) spread log-uniformly over the bounds by a scrambled Sobol
    sequence (seeded, so reproducible); held weights keep their start values."""
    from scipy.stats import qmc

    sobol = qmc.Sobol(int(problem.free_mask.sum()), scramble=True, seed=seed)
    units = sobol.random_base2(max(0, int(np.ceil(np.log2(n)))))[:n]
    return np.array([problem.weights_from_free(problem.free_from_unit(u)) for u in units])


class _StartsCallback:
    """Relays the starts' iterations as one run. They arrive from the starts' threads in
    any order: numbered on as they arrive, with every start's evaluations and the best
    over all starts so far."""

    def __init__(self, callback: Callback | None, starts: int, size: int) -> None:
        self.callback = callback
        self.lock = threading.Lock()
        self.iterations = 0
        self.evaluations = [0] * starts
        self.best_cost, self.best_weights = float("inf"), np.full(size, np.nan)
        self.best_runs: tuple[ClosedLoopRun, ...] = ()

    def for_start(self, start: int) -> Callback:
        return lambda info: self.relay(start, info)

    def relay(self, start: int, info: IterationInfo) -> None:
        with self.lock:
            self.iterations += 1
            self.evaluations[start] = info.evaluations
            if info.best_cost < self.best_cost:
                self.best_cost, self.best_weights = info.best_cost, info.best_weights
                self.best_runs = info.best_runs
            if self.callback is not None:
                self.callback(
                    dataclasses.replace(
                        info,
                        iteration=self.iterations,
                        evaluations=sum(self.evaluations),
                        best_cost=self.best_cost,
                        best_weights=self.best_weights,
                        best_runs=self.best_runs,
                    )
                )


def _joined_history(results: Sequence[TuningResult]) -> list[tuple[int, float, float]]:
    """The starts' histories one after another, numbered on, best cost over all so far."""
    out: list[tuple[int, float, float]] = []
    best = float("inf")
    for result in results:
        offset = len(out)
        for iteration, cost, best_here in result.history:
            best = min(best, best_here)
            out.append((offset + iteration, cost, best))
    return out


def _tune_from_starts(
    problem: TuningProblem,
    method: str,
    spec: TunerSpec,
    opts: Any,
    callback: Callback | None,
    stop: threading.Event | None,
    max_iter: int | None,
    evaluator: Evaluator,
    starts: int,
    seed: int,
    explain: bool,
    best_runs: bool,
    on_start: Callable[[Sequence[ClosedLoopRun]], None] | None,
) -> TuningResult:
    """Every start at once, one thread each, their evaluations sent together (one batch
    per kind, see :class:`~.evaluate.BatchingEvaluator`); each start's result is the one
    it would reach alone, and the starts are reported in their order."""
    started = time.perf_counter()
    stop = stop or threading.Event()  # one for every start and the diagnosis after them
    points = np.vstack([problem.bounds.p0, spread_starts(problem, starts, seed)])
    relay = _StartsCallback(callback, len(points), points.shape[1])
    evaluator.prepare(problem.drives, problem.simulation, problem.backend)
    (at_p0,) = evaluator.evaluate(problem.bounds.p0, want=RUNS)
    if not np.isfinite(at_p0.cost):  # as a single start would say, before any other start
        raise _fails_at_start(at_p0.failures)
    if on_start is not None:
        on_start(at_p0.runs)
    batched = BatchingEvaluator(evaluator, len(points))

    def one_start(i: int) -> TuningResult | ConfigError:
        bounds = dataclasses.replace(problem.bounds, p0=points[i])
        one = dataclasses.replace(problem, bounds=bounds)
        try:
            return _tune(
                one, method, spec, opts, relay.for_start(i), stop, max_iter, batched,
                explain=False, best_runs=best_runs,
            )  # fmt: skip
        except ConfigError as exc:  # the planner fails at this start
            return exc
        finally:
            batched.leave()

    with ThreadPoolExecutor(len(points), thread_name_prefix="lattune-start") as pool:
        outcomes = list(pool.map(one_start, range(len(points))))
    results: list[TuningResult] = []
    indices: list[int] = []
    report: list[dict[str, Any]] = []
    for i, (point, result) in enumerate(zip(points, outcomes, strict=True)):
        if isinstance(result, ConfigError):
            report.append(
                {
                    "start": i,
                    "initial_weights": weights_dict(point, problem.names),
                    "error": str(result),
                }
            )
            continue
        results.append(result)
        indices.append(i)
        report.append(
            {
                "start": i,
                "initial_weights": weights_dict(point, problem.names),
                "weights": weights_dict(result.weights, problem.names),
                "cost_initial": result.cost_initial,
                "cost": result.cost_final,
                "nit": result.nit,
                "nfev": result.nfev,
                "message": result.message,
            }
        )
    if not results:  # every start refused: the reason is the same or says which start
        reasons = sorted({str(r) for r in outcomes if isinstance(r, ConfigError)})
        raise ConfigError(f"none of the {len(points)} starts could be tuned: {'; '.join(reasons)}")
    first = results[0]
    at = min(range(len(results)), key=lambda j: results[j].cost_final)
    best, index = results[at], indices[at]
    stopped = any(r.status == Status.STOPPED for r in results)
    lost = [r.extra["cluster_lost"] for r in results if "cluster_lost" in r.extra]
    joined = dataclasses.replace(
        best,
        initial_weights=first.initial_weights,
        cost_initial=first.cost_initial,
        deviations_initial=first.deviations_initial,
        runs_initial=first.runs_initial,
        status=Status.STOPPED if stopped else best.status,
        message=f"best of {len(results)} starts (start {index}): {best.message}",
        nit=sum(r.nit for r in results),
        nfev=sum(r.nfev for r in results),
        njev=sum(r.njev for r in results),
        wall_s=time.perf_counter() - started,
        history=_joined_history(results),
        extra={
            **best.extra,
            **({"cluster_lost": lost[0]} if lost else {}),
            "starts": report,
            "best_start": index,
            "seed": seed,
        },
    )
    if not explain or lost:  # a lost cluster: nothing is left to explain it on
        return joined
    return _explained(joined, problem, stop, evaluator)


def _tune(
    problem: TuningProblem,
    method: str,
    spec: TunerSpec,
    opts: Any,
    callback: Callback | None,
    stop: threading.Event | None,
    max_iter: int | None,
    evaluator: Evaluator,
    *,
    explain: bool = True,
    best_runs: bool = False,
    on_start: Callable[[Sequence[ClosedLoopRun]], None] | None = None,
    settled: SettleRule | None = None,
) -> TuningResult:
    session = TuningSession(
        problem,
        callback=callback,
        stop=stop,
        max_iter=max_iter,
        evaluator=evaluator,
        best_runs=best_runs,
        settled=settled,
    )
    extra: dict[str, Any] = {}
    runs_initial = session.runs(session.q0, stoppable=False)
    cost_initial = session.best_cost
    if not np.isfinite(cost_initial):
        raise _fails_at_start([r.failure for r in runs_initial if r.failure])
    if on_start is not None:
        on_start(runs_initial)
    try:
        status, message, extra = spec.run(session, opts)
    except Stopped:
        status, message = Status.STOPPED, "stopped by the user; best weights so far kept"
    except IterationLimit:
        status, message = Status.ITERATION_LIMIT, f"stopped at the iteration limit ({max_iter})"
    except Settled:
        status, message = Status.DONE, f"{method}: the round's augmented cost settled"
        extra = {"settled": True}
    except BudgetSpent as exc:
        status, message = Status.BUDGET, f"{exc}; best weights so far kept"
    except ClusterLost as exc:
        # like a stop: the best weights so far are the result; nothing is left to evaluate on
        status, message = Status.STOPPED, f"{exc}; best weights so far kept"
        extra = {**extra, "cluster_lost": str(exc)}
    weights = problem.weights_from_free(session.best_q)
    runs_final = _final_runs(session, "cluster_lost" in extra)
    wall_s = time.perf_counter() - session.started
    if session.njev_numerical:
        extra = {**extra, "gradients": numerical_note(evaluator, session.njev_numerical)}
    if session.failures:
        extra = {
            **extra,
            "failed_evaluations": len(session.failures),
            "first_failure": session.failures[0],
        }
    result = TuningResult(
        method=method,
        weights=weights,
        initial_weights=problem.bounds.p0.copy(),
        cost_initial=cost_initial,
        cost_final=session.best_cost,
        deviations_initial=total_deviations(runs_initial),
        deviations_final=total_deviations(runs_final),
        status=status,
        message=message,
        nit=session.nit,
        nfev=session.nfev,
        njev=session.njev,
        wall_s=wall_s,
        history=session.history,
        runs_initial=runs_initial,
        runs_final=runs_final,
        options=dataclasses.asdict(opts),
        extra=extra,
        compute=evaluator.describe(),
        names=problem.names,
        simulation={
            "component": problem.component,
            # the actuator the weights were tuned behind: a tuned T_d or τ at its result
            "plant": _plant_record(problem, weights),
            "schedule": problem.schedule.describe(),
        },
    )
    if not explain or "cluster_lost" in extra:  # a lost cluster: nothing to explain it on
        return result
    return _explained(result, problem, session.stop, evaluator)


def _plant_record(problem: TuningProblem, weights: np.ndarray) -> dict[str, object]:
    """The plant as tuned behind, and for a component that steers by angle its rate limit
    in the steering's rad/s too (``steer_rate_limit``): the plant limits |κ̇| in 1/(m·s),
    which is not the unit its engineer sets the node's limit in."""
    record = problem.simulation.plant_for(weights).describe()
    scale = get_component(problem.component).steer_rate_scale(problem.settings)
    if "rate_limit" in record and scale is not None:
        record["steer_rate_limit"] = float(record["rate_limit"]) * scale
    return record


def numerical_note(evaluator: Evaluator, jacobians: int | None = None) -> str:
    """The result's word that its gradients are numerical, and why."""
    why = (
        f"the {evaluator.backend.name} backend computes no sensitivities"
        if not evaluator.has_sensitivities
        else "asked for with gradient = central"
    )
    count = f"; {jacobians} Jacobian{'s' if jacobians != 1 else ''}" if jacobians else ""
    return (
        "numerical: central differences of whole closed-loop runs, two per parameter and "
        f"drive ({why}{count})"
    )


def _fails_at_start(failures: Sequence[str]) -> ConfigError:
    return ConfigError(f"the planner fails with the start weights: {'; '.join(failures)}")


def _final_runs(session: TuningSession, cluster_lost: bool) -> list[ClosedLoopRun]:
    """The runs at the best weights, made again here when the evaluator has lost its
    cluster: the drives are on this machine too, and the best weights must be written."""
    if not cluster_lost or session.best_has_runs:
        return session.best_runs()
    problem = session.problem
    with make_evaluator("threads") as local:
        local.prepare(problem.drives, problem.simulation, problem.backend)
        weights = problem.weights_from_free(session.best_q)
        return list(local.evaluate(weights, want=RUNS)[0].runs)


def explain(
    result: TuningResult,
    problem: TuningProblem,
    evaluator: Evaluator,
    stop: threading.Event | None = None,
) -> TuningResult:
    """What ``tune(..., explain=True)`` adds, for a caller that tuned with ``explain=False``
    so as to say what it is doing meanwhile (the report takes seconds of closed-loop runs)."""
    if "cluster_lost" in result.extra:  # nothing is left to explain it on
        return result
    return _explained(result, problem, stop or threading.Event(), evaluator)


def _explained(
    result: TuningResult, problem: TuningProblem, stop: threading.Event, evaluator: Evaluator
) -> TuningResult:
    """``result`` with the identifiability report and the diagnosis at its weights."""
    started = time.perf_counter()
    ident, diagnosis, notes = _explain(
        problem, result.weights, result.cost_initial, result.cost_final, stop, evaluator
    )
    extra = {
        **result.extra,
        "identifiability": ident,
        **notes,
        "explain_s": time.perf_counter() - started,
    }
    if ident.get("numerical") and "gradients" not in extra:
        extra["gradients"] = numerical_note(evaluator)
    return dataclasses.replace(result, extra=extra, diagnosis=diagnosis)


def _explain(
    problem: TuningProblem,
    weights: np.ndarray,
    cost_initial: float,
    cost_final: float,
    stop: threading.Event,
    evaluator: Evaluator,
) -> tuple[dict[str, Any], Diagnosis | None, dict[str, Any]]:
    """Identifiability report and diagnosis of a finished run, never at the cost of its result.

    Both evaluate through ``evaluator``. A backend without sensitivities gets its
    report from a Jacobian of finite differences within the problem's bounds (two runs
    per parameter and drive, every parameter: the report's eigen-directions span them
    all). After a Stop no further closed-loop run is made. A failure of either is
    recorded in the returned notes instead of raised.
    """
    notes: dict[str, Any] = {}
    ident: dict[str, Any] = {"available": False, "reason": "not computed: the run was stopped"}
    diagnosis = None
    try:
        if not stop.is_set():
            steps = Steps.of(problem.bounds)
            ident = _identifiability(evaluator, weights, problem.free_mask, stop, steps)
        costs = evaluator_costs(evaluator, stop.is_set)
        diagnosis = diagnose(problem, weights, cost_initial, cost_final, ident, costs)
    except Exception as exc:  # a diagnosis must never discard the result
        notes["diagnosis_failed"] = f"{type(exc).__name__}: {exc}"
    return ident, diagnosis, notes


def _identifiability(
    evaluator: Evaluator,
    weights: np.ndarray,
    free: np.ndarray,
    stop: threading.Event,
    steps: Steps,
) -> dict[str, Any]:
    """The identifiability report, or why there is none; never raises."""
    try:
        return identifiability(evaluator, weights, free, stop.is_set, steps)
    except Stopped:
        return {"available": False, "reason": "not computed: stopped during the report"}
    except Exception as exc:  # a report must never discard the result
        return {"available": False, "reason": f"failed: {type(exc).__name__}: {exc}"}

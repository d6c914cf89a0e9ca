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
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .closed_loop import ClosedLoopRun, Stopped, run_from_trace
from .cost import Q_J, residuals
from .errors import ConfigError
from .identifiability import identifiability
from .options import coerce
from .problem import TuningProblem, total_cost, total_deviations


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


@dataclass(frozen=True, eq=False)
class TuningResult:
    """The outcome: best weights found, with the initial and final closed-loop runs."""

    method: str
    weights: np.ndarray
    initial_weights: np.ndarray
    cost_initial: float
    cost_final: float
    deviations_initial: dict[str, float]
    deviations_final: dict[str, float]
    iterations: int
    evaluations: int
    interrupted: bool
    message: str
    wall_s: float
    history: list[tuple[int, float, float]]
    runs_initial: list[ClosedLoopRun]
    runs_final: list[ClosedLoopRun]
    options: Mapping[str, Any]
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def improvement(self) -> float:
        """Relative cost reduction, 0…1."""
        return 1.0 - self.cost_final / self.cost_initial if self.cost_initial > 0 else 0.0


class TuningSession:
    """The tuner's view of a problem in free coordinates q, with bookkeeping."""

    def __init__(
        self,
        problem: TuningProblem,
        callback: Callback | None = None,
        stop: threading.Event | None = None,
        max_iter: int | None = None,
    ) -> None:
        self.problem = problem
        self.max_iter = max_iter
        self.callback = callback
        self.stop = stop or threading.Event()
        self.evaluations = 0
        self.iterations = 0
        self.started = time.perf_counter()
        self.history: list[tuple[int, float, float]] = []
        self.q0 = problem.free_from_weights(problem.bounds.p0)
        self.best_cost = float("inf")
        self.best_q = self.q0.copy()
        self.best_runs: list[ClosedLoopRun] = []
        self.failures: list[str] = []
        self._memo: dict[bytes, list[ClosedLoopRun]] = {}
        self._sens_memo: dict[bytes, list[np.ndarray]] = {}

    @property
    def dim(self) -> int:
        return int(self.q0.size)

    def check_stop(self) -> None:
        if self.stop.is_set():
            raise Stopped

    def runs(self, q: np.ndarray, *, stoppable: bool = True) -> list[ClosedLoopRun]:
        """Closed-loop runs at q; every evaluation counts and may become the best."""
        if stoppable:
            self.check_stop()
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if key in self._memo:
            return self._memo[key]
        weights = self.problem.weights_from_free(q)
        runs = self.problem.evaluate(weights, should_stop=self.stop.is_set if stoppable else None)
        self._record(q, runs)
        return runs

    def _record(self, q: np.ndarray, runs: list[ClosedLoopRun]) -> None:
        """Book one evaluation per drive at q: memo, count, failures, best."""
        if len(self._memo) >= 64:
            self._memo.pop(next(iter(self._memo)))
        self._memo[q.tobytes()] = runs
        self.evaluations += len(runs)
        cost = total_cost(runs)
        for run in runs:
            if run.failure is not None:
                self.failures.append(run.failure)
        if np.isfinite(cost) and cost < self.best_cost:
            self.best_cost, self.best_q, self.best_runs = cost, q.copy(), runs

    def runs_many(self, qs: Sequence[np.ndarray]) -> list[list[ClosedLoopRun]]:
        """Runs at many q (finite differences, sigma points, multi-start), batched in one
        compiled pass per drive on the fast backend; each counts like :meth:`runs`."""
        self.check_stop()
        qs = [np.asarray(q, dtype=float) for q in qs]
        if self.problem.backend != "fast":
            return [self.runs(q) for q in qs]
        from . import fast

        todo = list({q.tobytes(): q for q in qs if q.tobytes() not in self._memo}.values())
        found = {q.tobytes(): self._memo[q.tobytes()] for q in qs if q.tobytes() in self._memo}
        if todo:
            problem = self.problem
            weights = np.array([problem.weights_from_free(q) for q in todo])
            traces = [
                fast.run_many(drive, problem.settings, weights, should_stop=self.stop.is_set)
                for drive in problem.drives
            ]
            for j, q in enumerate(todo):
                runs = [
                    run_from_trace(drive, problem.settings, per_drive[j])
                    for drive, per_drive in zip(problem.drives, traces, strict=True)
                ]
                self._record(q, runs)
                found[q.tobytes()] = runs
        return [found[q.tobytes()] for q in qs]

    def cost(self, q: np.ndarray) -> float:
        return total_cost(self.runs(q))

    def costs(self, qs: Sequence[np.ndarray]) -> np.ndarray:
        """J at many q in one batched pass (see :meth:`runs_many`)."""
        return np.array([total_cost(runs) for runs in self.runs_many(qs)])

    def residuals(self, q: np.ndarray) -> np.ndarray:
        """Stacked √Q_J-weighted residuals of all drives, so that J = ‖r‖²."""
        return self._stacked_residuals(self.runs(q))

    def _stacked_residuals(self, runs: list[ClosedLoopRun]) -> np.ndarray:
        return np.concatenate(
            [
                residuals(run.states, drive)
                for run, drive in zip(runs, self.problem.drives, strict=True)
            ]
        )

    def exact_gradients(self, method: str) -> bool:
        """Whether gradients asked for with ``method`` come from exact sensitivities."""
        if method not in ("exact", "central"):
            raise ConfigError(f"gradient method must be 'exact' or 'central', got {method!r}")
        return method == "exact" and self.problem.backend == "fast"

    def _sensitivities(self, q: np.ndarray) -> tuple[list[ClosedLoopRun], list[np.ndarray]]:
        """Runs at q with dxₜ/dq (n×4×dim per drive): one evaluation per drive.

        dp/dq is the tanh substitution's Jacobian for the free weights (the held ones
        do not move); the runs go through the same bookkeeping as :meth:`runs`.
        """
        self.check_stop()
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if key in self._sens_memo and key in self._memo:
            return self._memo[key], self._sens_memo[key]
        from . import fast

        problem = self.problem
        free = problem.free_mask
        p_tilde = problem.transform.to_free(problem.bounds.p0)
        p_tilde[free] = q
        dp_dq = problem.transform.jacobian(p_tilde)[free]
        weights = problem.weights_from_free(q)
        runs, sens = [], []
        for drive in problem.drives:
            trace, dx_dp = fast.run_with_sensitivities(
                drive, problem.settings, weights, should_stop=self.stop.is_set
            )
            runs.append(run_from_trace(drive, problem.settings, trace))
            sens.append(dx_dp[:, :, free] * dp_dq)
        self._record(q, runs)
        if len(self._sens_memo) >= 4:
            self._sens_memo.pop(next(iter(self._sens_memo)))
        self._sens_memo[key] = sens
        return runs, sens

    def gradient(self, q: np.ndarray, step: float = 1e-4, *, method: str = "exact") -> np.ndarray:
        """∇_q J: exact through the closed loop's forward sensitivities on the fast backend
        (one evaluation per drive), else by central differences (2·dim runs per drive)."""
        if self.exact_gradients(method):
            runs, sens = self._sensitivities(q)
            grad = np.zeros(self.dim)
            for run, drive, s in zip(runs, self.problem.drives, sens, strict=True):
                err = (run.states - drive.measured_states()) * Q_J
                grad += 2.0 * np.einsum("tc,tcj->j", err, s)
            return grad if np.isfinite(total_cost(runs)) else np.full(self.dim, np.nan)
        costs = self.costs(self._central_points(q, step))
        return (costs[0::2] - costs[1::2]) / (2 * step)

    def residual_jacobian(
        self, q: np.ndarray, step: float = 1e-4, *, method: str = "exact"
    ) -> np.ndarray:
        """∂r/∂q, exact on the fast backend (see :meth:`gradient`), else by central differences."""
        if self.exact_gradients(method):
            _, sens = self._sensitivities(q)
            scale = np.sqrt(Q_J)[None, :, None]
            return np.vstack([(s * scale).reshape(-1, self.dim) for s in sens])
        runs = self.runs_many(self._central_points(q, step))
        res = [self._stacked_residuals(r) for r in runs]
        return np.column_stack(
            [(res[2 * i] - res[2 * i + 1]) / (2 * step) for i in range(self.dim)]
        )

    def _central_points(self, q: np.ndarray, step: float) -> list[np.ndarray]:
        """q + step·eᵢ, q − step·eᵢ for each free coordinate i, in that order."""
        points = []
        for i in range(self.dim):
            e = np.zeros(self.dim)
            e[i] = step
            points += [q + e, q - e]
        return points

    def report(self, cost: float, q: np.ndarray, progress: float | None = None) -> None:
        """Record one iteration and tell the callback; then honour a stop request."""
        self.iterations += 1
        self.history.append((self.iterations, float(cost), self.best_cost))
        if self.callback is not None:
            self.callback(
                IterationInfo(
                    iteration=self.iterations,
                    cost=float(cost),
                    weights=self.problem.weights_from_free(q),
                    best_cost=self.best_cost,
                    best_weights=self.problem.weights_from_free(self.best_q),
                    evaluations=self.evaluations,
                    elapsed_s=time.perf_counter() - self.started,
                    progress=progress,
                    best_runs=tuple(self.best_runs),
                )
            )
        self.check_stop()
        if self.max_iter is not None and self.iterations >= self.max_iter:
            raise IterationLimit


class IterationLimit(Exception):
    """Raised by :meth:`TuningSession.report` once the caller's iteration limit is reached."""


TunerRun = Callable[[TuningSession, Any], tuple[str, dict[str, Any]]]


@dataclass(frozen=True)
class TunerSpec:
    """A registered tuner: its name, a one-line summary, its options dataclass and its run."""

    name: str
    summary: str
    options: type
    run: TunerRun


TUNERS: dict[str, TunerSpec] = {}


def register_tuner(name: str, summary: str, options: type) -> Callable[[TunerRun], TunerRun]:
    """Decorator: add a tuner to the registry that the CLI and the app list."""

    def add(run: TunerRun) -> TunerRun:
        TUNERS[name] = TunerSpec(name=name, summary=summary, options=options, run=run)
        return run

    return add


def available_tuners() -> dict[str, TunerSpec]:
    from . import tuners  # noqa: F401  (registers the built-in tuners)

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
) -> TuningResult:
    """Tune ``problem`` with the registered tuner ``method``; see the module docstring.

    ``max_iter`` caps the iterations of any tuner (the CLI's ``--max-iter``), on
    top of the tuner's own stopping rules.
    """
    spec = _spec(method)
    opts = make_options(method, options)
    if max_iter is not None and max_iter < 1:
        raise ConfigError(f"max_iter must be at least 1, got {max_iter}")
    session = TuningSession(problem, callback=callback, stop=stop, max_iter=max_iter)
    interrupted = False
    extra: dict[str, Any] = {}
    runs_initial = session.runs(session.q0, stoppable=False)
    cost_initial = total_cost(runs_initial)
    if not np.isfinite(cost_initial):
        reasons = "; ".join(r.failure or "" for r in runs_initial if r.failure)
        raise ConfigError(f"the planner fails with the start weights: {reasons}")
    try:
        message, extra = spec.run(session, opts)
    except Stopped:
        interrupted, message = True, "stopped by the user; best weights so far kept"
    except IterationLimit:
        message = f"stopped at the iteration limit ({max_iter})"
    weights = problem.weights_from_free(session.best_q)
    extra = {
        **extra,
        "identifiability": identifiability(
            problem.drives, problem.settings, weights, problem.free_mask
        ),
    }
    if session.failures:
        extra = {
            **extra,
            "failed_evaluations": len(session.failures),
            "first_failure": session.failures[0],
        }
    return TuningResult(
        method=method,
        weights=weights,
        initial_weights=problem.bounds.p0.copy(),
        cost_initial=cost_initial,
        cost_final=session.best_cost,
        deviations_initial=total_deviations(runs_initial),
        deviations_final=total_deviations(session.best_runs),
        iterations=session.iterations,
        evaluations=session.evaluations,
        interrupted=interrupted,
        message=message,
        wall_s=time.perf_counter() - session.started,
        history=session.history,
        runs_initial=runs_initial,
        runs_final=session.best_runs,
        options=dataclasses.asdict(opts),
        extra=extra,
    )

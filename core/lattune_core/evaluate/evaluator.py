"""One way to evaluate weight sets on a set of drives: the :class:`Evaluator`.

Every closed-loop evaluation of the tuners, identifiability and campaigns goes
through an evaluator: :meth:`Evaluator.prepare` registers the drives, the
:class:`~.sim.Simulation` (planner settings, plant, schedule) and backend once (so a
distributed evaluator can ship and cache each drive on its workers once), then
:meth:`Evaluator.evaluate` takes a batch of parameter sets θ (m×P) and returns one
:class:`Evaluation` per set, in the drives' order. What comes back per drive is what
the caller asks for (:class:`Want`): always the cost J, and only if asked the
residuals, the gradient ∂J/∂θ, the residuals' Jacobian ∂r/∂θ, or the whole closed-
loop run. Each is reduced where the run was made (on a worker, for a cluster), so a
population of costs weighs a few bytes per drive instead of the 72 bytes per sample
of the states. Terms are summed over drives in that fixed order, so every evaluator
returns the same numbers bit for bit. Sensitivities a backend does not compute come from
finite differences (:mod:`.finite_differences`), whose points every evaluator runs as
one more population of its own.

Here: :class:`SerialEvaluator` (this thread) and :class:`ThreadedEvaluator`
(a thread pool; the compiled planner releases the GIL). Work is split into
jobs of (drive, a slice of the weight sets), each one :func:`evaluate_drive`
call; the stop check runs before every job. Another evaluator (Dask) implements
:meth:`Evaluator.prepare` and :meth:`Evaluator._evaluate` with the same two
module functions, :func:`evaluate_drive` on the workers and :func:`assemble`
here, and registers itself with :func:`register_evaluator`.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from ..backends import Backend, get_backend
from ..cost import Channels, channel_weights, residuals
from ..drive import DriveLog
from ..sim import ClosedLoopRun, Simulation, Stopped, run_from_trace
from . import finite_differences
from .finite_differences import Steps

if TYPE_CHECKING:
    from .limits import Penalty
    from .objective import KpiObjective

StopCheck = Callable[[], bool] | None
T = TypeVar("T")


@dataclass(frozen=True)
class Want:
    """What an evaluation sends back per drive besides J and whether the planner failed."""

    residuals: bool = False  # r = √Q_J (xₜ − C y_d,ₜ), so that J = ‖r‖²
    gradient: bool = False  # ∂J/∂θ (P)
    jacobian: bool = False  # ∂r/∂θ (rows of r × P)
    runs: bool = False  # the closed-loop run itself: states, inputs, deviations
    # JᵀJ (P×P), Jᵀr (P) and the count of rows of r, summed over the drive's samples where it
    # ran: the Gauss–Newton normal equations, P² + P + 1 floats however long the drive
    normal: bool = False
    # the sensitivities by finite differences even where the backend has them (a tuner's
    # gradient = "central"); a backend without them always gets finite differences
    numerical: bool = False
    # the entries of θ whose sensitivities are read (a tuning's free ones; None: all): a
    # backend that can (``Backend.sensitivity_columns``) carries only their tangents, and
    # the others' columns of the gradient, Jacobian and normal equations may come back 0
    columns: tuple[int, ...] | None = None

    @property
    def sensitivities(self) -> bool:
        """Whether the closed loop must carry its forward sensitivities dxₜ/dp."""
        return self.gradient or self.jacobian or self.normal

    def __or__(self, other: Want) -> Want:
        merged = Want(*(a or b for a, b in zip(self.flags(), other.flags(), strict=True)))
        asked = [w.columns for w in (self, other) if w.sensitivities]
        if not asked or None in asked:
            return merged
        return dataclasses.replace(merged, columns=tuple(sorted(set().union(*asked))))

    def within(self, other: Want) -> bool:
        """Whether an evaluation that had ``other`` holds everything this asks for
        (sensitivities made the way this asks: exact, or by differences, of every column
        this reads)."""
        held = all(b or not a for a, b in zip(self.flags()[:5], other.flags()[:5], strict=True))
        if not self.sensitivities:
            return held
        covered = other.columns is None or (
            self.columns is not None and set(self.columns) <= set(other.columns)
        )
        return held and self.numerical == other.numerical and covered

    def flags(self) -> tuple[bool, bool, bool, bool, bool, bool]:
        return (
            self.residuals, self.gradient, self.jacobian, self.runs, self.normal, self.numerical
        )  # fmt: skip


COST = Want()
RESIDUALS = Want(residuals=True)
GRADIENT = Want(gradient=True)
JACOBIAN = Want(residuals=True, jacobian=True)
RUNS = Want(residuals=True, runs=True)
NORMAL = Want(normal=True)


@dataclass(frozen=True, eq=False)
class NormalEquations:
    """One drive's (or the campaign's) Gauss–Newton terms: JᵀJ, Jᵀr and the rows of r."""

    jtj: np.ndarray
    jtr: np.ndarray
    rows: int

    def __add__(self, other: NormalEquations) -> NormalEquations:
        return NormalEquations(self.jtj + other.jtj, self.jtr + other.jtr, self.rows + other.rows)


@dataclass(frozen=True, eq=False)
class DriveResult:
    """One weight set on one drive, reduced to what was asked for (see :class:`Want`)."""

    cost: float
    failure: str | None = None
    residuals: np.ndarray | None = None
    gradient: np.ndarray | None = None
    jacobian: np.ndarray | None = None
    run: ClosedLoopRun | None = None
    normal: NormalEquations | None = None
    closed_loops: int = 1  # the runs this took (1 + 2k with finite differences)

    @classmethod
    def of(
        cls,
        run: ClosedLoopRun,
        drive: DriveLog,
        want: Want,
        sensitivities: np.ndarray | None,
        channels: Channels,
        penalty: Penalty | None = None,
        grading: KpiObjective | None = None,
    ) -> DriveResult:
        """Reduce ``run`` (and dxₜ/dθ, n×channels×P, when computed) to what ``want`` asks
        for, with the component's cost ``channels``. A ``penalty`` (KPI limits) appends its
        residuals r_c to r, so that the cost is J + ‖r_c‖² and every derivative has its
        terms: the one place where the tuners meet the limits. A ``grading`` (the KPI
        objective) stands in for J and its residuals the same way."""
        if grading is not None:
            return cls._graded(run, drive, want, sensitivities, grading)._penalised(
                run, drive, want, sensitivities, penalty
            )
        needs_r = want.residuals or want.gradient or want.normal
        r = residuals(run.states, drive, channels) if needs_r else None
        gradient = jacobian = normal = None
        if want.sensitivities:
            if sensitivities is None:
                raise ValueError("the gradient and the Jacobian need the sensitivities")
            dr_dp = sensitivities * np.sqrt(channel_weights(drive, channels))[None, :, None]
            if want.gradient:  # ∂J/∂p = 2 rᵀ ∂r/∂p
                gradient = 2.0 * np.einsum("tc,tcj->j", r.reshape(dr_dp.shape[:2]), dr_dp)
            if want.jacobian:
                jacobian = dr_dp.reshape(-1, sensitivities.shape[-1])
            if want.normal:
                flat = dr_dp.reshape(-1, sensitivities.shape[-1])
                normal = NormalEquations(flat.T @ flat, flat.T @ r, len(r))
        return cls(
            cost=run.cost,
            failure=run.failure,
            residuals=r if want.residuals else None,
            gradient=gradient,
            jacobian=jacobian,
            run=run if want.runs else None,
            normal=normal,
        )._penalised(run, drive, want, sensitivities, penalty)

    @classmethod
    def _graded(
        cls,
        run: ClosedLoopRun,
        drive: DriveLog,
        want: Want,
        sensitivities: np.ndarray | None,
        grading: KpiObjective,
    ) -> DriveResult:
        """The reduction with the KPI objective's residuals in place of J's."""
        r, dr = grading.residuals(drive, run.states, sensitivities if want.sensitivities else None)
        if want.sensitivities and dr is None:
            raise ValueError("the gradient and the Jacobian need the sensitivities")
        return cls(
            cost=float(r @ r),
            failure=run.failure,
            residuals=r if want.residuals else None,
            gradient=2.0 * (r @ dr) if want.gradient and dr is not None else None,
            jacobian=dr if want.jacobian else None,
            run=run if want.runs else None,
            normal=NormalEquations(dr.T @ dr, dr.T @ r, len(r))
            if want.normal and dr is not None
            else None,
        )

    def _penalised(
        self,
        run: ClosedLoopRun,
        drive: DriveLog,
        want: Want,
        sensitivities: np.ndarray | None,
        penalty: Penalty | None,
    ) -> DriveResult:
        """This reduction with the limits' residuals r_c appended (None: as it is)."""
        if penalty is None:
            return self
        r_c, dr_c = penalty.residuals(
            drive, run.states, sensitivities if want.sensitivities else None
        )
        gradient, jacobian, normal = self.gradient, self.jacobian, self.normal
        if dr_c is not None:
            if gradient is not None:
                gradient = gradient + 2.0 * (r_c @ dr_c)
            if jacobian is not None:
                jacobian = np.vstack([jacobian, dr_c])
            if normal is not None:
                normal = normal + NormalEquations(dr_c.T @ dr_c, dr_c.T @ r_c, len(r_c))
        residuals = None if self.residuals is None else np.concatenate([self.residuals, r_c])
        return dataclasses.replace(
            self,
            cost=self.cost + float(r_c @ r_c),
            residuals=residuals,
            gradient=gradient,
            jacobian=jacobian,
            normal=normal,
        )


@dataclass(frozen=True, eq=False)
class Evaluation:
    """One weight set on every drive of the evaluator, in the drives' order."""

    weights: np.ndarray
    per_drive: tuple[DriveResult, ...]
    want: Want = COST
    numerical: bool = False  # its sensitivities came from finite differences

    @property
    def closed_loops(self) -> int:
        """The closed-loop runs it took on all drives (finite differences' included)."""
        return sum(d.closed_loops for d in self.per_drive)

    def _parts(self, name: str) -> list[Any]:
        """Each drive's ``name`` (a :class:`Want` flag), which must have been asked for."""
        if not getattr(self.want, name):
            raise ValueError(f"this evaluation did not ask for the {name}")
        field = "run" if name == "runs" else name
        return [getattr(d, field) for d in self.per_drive]

    @property
    def costs(self) -> np.ndarray:
        """J per drive."""
        return np.array([d.cost for d in self.per_drive])

    @property
    def cost(self) -> float:
        """The campaign's J: the sum over drives, always in the drives' order."""
        total = 0.0
        for d in self.per_drive:
            total += d.cost
        return total

    @property
    def failures(self) -> tuple[str, ...]:
        return tuple(d.failure for d in self.per_drive if d.failure is not None)

    @property
    def runs(self) -> tuple[ClosedLoopRun, ...]:
        return tuple(self._parts("runs"))

    @property
    def residuals(self) -> np.ndarray:
        """All drives' residuals stacked in the drives' order."""
        return np.concatenate(self._parts("residuals"))

    @property
    def gradient(self) -> np.ndarray:
        """∂J/∂θ of the campaign's J: the drives' terms summed in the drives' order."""
        total = np.zeros(len(self.weights))
        for g in self._parts("gradient"):
            total = total + g
        return total

    @property
    def jacobian(self) -> np.ndarray:
        """∂r/∂θ (rows of :attr:`residuals` × P), the drives stacked in their order."""
        return np.vstack(self._parts("jacobian"))

    @property
    def normal(self) -> NormalEquations:
        """JᵀJ, Jᵀr and the rows of the campaign's r: the drives' terms summed in their order."""
        parts = self._parts("normal")
        total = parts[0]
        for part in parts[1:]:
            total = total + part
        return total


# Closed-loop runs one evaluate_drive call holds at once (each evaluator thread one call):
# 4 sets of a one-hour drive at 12.5 Hz (1.8 MB each), a whole population of a drive of
# minutes. A one-hour drive's diagnosis peaked at 336 MB with its 64 check runs held at
# once, 285 MB in groups of this size (bench lm, target 300 MB), in the same time.
BATCH_BYTES = 8 * 2**20


def run_bytes(drive: DriveLog, n_params: int, want: Want = COST) -> int:
    """About what one set's closed-loop run on ``drive`` holds while it runs (8-byte floats):
    states (4) and input per sample, and with sensitivities dxₜ/dθ (4 × P) per sample."""
    per_sample = 5 + (4 * n_params if want.sensitivities else 0)
    return 8 * per_sample * drive.n_samples


def evaluate_drive(
    backend: Backend,
    drive: DriveLog,
    sim: Simulation,
    weights: np.ndarray,
    *,
    want: Want = COST,
    should_stop: StopCheck = None,
    batch_bytes: int = BATCH_BYTES,
) -> list[DriveResult]:
    """m parameter sets (m×P) on one drive: the unit of work of every evaluator.

    The sets run in groups of at most ``batch_bytes`` of closed-loop runs (states,
    inputs and, for sensitivities, dxₜ/dθ: :func:`run_bytes`), each group reduced to
    what ``want`` asks before the next starts: a batch of 64 sets on a one-hour
    drive held 92 MB of states at once for 64 costs. A set's result does not depend
    on the sets run beside it, so the grouping changes no number.
    """
    if should_stop is not None and should_stop():
        raise Stopped
    weights = np.atleast_2d(np.asarray(weights, dtype=float))
    if want.sensitivities and backend.sensitivities is None:
        raise ValueError(f"the {backend.name} backend computes no sensitivities")
    per_group = max(1, batch_bytes // run_bytes(drive, weights.shape[1], want))
    restricted = (
        {"columns": want.columns}
        if want.columns is not None and backend.sensitivity_columns
        else {}
    )
    channels = sim.channels
    results: list[DriveResult] = []
    for lo in range(0, len(weights), per_group):
        group = weights[lo : lo + per_group]
        if want.sensitivities:
            pairs = backend.sensitivities(drive, sim, group, should_stop, **restricted)
        else:
            pairs = [(trace, None) for trace in backend.runs(drive, sim, group, should_stop)]
        results += [
            DriveResult.of(
                run_from_trace(drive, sim, trace),
                drive,
                want,
                sens,
                channels,
                sim.penalty,
                sim.grading,
            )
            for trace, sens in pairs
        ]
        del pairs  # the group's runs, before the next group's
    return results


def assemble(
    weights: np.ndarray, per_drive: Sequence[Sequence[DriveResult]], want: Want = COST
) -> list[Evaluation]:
    """Evaluations per weight set from per-drive results (``per_drive[i][j]``: drive i, set j)."""
    return [
        Evaluation(np.array(w), tuple(results[j] for results in per_drive), want)
        for j, w in enumerate(np.atleast_2d(weights))
    ]


def usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class Evaluator(ABC):
    """Evaluates batches of weight sets on registered drives (see the module docstring)."""

    name = "evaluator"
    # whether runs come back in this process, so that keeping them costs no transfer (a
    # cluster's cross the network: a UI asks for them only when the best weights improve)
    runs_are_local = True

    def __init__(self) -> None:
        self.drives: tuple[DriveLog, ...] = ()
        self.sim = Simulation()
        self._backend: Backend | None = None

    @property
    def backend(self) -> Backend:
        if self._backend is None:
            raise RuntimeError("the evaluator has no drives yet: call prepare() first")
        return self._backend

    def prepare(
        self, drives: Sequence[DriveLog], sim: Simulation | Any, backend: str | None
    ) -> None:
        """Register the drives, simulation and backend that :meth:`evaluate` works on
        (the default component's settings alone: the ideal plant, constant weights; backend
        None: the component's default)."""
        self.drives, self.sim = tuple(drives), Simulation.of(sim)
        self._backend = get_backend(backend, self.sim.component)

    @property
    def has_sensitivities(self) -> bool:
        return self.backend.sensitivities is not None

    def evaluate(
        self,
        weights: np.ndarray,
        *,
        want: Want = COST,
        should_stop: StopCheck = None,
        steps: Steps | None = None,
        centres: Sequence[Evaluation | None] | None = None,
    ) -> list[Evaluation]:
        """One :class:`Evaluation` per row of ``weights`` (θ, m×P), in order, holding ``want``.

        Sensitivities the backend lacks (or asked for numerically) come from finite
        differences (:mod:`.finite_differences`), within ``steps`` (None: the component's
        bounds, every entry), their points evaluated here as one more population;
        ``centres`` are evaluations already made at the rows, which they need not repeat.
        """
        if finite_differences.needed(want, self.has_sensitivities):
            steps = steps or Steps.of_simulation(self.sim)
            return finite_differences.evaluate(
                self._evaluate, weights, want, steps, should_stop, centres
            )
        return self._evaluate(weights, want=want, should_stop=should_stop)

    def closed_loops(
        self, want: Want, steps: Steps | None = None, centre: Evaluation | None = None
    ) -> int:
        """The closed-loop runs one weight set's evaluation holding ``want`` takes."""
        if finite_differences.needed(want, self.has_sensitivities):
            steps = steps or Steps.of_simulation(self.sim)
            return finite_differences.closed_loops(steps, want, centre, len(self.drives))
        return len(self.drives)

    @abstractmethod
    def _evaluate(
        self, weights: np.ndarray, *, want: Want = COST, should_stop: StopCheck = None
    ) -> list[Evaluation]:
        """:meth:`evaluate` of sensitivities the backend computes, or none."""

    def run_on(
        self, drive: int, task: Callable[..., T], *args: Any, should_stop: StopCheck = None
    ) -> T:
        """``task(backend, drive, sim, *args, should_stop=…)`` where drive ``drive``
        lives: here, or on the worker that holds it (the UKF's stretches of samples).
        ``task`` must be a module-level function, so that a worker can import it."""
        return task(self.backend, self.drives[drive], self.sim, *args, should_stop=should_stop)

    def describe(self) -> dict[str, Any]:
        """Where the evaluations run, for the result's ``compute``: kind, address, workers,
        threads, and the seconds a warm-up took before the first evaluation (None: none)."""
        return {"kind": self.name, "address": None, "workers": 1, "threads": 1, "warm_up_s": None}

    def close(self) -> None:  # noqa: B027  (most evaluators hold nothing to release)
        """Release what the evaluator holds (threads, workers)."""

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class SerialEvaluator(Evaluator):
    """Every job in the calling thread, drive after drive."""

    name = "serial"

    def __init__(self) -> None:
        super().__init__()
        self._prepared: list[Any] = []

    def prepare(
        self, drives: Sequence[DriveLog], sim: Simulation | Any, backend: str | None
    ) -> None:
        super().prepare(drives, sim, backend)
        prep = self.backend.prepare
        # holding the per-drive data keeps it in the backend's cache while this evaluator lives
        self._prepared = [prep(d, self.sim) for d in self.drives] if prep is not None else []

    def _chunks(self) -> int:
        """Into how many slices a batch of weight sets is cut per drive."""
        return 1

    def _map(self, fn: Callable[[Any], list[DriveResult]], jobs: Iterable[Any]) -> list[Any]:
        return [fn(job) for job in jobs]

    def _evaluate(
        self, weights: np.ndarray, *, want: Want = COST, should_stop: StopCheck = None
    ) -> list[Evaluation]:
        weights = np.atleast_2d(np.asarray(weights, dtype=float))
        m = len(weights)
        size = -(-m // max(1, min(m, self._chunks())))
        jobs = [(i, lo) for i in range(len(self.drives)) for lo in range(0, m, size)]

        def job(item: tuple[int, int]) -> list[DriveResult]:
            i, lo = item
            return evaluate_drive(
                self.backend,
                self.drives[i],
                self.sim,
                weights[lo : lo + size],
                want=want,
                should_stop=should_stop,
            )

        done = self._map(job, jobs)
        per_drive: list[list[DriveResult]] = [[] for _ in self.drives]
        for (i, _), results in zip(jobs, done, strict=True):
            per_drive[i].extend(results)
        return assemble(weights, per_drive, want)


class ThreadedEvaluator(SerialEvaluator):
    """Jobs on a pool of ``threads`` threads (default: every usable CPU).

    A batch is cut into at least as many jobs as threads (drives, and slices of
    the weight sets when there are fewer drives than threads). Each job's result
    does not depend on the cut, so the costs equal :class:`SerialEvaluator`'s
    bit for bit. A backend that is not ``threadsafe`` runs its jobs in turn.
    """

    name = "threads"

    def __init__(self, threads: int | None = None) -> None:
        super().__init__()
        self.threads = max(1, threads or usable_cpus())
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

    def _chunks(self) -> int:
        if not self.drives or not self.backend.threadsafe:
            return 1
        return -(-self.threads // len(self.drives))

    def _map(self, fn: Callable[[Any], list[DriveResult]], jobs: Iterable[Any]) -> list[Any]:
        if self._pool is None or not self.backend.threadsafe:
            return super()._map(fn, jobs)
        return list(self._pool.map(fn, jobs))

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "threads": self.threads}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


class BatchingEvaluator(Evaluator):
    """Evaluations asked for at once by several tuners, each in its own thread, sent to
    ``inner`` together: the starts of a multi-start run go in the same tasks.

    Each of ``parties`` threads calls :meth:`evaluate` as usual and waits; once every
    party still running has asked (or :meth:`leave` has said it ended), the last one to
    arrive sends the requests to ``inner``, one batch per kind of :class:`Want`, in the
    parties' order, and hands each its evaluations. Each weight set's result does not
    depend on the batch it went in, so every party gets what it would have alone.
    ``inner`` is prepared by the caller and stays open; the parties' :meth:`prepare`
    calls must name its drives, settings and backend.
    """

    name = "batched"

    @property
    def runs_are_local(self) -> bool:  # type: ignore[override]
        return self.inner.runs_are_local

    def __init__(self, inner: Evaluator, parties: int) -> None:
        super().__init__()
        self.inner, self._active = inner, parties
        self.drives, self.sim, self._backend = inner.drives, inner.sim, inner.backend
        self._cond = threading.Condition()
        self._asked: dict[int, tuple[np.ndarray, Want, StopCheck]] = {}
        self._answers: dict[int, list[Evaluation] | BaseException] = {}
        self._sending = False
        self._run_on = threading.Lock()
        self.batches = 0  # batches sent to ``inner``, for the benchmark and tests

    def prepare(
        self, drives: Sequence[DriveLog], sim: Simulation | Any, backend: str | None
    ) -> None:
        same = len(drives) == len(self.drives) and all(
            a is b for a, b in zip(drives, self.drives, strict=True)
        )
        if not (same and Simulation.of(sim) == self.sim and backend == self.backend.name):
            raise ValueError("a batching evaluator's parties must share its drives and settings")

    def _evaluate(
        self, weights: np.ndarray, *, want: Want = COST, should_stop: StopCheck = None
    ) -> list[Evaluation]:
        ticket = threading.get_ident()
        with self._cond:
            self._asked[ticket] = (
                np.atleast_2d(np.asarray(weights, dtype=float)),
                want,
                should_stop,
            )
            self._send_if_all_asked()
            while ticket not in self._answers:
                self._cond.wait()
            answer = self._answers.pop(ticket)
        if isinstance(answer, BaseException):
            raise answer
        return answer

    def leave(self) -> None:
        """The calling party ends: the others no longer wait for it."""
        with self._cond:
            self._active -= 1
            self._send_if_all_asked()

    def _send_if_all_asked(self) -> None:
        """With the lock held: if every running party waits, evaluate their requests
        (lock released meanwhile; the parties all wait, so nothing else arrives)."""
        if self._sending or not self._asked or len(self._asked) < self._active:
            return
        asked, self._asked, self._sending = self._asked, {}, True
        self._cond.release()
        try:
            answers = self._evaluate_together(asked)
        finally:
            self._cond.acquire()
            self._sending = False
        self._answers.update(answers)
        self._cond.notify_all()

    def _evaluate_together(
        self, asked: dict[int, tuple[np.ndarray, Want, StopCheck]]
    ) -> dict[int, list[Evaluation] | BaseException]:
        answers: dict[int, list[Evaluation] | BaseException] = {}
        for want in dict.fromkeys(w for _, w, _ in asked.values()):
            tickets = [t for t, (_, w, _) in asked.items() if w == want]
            checks = [asked[t][2] for t in tickets]
            # a request that must not be stopped (a start's first runs) keeps its batch going
            stop = None if any(c is None for c in checks) else checks[0]
            try:
                done = self.inner.evaluate(
                    np.vstack([asked[t][0] for t in tickets]), want=want, should_stop=stop
                )
                self.batches += 1
            except BaseException as exc:  # every party of the batch hears it
                answers.update(dict.fromkeys(tickets, exc))
                continue
            at = 0
            for t in tickets:
                m = len(asked[t][0])
                answers[t], at = done[at : at + m], at + m
        return answers

    def run_on(
        self, drive: int, task: Callable[..., T], *args: Any, should_stop: StopCheck = None
    ) -> T:
        with self._run_on:  # one at a time: the compiled step keeps warm starts per drive
            return self.inner.run_on(drive, task, *args, should_stop=should_stop)

    def describe(self) -> dict[str, Any]:
        return self.inner.describe()


# name -> "module:Class" of an Evaluator taking keyword options (imported on first use)
EVALUATORS: dict[str, str] = {
    "serial": "lattune_core.evaluate.evaluator:SerialEvaluator",
    "threads": "lattune_core.evaluate.evaluator:ThreadedEvaluator",
    "dask": "lattune_core.evaluate.cluster:DaskEvaluator",  # needs lattune-core[dask]
}


def register_evaluator(name: str, target: str) -> None:
    """Make ``module:Class`` (an :class:`Evaluator`) available as ``name``."""
    EVALUATORS[name] = target


def make_evaluator(name: str = "threads", **options: Any) -> Evaluator:
    """A new, unprepared evaluator by registered name."""
    try:
        module, cls = EVALUATORS[name].split(":")
    except KeyError:
        raise ValueError(f"unknown evaluator {name!r}; choose from {sorted(EVALUATORS)}") from None
    return getattr(importlib.import_module(module), cls)(**options)

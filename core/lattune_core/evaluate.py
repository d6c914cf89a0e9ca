"""One way to evaluate weight sets on a set of drives: the :class:`Evaluator`.

Every closed-loop evaluation of the tuners, identifiability and campaigns goes
through an evaluator: :meth:`Evaluator.prepare` registers the drives, planner
settings and backend once (so a distributed evaluator can ship and cache each
drive on its workers once), then :meth:`Evaluator.evaluate` takes a batch of
weight sets (m×5) and returns one :class:`Evaluation` per set: the run, the
residuals and, when asked, the sensitivities dx/dp on every drive, in the
drives' order. Costs are summed over drives in that fixed order, so every
evaluator returns the same numbers bit for bit.

Here: :class:`SerialEvaluator` (this thread) and :class:`ThreadedEvaluator`
(a thread pool; the compiled planner releases the GIL). Work is split into
jobs of (drive, a slice of the weight sets), each one :func:`evaluate_drive`
call; the stop check runs before every job. Another evaluator (Dask) implements
:meth:`Evaluator.prepare` and :meth:`Evaluator.evaluate` with the same two
module functions, :func:`evaluate_drive` on the workers and :func:`assemble`
here, and registers itself with :func:`register_evaluator`.
"""

from __future__ import annotations

import importlib
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from .backends import Backend, get_backend
from .cost import residuals
from .drive import DriveLog
from .settings import PlannerSettings
from .sim import ClosedLoopRun, Stopped, run_from_trace

StopCheck = Callable[[], bool] | None


@dataclass(frozen=True, eq=False)
class DriveResult:
    """One weight set on one drive: the run, its residuals r (J = ‖r‖²), and dx/dp if asked."""

    run: ClosedLoopRun
    residuals: np.ndarray
    sensitivities: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Evaluation:
    """One weight set on every drive of the evaluator, in the drives' order."""

    weights: np.ndarray
    per_drive: tuple[DriveResult, ...]

    @property
    def runs(self) -> tuple[ClosedLoopRun, ...]:
        return tuple(d.run for d in self.per_drive)

    @property
    def costs(self) -> np.ndarray:
        """J per drive."""
        return np.array([d.run.cost for d in self.per_drive])

    @property
    def cost(self) -> float:
        """The campaign's J: the sum over drives, always in the drives' order."""
        total = 0.0
        for d in self.per_drive:
            total += d.run.cost
        return total

    @property
    def residuals(self) -> np.ndarray:
        """All drives' residuals stacked in the drives' order."""
        return np.concatenate([d.residuals for d in self.per_drive])

    @property
    def sensitivities(self) -> tuple[np.ndarray, ...] | None:
        """dxₜ/dp (n×4×5) per drive, when the evaluation asked for them."""
        sens = tuple(d.sensitivities for d in self.per_drive)
        return None if any(s is None for s in sens) else sens  # type: ignore[return-value]


def evaluate_drive(
    backend: Backend,
    drive: DriveLog,
    settings: PlannerSettings,
    weights: np.ndarray,
    *,
    sensitivities: bool = False,
    should_stop: StopCheck = None,
) -> list[DriveResult]:
    """m weight sets (m×5) on one drive: the unit of work of every evaluator."""
    if should_stop is not None and should_stop():
        raise Stopped
    weights = np.atleast_2d(np.asarray(weights, dtype=float))
    if sensitivities:
        if backend.sensitivities is None:
            raise ValueError(f"the {backend.name} backend computes no sensitivities")
        pairs = backend.sensitivities(drive, settings, weights, should_stop)
    else:
        pairs = [(trace, None) for trace in backend.runs(drive, settings, weights, should_stop)]
    out = []
    for trace, sens in pairs:
        run = run_from_trace(drive, settings, trace)
        out.append(DriveResult(run, residuals(run.states, drive), sens))
    return out


def assemble(weights: np.ndarray, per_drive: Sequence[Sequence[DriveResult]]) -> list[Evaluation]:
    """Evaluations per weight set from per-drive results (``per_drive[i][j]``: drive i, set j)."""
    return [
        Evaluation(np.array(w), tuple(results[j] for results in per_drive))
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

    def __init__(self) -> None:
        self.drives: tuple[DriveLog, ...] = ()
        self.settings = PlannerSettings()
        self._backend: Backend | None = None

    @property
    def backend(self) -> Backend:
        if self._backend is None:
            raise RuntimeError("the evaluator has no drives yet: call prepare() first")
        return self._backend

    def prepare(self, drives: Sequence[DriveLog], settings: PlannerSettings, backend: str) -> None:
        """Register the drives, settings and backend that :meth:`evaluate` works on."""
        self.drives, self.settings = tuple(drives), settings
        self._backend = get_backend(backend)

    @property
    def has_sensitivities(self) -> bool:
        return self.backend.sensitivities is not None

    @abstractmethod
    def evaluate(
        self, weights: np.ndarray, *, sensitivities: bool = False, should_stop: StopCheck = None
    ) -> list[Evaluation]:
        """One :class:`Evaluation` per row of ``weights`` (m×5), in order."""

    def step(
        self, drive: int, k: int, states: np.ndarray, weights: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One closed-loop step from sample k of drive ``drive`` for m (x, p) pairs, here."""
        if self.backend.step is None:
            raise ValueError(f"the {self.backend.name} backend has no single-step function")
        return self.backend.step(self.drives[drive], self.settings, k, states, weights)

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

    def prepare(self, drives: Sequence[DriveLog], settings: PlannerSettings, backend: str) -> None:
        super().prepare(drives, settings, backend)
        prep = self.backend.prepare
        # holding the per-drive data keeps it in the backend's cache while this evaluator lives
        self._prepared = [prep(d, settings) for d in self.drives] if prep is not None else []

    def _chunks(self) -> int:
        """Into how many slices a batch of weight sets is cut per drive."""
        return 1

    def _map(self, fn: Callable[[Any], list[DriveResult]], jobs: Iterable[Any]) -> list[Any]:
        return [fn(job) for job in jobs]

    def evaluate(
        self, weights: np.ndarray, *, sensitivities: bool = False, should_stop: StopCheck = None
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
                self.settings,
                weights[lo : lo + size],
                sensitivities=sensitivities,
                should_stop=should_stop,
            )

        done = self._map(job, jobs)
        per_drive: list[list[DriveResult]] = [[] for _ in self.drives]
        for (i, _), results in zip(jobs, done, strict=True):
            per_drive[i].extend(results)
        return assemble(weights, per_drive)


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

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


# name -> "module:Class" of an Evaluator taking keyword options (imported on first use)
EVALUATORS: dict[str, str] = {
    "serial": "lattune_core.evaluate:SerialEvaluator",
    "threads": "lattune_core.evaluate:ThreadedEvaluator",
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

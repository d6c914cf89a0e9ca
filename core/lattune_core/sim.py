"""What every backend shares: what is simulated, the trace a backend returns, and the run.

A closed-loop run re-simulates a component (:mod:`.components`) along a recorded drive:
longitudinal motion (s, v) is replayed from the recording, and the component's outputs
drive the plant (:mod:`.plants`), so a run is a pure function of (drive,
:class:`Simulation`, parameters θ). The component's checks turn a backend's trace into
notes and a failure; its cost channels turn it into J (:mod:`.cost`). This module knows
no component by name and imports none.
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .components import (
    DEFAULT_COMPONENT,
    DEFAULT_SERIES,
    Component,
    CostChannel,
    get_component,
    resolve,
)
from .cost import DEVIATIONS, deviations, tracking_cost
from .drive import DriveLog
from .errors import ConfigError
from .parameters import CONSTANT, Schedule
from .plants import IDEAL, TUNABLE, Plant

if TYPE_CHECKING:
    from .limits import Penalty
    from .objective import KpiObjective


@dataclass(frozen=True)
class Simulation:
    """What a closed-loop run simulates besides the drive and θ: the component with its
    settings, the plant it drives and the parameterisation θ → p_k.

    θ is laid out as the schedule's weights (:mod:`.parameters`) followed by the plant's
    tuned parameters (``plant.tuned``, in that order). ``planner`` holds the component's
    own settings, of the type its ``settings()`` makes (None: its defaults). ``grading`` is
    the KPI objective that replaces J in every evaluation (:mod:`.objective`; None: J),
    ``penalty`` what a tuning within KPI limits adds to it (:mod:`.limits`; None: nothing).
    """

    planner: Any = None
    plant: Plant = IDEAL
    schedule: Schedule = CONSTANT
    component: str = DEFAULT_COMPONENT
    grading: KpiObjective | None = None
    penalty: Penalty | None = None

    def __post_init__(self) -> None:
        spec = self.spec
        default = spec.settings()
        if self.planner is None:
            object.__setattr__(self, "planner", default)
        elif not isinstance(self.planner, type(default)):
            raise ConfigError(
                f"{spec.name} takes {type(default).__name__}, not {type(self.planner).__name__}"
            )
        if self.schedule.speeds and not spec.schedules:
            raise ConfigError(f"{spec.name}'s weights cannot be scheduled over speed")

    @property
    def spec(self) -> Component:
        """The component's registry entry."""
        return get_component(self.component)

    @property
    def channels(self) -> tuple[CostChannel, ...]:
        """The component's cost channels, weighed for these settings (its car)."""
        return self.spec.channels_for(self.planner)

    @classmethod
    def of(cls, settings: Any, component: str = DEFAULT_COMPONENT) -> Simulation:
        """A simulation from a component's settings alone (ideal plant, constant weights)."""
        return settings if isinstance(settings, Simulation) else cls(settings, component=component)

    @property
    def weight_names(self) -> tuple[str, ...]:
        """The component's weights, each once or per knot in θ."""
        return get_component(self.component).weight_names

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """θ's entry names."""
        return self.schedule.names(self.weight_names) + self.plant.tuned

    @property
    def n_weight_entries(self) -> int:
        return len(self.weight_names) * self.schedule.knots

    def plant_for(self, theta: np.ndarray) -> Plant:
        """The plant with θ's tuned plant parameters (one parameter set θ)."""
        if not self.plant.tuned:
            return self.plant
        tail = np.asarray(theta, dtype=float)[self.n_weight_entries :]
        return self.plant.with_values(dict(zip(self.plant.tuned, map(float, tail), strict=True)))

    def plant_bounds(self) -> list[tuple[float, float]]:
        return [TUNABLE[name] for name in self.plant.tuned]


class Stopped(Exception):
    """Raised inside a run when the caller asked to stop; the run's result is discarded."""


@dataclass(frozen=True, eq=False)
class Trace:
    """What a backend returns: states, inputs, where the state bounds were softened, failure."""

    states: np.ndarray
    inputs: np.ndarray
    softened: np.ndarray
    failure: str | None = None


@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """Simulated states xₜ (n×4) and applied inputs (n−1), the cost J and its parts.

    A run whose QP failed has ``failure`` set, ``cost`` = +inf and the states up
    to the failure (NaN after it), so a tuner can back off instead of crashing.
    """

    states: np.ndarray
    inputs: np.ndarray
    cost: float
    deviations: dict[str, float]
    softened: np.ndarray
    notes: tuple[str, ...] = ()
    failure: str | None = None
    series: Mapping[str, int] = field(default_factory=lambda: dict(DEFAULT_SERIES))

    @property
    def ok(self) -> bool:
        return self.failure is None

    def named(self, name: str) -> np.ndarray | None:
        """The states' column the component names ``name`` (d, theta, kappa, steer, …), or
        None where it has no such series."""
        column = self.series.get(name)
        return None if column is None else self.states[:, column]


def run_from_trace(drive: DriveLog, sim: Simulation, trace: Trace) -> ClosedLoopRun:
    """The run, its cost and notes from a backend's trace (also for batched runs)."""
    spec = sim.spec
    notes, diverged_at = resolve(spec.checks, "")(drive, sim, trace)
    failure = trace.failure or diverged_at
    if failure is not None or not np.all(np.isfinite(trace.states)):
        return ClosedLoopRun(
            states=trace.states,
            inputs=trace.inputs,
            cost=float("inf"),
            deviations=dict.fromkeys(DEVIATIONS, float("inf")),
            softened=trace.softened,
            notes=notes,
            failure=failure or "the simulated state became non-finite",
            series=spec.series,
        )
    return ClosedLoopRun(
        states=trace.states,
        inputs=trace.inputs,
        cost=tracking_cost(trace.states, drive, sim.channels),
        deviations=deviations(trace.states, drive, spec.series),
        softened=trace.softened,
        notes=notes,
        series=spec.series,
    )


_CONTENT_IDS: weakref.WeakKeyDictionary[DriveLog, str] = weakref.WeakKeyDictionary()
_CONTENT_LOCK = threading.Lock()


def content_id(drive: DriveLog) -> str:
    """A hash of what a closed-loop run reads from the drive (samples, references, cost scales).

    Two drives with equal arrays have the same id, so per-drive precomputation
    keyed by it survives a copy, a pickle round trip or a second load of the file.
    """
    with _CONTENT_LOCK:
        known = _CONTENT_IDS.get(drive)
    if known is not None:
        return known
    digest = hashlib.blake2b(digest_size=16)
    arrays = [drive.t, drive.s, drive.v, drive.d, drive.theta, drive.kappa, drive.reference_index]
    if drive.steer is not None:  # a drive without one keeps the id it always had
        arrays.append(drive.steer)
    for ref in drive.references:
        arrays += [ref.s, ref.theta, ref.kappa]
    for array in arrays:
        a = np.ascontiguousarray(array)
        digest.update(f"{a.dtype.str}{a.shape}".encode())
        digest.update(a.tobytes())
    if drive.cost_scale is not None:  # the paper's cost keeps the ids it always had
        digest.update(repr(tuple(drive.cost_scale)).encode())
    key = digest.hexdigest()
    with _CONTENT_LOCK:
        _CONTENT_IDS[drive] = key
    return key

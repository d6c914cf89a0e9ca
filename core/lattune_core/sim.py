"""What every planner backend shares: what is simulated, the closed loop's step, trace and run.

A closed-loop run starts from the first recorded state with κ̇ = 0. At every
recorded sample k the planner is solved from the simulated state xₖ with the
reference ahead of the recorded sₖ and speed vₖ, and its first input u₀ is
applied until the next sample: x⁺ = A x + B u + E z, the exact discretisation
over t_{k+1} − t_k with vₖ and the held reference heading z on the ``ideal``
plant, or the plant's own map (:mod:`.components.plants`). Longitudinal motion
(s, v) is replayed from the recording, so a run is a pure function of (drive,
:class:`Simulation`, parameters θ). This module sits below both backends (the CasADi
reference in :mod:`.planner`, the compiled one in :mod:`.fast`) and imports
neither.
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .components import DEFAULT_COMPONENT, Component, get_component, resolve
from .components.parameters import CONSTANT, Schedule
from .components.plants import IDEAL, TUNABLE, Plant
from .cost import deviations, tracking_cost
from .drive import DriveLog
from .errors import ConfigError
from .model import discretize
from .settings import PlannerSettings

if TYPE_CHECKING:
    from .limits import Penalty
    from .objective import KpiObjective

# A simulated vehicle farther than this beyond the planner's bound on |d| has left the road:
# its QPs are softened at every step and it runs off to 1e9 m, so the run ends there.
CORRIDOR_MARGIN_M = 5.0


def corridor(settings: PlannerSettings) -> float:
    """|d| (m) beyond which a simulated vehicle counts as diverged: the bound on d plus a margin."""
    return max(abs(settings.x_min[0]), abs(settings.x_max[0])) + CORRIDOR_MARGIN_M


def diverged(drive: DriveLog, settings: PlannerSettings, k: int, x: np.ndarray) -> str:
    """The failure of a run whose state x at sample k has left the corridor: time and cause."""
    return (
        f"sample {k} (t = {drive.t[k]:.2f} s): diverged: the simulated vehicle is "
        f"{float(x[0]):+.1f} m from the reference, beyond the corridor of "
        f"±{corridor(settings):g} m (the bound on d plus {CORRIDOR_MARGIN_M:g} m)"
    )


def first_divergence(drive: DriveLog, settings: PlannerSettings, states: np.ndarray) -> str | None:
    """The failure at the first state outside the corridor, if any (any backend's trace)."""
    with np.errstate(invalid="ignore"):
        out = np.flatnonzero(np.abs(states[:, 0]) > corridor(settings))
    return diverged(drive, settings, int(out[0]), states[out[0]]) if out.size else None


@dataclass(frozen=True)
class Simulation:
    """What a closed-loop run simulates besides the drive and θ: the component with its
    settings, the plant it drives and the parameterisation θ → p_k.

    θ is laid out as the schedule's weights (:mod:`.components.parameters`) followed
    by the plant's tuned parameters (``plant.tuned``, in that order). ``planner`` holds
    the component's own settings (:class:`PlannerSettings` for the paper planner,
    ``MpcSettings`` for Autoware's MPC); left at the paper's default for another
    component, it becomes that component's default settings. ``grading`` is the KPI
    objective that replaces J in every evaluation (:mod:`.objective`; None: J), ``penalty``
    what a tuning within KPI limits adds to it (:mod:`.limits`; None: nothing).
    """

    planner: Any = field(default_factory=PlannerSettings)
    plant: Plant = IDEAL
    schedule: Schedule = CONSTANT
    component: str = DEFAULT_COMPONENT
    grading: KpiObjective | None = None
    penalty: Penalty | None = None

    def __post_init__(self) -> None:
        spec = self.spec
        default = spec.settings()
        if not isinstance(self.planner, type(default)):
            if self.planner != PlannerSettings():
                raise ConfigError(
                    f"{spec.name} takes {type(default).__name__}, not {type(self.planner).__name__}"
                )
            object.__setattr__(self, "planner", default)
        if self.schedule.speeds and not spec.schedules:
            raise ConfigError(f"{spec.name}'s weights cannot be scheduled over speed")

    @property
    def spec(self) -> Component:
        """The component's registry entry."""
        return get_component(self.component)

    @classmethod
    def of(cls, settings: PlannerSettings | Simulation) -> Simulation:
        """A simulation from planner settings alone (ideal plant, constant weights)."""
        return settings if isinstance(settings, Simulation) else cls(planner=settings)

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

    @property
    def ok(self) -> bool:
        return self.failure is None


def initial_state(drive: DriveLog) -> np.ndarray:
    return np.array([drive.d[0], drive.theta[0], drive.kappa[0], 0.0])


def held_heading(drive: DriveLog, settings: PlannerSettings, k: int) -> float:
    """The reference heading z the step from sample k to k+1 holds (see PlannerSettings)."""
    s = float(drive.s[k])
    if settings.heading_hold == "midstep":
        s = 0.5 * (s + float(drive.s[k + 1]))
    return float(drive.reference_at(k).sample(np.array([s]))[0][0])


def advance(x: np.ndarray, u: float, v: float, dt: float, z: float) -> np.ndarray:
    """The step x⁺ = A x + B u + E z over dt at speed v (the compiled kernel's is the same)."""
    a, b, e = discretize(v, dt)
    return a @ x + b * u + e * z


def softening_note(drive: DriveLog, softened: np.ndarray) -> tuple[str, ...]:
    """Say how often and where the QP needed softened state bounds."""
    if softened.size == 0:
        return ()
    first, last = int(softened[0]), int(softened[-1])
    return (
        f"state bounds softened at {softened.size} of {drive.n_samples - 1} steps "
        f"(samples {first}…{last}, t = {drive.t[first]:.2f}…{drive.t[last]:.2f} s)",
    )


def horizon_note(drive: DriveLog, sim: Simulation) -> tuple[str, ...]:
    """Say once where the horizon first runs past the end of the reference."""
    reach = drive.s + drive.v * sim.planner.ts * sim.planner.horizon
    # one lookup per reference, not per sample: this runs with every closed-loop run
    ends = np.array([ref.s[-1] for ref in drive.references])[drive.reference_index]
    past = np.flatnonzero(reach > ends)
    if past.size == 0:
        return ()
    k = int(past[0])
    return (
        f"the planner's horizon runs past the end of the reference from sample {k} "
        f"(t = {drive.t[k]:.2f} s); the reference is extended straight there",
    )


def paper_checks(
    drive: DriveLog, sim: Simulation, trace: Trace
) -> tuple[tuple[str, ...], str | None]:
    """The paper planner's notes on a run (horizon, softening) and where it diverged."""
    notes = horizon_note(drive, sim) + softening_note(drive, trace.softened)
    return notes, first_divergence(drive, sim.planner, trace.states)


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
            deviations={"d": float("inf"), "theta": float("inf"), "kappa": float("inf")},
            softened=trace.softened,
            notes=notes,
            failure=failure or "the simulated state became non-finite",
        )
    return ClosedLoopRun(
        states=trace.states,
        inputs=trace.inputs,
        cost=tracking_cost(trace.states, drive, spec.channels),
        deviations=deviations(trace.states, drive, spec.channels),
        softened=trace.softened,
        notes=notes,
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

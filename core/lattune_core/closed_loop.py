"""The planner re-simulated in closed loop along a recorded drive.

Start from the first recorded state with κ̇ = 0. At every recorded sample k,
solve the MPC from the simulated state xₖ with the reference ahead of the
recorded sₖ and speed vₖ, apply the first input u₀ until the next sample (exact
discretisation over t_{k+1} − t_k with vₖ and z = θ_r(sₖ)), and repeat.
Longitudinal motion (s, v) is replayed from the recording, so a run is a pure
function of (drive, planner settings, weights).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .cost import deviations, tracking_cost
from .drive import DriveLog
from .errors import SolverError
from .model import discretize
from .planner import Planner
from .settings import PlannerSettings


class Stopped(Exception):
    """Raised inside a run when the caller asked to stop; the run's result is discarded."""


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


@dataclass(frozen=True, eq=False)
class Trace:
    """What a backend returns: states, inputs, where the state bounds were softened, failure."""

    states: np.ndarray
    inputs: np.ndarray
    softened: np.ndarray
    failure: str | None = None


def softening_note(drive: DriveLog, softened: np.ndarray) -> tuple[str, ...]:
    """Say how often and where the QP needed softened state bounds."""
    if softened.size == 0:
        return ()
    first, last = int(softened[0]), int(softened[-1])
    return (
        f"state bounds softened at {softened.size} of {drive.n_samples - 1} steps "
        f"(samples {first}…{last}, t = {drive.t[first]:.2f}…{drive.t[last]:.2f} s)",
    )


@lru_cache(maxsize=8)
def reference_planner(settings: PlannerSettings) -> Planner:
    """One CasADi planner per settings: building the solver costs more than a solve."""
    return Planner(settings)


def initial_state(drive: DriveLog) -> np.ndarray:
    return np.array([drive.d[0], drive.theta[0], drive.kappa[0], 0.0])


def held_heading(drive: DriveLog, settings: PlannerSettings, k: int) -> float:
    """The reference heading z the step from sample k to k+1 holds (see PlannerSettings)."""
    s = float(drive.s[k])
    if settings.heading_hold == "midstep":
        s = 0.5 * (s + float(drive.s[k + 1]))
    return float(drive.reference_at(k).sample(np.array([s]))[0][0])


def horizon_note(drive: DriveLog, settings: PlannerSettings) -> tuple[str, ...]:
    """Say once where the horizon first runs past the end of the reference."""
    reach = drive.s + drive.v * settings.ts * settings.horizon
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


def _run_reference(
    drive: DriveLog,
    settings: PlannerSettings,
    weights: np.ndarray,
    should_stop: Callable[[], bool] | None,
) -> Trace:
    planner = reference_planner(settings)
    n = drive.n_samples
    states = np.full((n, 4), np.nan)
    inputs = np.full(n - 1, np.nan)
    softened = np.zeros(n - 1, dtype=bool)
    x = initial_state(drive)
    states[0] = x
    dt = drive.dt
    for k in range(n - 1):
        if should_stop is not None and k % 64 == 0 and should_stop():
            raise Stopped
        ref = drive.reference_at(k)
        v, s = float(drive.v[k]), float(drive.s[k])
        try:
            plan = planner.solve(x, v, s, ref, weights)
        except SolverError as exc:
            failure = f"sample {k} (t = {drive.t[k]:.2f} s): {exc}"
            return Trace(states, inputs, np.flatnonzero(softened), failure)
        a, b, e = discretize(v, float(dt[k]))
        x = a @ x + b * plan.u[0] + e * held_heading(drive, settings, k)
        states[k + 1] = x
        inputs[k] = plan.u[0]
        softened[k] = plan.softened
    return Trace(states, inputs, np.flatnonzero(softened))


def _step_reference(
    drive: DriveLog, settings: PlannerSettings, k: int, states: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    planner = reference_planner(settings)
    ref = drive.reference_at(k)
    v, s = float(drive.v[k]), float(drive.s[k])
    a, b, e = discretize(v, float(drive.dt[k]))
    z = held_heading(drive, settings, k)
    out = np.empty_like(states)
    failed = np.zeros(len(states), dtype=bool)
    for i, (x, w) in enumerate(zip(states, weights, strict=True)):
        try:
            u = planner.solve(x, v, s, ref, w).u[0]
        except SolverError:
            failed[i], u = True, 0.0
        out[i] = a @ x + b * u + e * z
    return out, failed


@dataclass(frozen=True)
class Backend:
    """A planner implementation: a whole closed-loop run, and one step for many (x, p) pairs."""

    run: Callable[..., Trace]
    step: Callable[..., tuple[np.ndarray, np.ndarray]]


def _run_fast(
    drive: DriveLog,
    settings: PlannerSettings,
    weights: np.ndarray,
    should_stop: Callable[[], bool] | None,
) -> Trace:
    from . import fast  # numba loads on first use, so ``import lattune_core`` stays quick

    return fast.run(drive, settings, weights, should_stop)


def _step_fast(
    drive: DriveLog, settings: PlannerSettings, k: int, states: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    from . import fast

    return fast.step(drive, settings, k, states, weights)


BACKENDS: dict[str, Backend] = {
    "casadi": Backend(run=_run_reference, step=_step_reference),
    "fast": Backend(run=_run_fast, step=_step_fast),
}


def _backend(name: str) -> Backend:
    try:
        return BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown backend {name!r}; choose from {sorted(BACKENDS)}") from None


def closed_loop_step(
    drive: DriveLog,
    settings: PlannerSettings,
    k: int,
    states: np.ndarray,
    weights: np.ndarray,
    *,
    backend: str = "casadi",
) -> tuple[np.ndarray, np.ndarray]:
    """Advance m states (m×4) from sample k to k+1, each planned with its own weights (m×5).

    Returns the next states and a mask of the pairs whose QP failed (their input
    was taken as zero): the UKF's process model, batched over sigma points.
    """
    return _backend(backend).step(drive, settings, k, np.atleast_2d(states), np.atleast_2d(weights))


def closed_loop(
    drive: DriveLog,
    settings: PlannerSettings,
    weights: np.ndarray,
    *,
    backend: str = "casadi",
    should_stop: Callable[[], bool] | None = None,
) -> ClosedLoopRun:
    """Run the planner with ``weights`` along ``drive``; see the module docstring."""
    weights = np.asarray(weights, dtype=float)
    return run_from_trace(
        drive, settings, _backend(backend).run(drive, settings, weights, should_stop)
    )


def run_from_trace(drive: DriveLog, settings: PlannerSettings, trace: Trace) -> ClosedLoopRun:
    """The run, its cost and notes from a backend's trace (also for batched runs)."""
    notes = horizon_note(drive, settings) + softening_note(drive, trace.softened)
    if trace.failure is not None or not np.all(np.isfinite(trace.states)):
        return ClosedLoopRun(
            states=trace.states,
            inputs=trace.inputs,
            cost=float("inf"),
            deviations={"d": float("inf"), "theta": float("inf"), "kappa": float("inf")},
            softened=trace.softened,
            notes=notes,
            failure=trace.failure or "the simulated state became non-finite",
        )
    return ClosedLoopRun(
        states=trace.states,
        inputs=trace.inputs,
        cost=tracking_cost(trace.states, drive),
        deviations=deviations(trace.states, drive),
        softened=trace.softened,
        notes=notes,
    )

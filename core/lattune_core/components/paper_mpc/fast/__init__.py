"""The fast planner backend: the same closed loop as the CasADi reference, compiled with numba.

Each sample's QP is condensed in v-scaled form and solved by a warm-started dual
active-set method in compiled code (see :mod:`.kernels`); a whole run, and the
forward sensitivities S = dx/dp through it, are one compiled call. Where that
solver proves a QP infeasible (beyond the planner's envelope), the reference's
softened QP (same rows, same slack penalty) is solved in the compiled loop too,
and reported in ``Trace.softened`` as the reference reports it. Where either
solver cannot certify its answer, that one step is taken by the reference
planner instead (its softened QP straight away when infeasibility was proved).

Public: :func:`run` and :func:`step` (the backend), :func:`run_many` (many weight
sets in one pass), :func:`run_with_sensitivities` (the trace and dx/dp),
:func:`solve_qp` (one QP, with its active set and multipliers) and
:func:`solve_softened_qp` (one softened QP).
"""

from __future__ import annotations

import dataclasses
import os
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .... import plants
from ....backends import Backend
from ....drive import DriveLog
from ....errors import SolverError
from ....reference import ReferencePath
from ....sim import Simulation, Stopped, Trace, content_id
from ..checks import corridor, diverged
from ..loop import held_heading, initial_state
from ..model import discretize
from ..planner import horizon_reference, reference_planner
from ..settings import PlannerSettings
from . import kernels
from .fallback import step_derivative

__all__ = [
    "BACKEND",
    "FastPlan",
    "SoftPlan",
    "drive_data",
    "run",
    "run_many",
    "run_many_with_sensitivities",
    "run_with_sensitivities",
    "solve_qp",
    "solve_softened_qp",
    "step",
]


@lru_cache(maxsize=16)
def constants(settings: PlannerSettings) -> kernels.Consts:
    """Γ̄ (Γ at v = 1) as Toeplitz columns, M_c = Γ̄_cᵀΓ̄_c, and Γ̄'s cumulative row sums."""
    n = settings.horizon
    a, b, _ = discretize(1.0, settings.ts)
    gbar = np.empty((4, n))
    col = b.copy()
    for m in range(n):
        gbar[:, m] = col
        col = a @ col
    idx = np.arange(n)
    lag = idx[:, None] - idx[None, :]
    mats = np.empty((4, n, n))
    for c in range(4):
        toeplitz = np.where(lag >= 0, gbar[c][np.clip(lag, 0, None)], 0.0)
        mats[c] = toeplitz.T @ toeplitz
    return kernels.Consts(
        toeplitz=np.stack(
            [
                gbar,
                np.cumsum(np.maximum(gbar, 0.0), axis=1),
                np.cumsum(np.minimum(gbar, 0.0), axis=1),
            ]
        ),
        mats=mats,
        bounds=np.array(
            [
                *settings.x_min,
                *settings.x_max,
                settings.u_min,
                settings.u_max,
                settings.ts,
                corridor(settings),
                settings.soft_penalty,
            ],
            dtype=float,
        ),
    )


@dataclass(frozen=True, eq=False)
class DriveData:
    """What the compiled loop reads per sample, independent of the weights: v, Δt, the
    horizon's held headings Z (n×N) and references x_r,1…x_r,N (n×N×4), each step's
    held heading z (n−1), and x₀, all taken from the reference's own functions."""

    v: np.ndarray
    dt: np.ndarray
    zh: np.ndarray
    rh: np.ndarray
    zs: np.ndarray
    x0: np.ndarray


# Keyed by the drive's content id, so a copy or an unpickled drive finds its data: every
# entry lives while anyone holds it (an evaluator holds its drives'), the last few anyway.
_DRIVE_DATA: weakref.WeakValueDictionary[tuple[str, PlannerSettings], DriveData] = (
    weakref.WeakValueDictionary()
)
_RECENT: OrderedDict[tuple[str, PlannerSettings], DriveData] = OrderedDict()
_RECENT_SIZE = 8
_DRIVE_LOCK = threading.Lock()


def drive_data(drive: DriveLog, settings: PlannerSettings | Simulation) -> DriveData:
    """The weight-independent per-sample data, computed once per drive content and settings."""
    settings = Simulation.of(settings).planner
    key = (content_id(drive), settings)
    with _DRIVE_LOCK:
        cached = _DRIVE_DATA.get(key)
        if cached is not None:
            _RECENT[key] = cached
            _RECENT.move_to_end(key)
            return cached
    n, horizon = drive.n_samples, settings.horizon
    zh = np.empty((n, horizon))
    rh = np.empty((n, horizon, 4))
    for k in range(n):
        z, r = horizon_reference(
            drive.reference_at(k), float(drive.s[k]), float(drive.v[k]), settings
        )
        zh[k], rh[k] = z, r.reshape(horizon, 4)
    data = DriveData(
        v=np.asarray(drive.v, dtype=float),
        dt=np.asarray(drive.dt, dtype=float),
        zh=zh,
        rh=rh,
        zs=np.array([held_heading(drive, settings, k) for k in range(n - 1)]),
        x0=initial_state(drive),
    )
    with _DRIVE_LOCK:
        data = _DRIVE_DATA.setdefault(key, data)
        _RECENT[key] = data
        _RECENT.move_to_end(key)
        while len(_RECENT) > _RECENT_SIZE:
            _RECENT.popitem(last=False)
    return data


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _proved(status: int) -> str | None:
    """The reference need not try a QP again that the compiled solver proved infeasible
    (a state row no input in the box can meet, or the dual method's certificate)."""
    return "infeasible (compiled solver's certificate)" if status == kernels.INFEASIBLE else None


_NO_PLANT = kernels.PlantArrays(
    0,
    np.zeros((1, 4, 4)),
    np.zeros((1, 1, 4, 3)),
    np.full((1, 1), -1, dtype=np.int64),
    np.zeros((1, 4)),
    float("inf"),
    np.zeros((1, 0, 4, 4)),
    np.zeros((1, 0, 1, 4, 3)),
    np.zeros((1, 0, 4)),
)
_PLANT_DATA: weakref.WeakValueDictionary[tuple[str, PlannerSettings, plants.Plant], object] = (
    weakref.WeakValueDictionary()
)


@dataclass(frozen=True, eq=False)
class _PlantEntry:
    """A plant's per-step maps as the compiled loop takes them (cached like DriveData)."""

    data: plants.PlantData
    arrays: kernels.PlantArrays


def plant_data(
    drive: DriveLog, sim: Simulation, plant: plants.Plant, sens: bool = True
) -> _PlantEntry | None:
    """The plant's weight-independent per-step maps (None for the ideal plant), with their
    derivatives by the tuned plant parameters when ``sens`` asks for sensitivities."""
    if plant.ideal:
        return None
    if not sens and plant.tuned:
        plant = dataclasses.replace(plant, tuned=())
    key = (content_id(drive), sim.planner, plant)
    with _DRIVE_LOCK:
        cached = _PLANT_DATA.get(key)
    if cached is not None:
        return cached  # type: ignore[return-value]
    data = plant.prepare(drive, drive_data(drive, sim).zs)
    entry = _PlantEntry(
        data,
        kernels.PlantArrays(
            1, data.f, data.g, data.src, data.const, data.rate_limit, data.df, data.dg, data.dconst
        ),
    )
    with _DRIVE_LOCK:
        entry = _PLANT_DATA.setdefault(key, entry)  # type: ignore[assignment]
        _RECENT[("plant", *key)] = entry  # type: ignore[index]
        while len(_RECENT) > _RECENT_SIZE:
            _RECENT.popitem(last=False)
    return entry


class _Runs:
    """m closed-loop runs of one drive and one plant advancing together: compiled stretches
    between the steps that the reference planner has to take.

    With sensitivities, the tangents carried are those of the weight entries of θ in
    ``columns`` (None: all) and of every tuned plant parameter; the others' columns of
    dx/dθ come back 0, so a tuning that holds weights does not pay for their tangents.
    """

    def __init__(
        self,
        drive: DriveLog,
        sim: Simulation,
        theta: np.ndarray,
        sens: bool,
        plant: plants.Plant | None = None,
        columns: Sequence[int] | None = None,
    ) -> None:
        self.drive, self.sim, self.want_sens = drive, sim, sens
        self.settings = sim.planner
        self.data = drive_data(drive, sim)
        self.consts = constants(self.settings)
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        self.plant = plant_data(drive, sim, plant or sim.plant_for(theta[0]), sens)
        schedule, nw = sim.schedule, len(sim.weight_names)
        hats = schedule.hats(drive.v)
        self.weights = np.ascontiguousarray(schedule.per_sample(theta, hats, nw))
        self.factors = np.ascontiguousarray(
            schedule.factors(theta, self.weights, hats, nw)
            if sens
            else np.ones((len(theta), 1, nw, schedule.knots))
        )
        m, n, horizon = len(theta), drive.n_samples, self.settings.horizon
        entries = sim.n_weight_entries
        self.wcols = _weight_columns(entries, columns)
        tuned = len(sim.plant.tuned) if sens else 0
        # θ's entry of each carried column: the weights asked, then the tuned plant's
        self.carried = np.concatenate([self.wcols, entries + np.arange(tuned)])
        self.n_theta = entries + tuned
        p = len(self.carried)
        self.states = np.full((m, n, 4), np.nan)
        self.states[:, 0] = self.data.x0
        self.inputs = np.full((m, n - 1), np.nan)
        self.sens = np.full((m, n if sens else 1, 4, p), np.nan)
        self.sens[:, 0] = 0.0
        lagged = self.plant is not None
        lagged_sens = sens and lagged
        self.dus = np.full((m, n if lagged_sens else 1, p if lagged_sens else 1), np.nan)
        # the vehicle's κ_a, κ̇_a on a delay_lag plant (the planner's κ_p, κ̇_p are in states)
        self.actual = np.full((m, n if lagged else 1, 2), np.nan)
        self.actual[:, 0] = self.data.x0[2], 0.0
        self.sens_actual = np.full((m, n if lagged_sens else 1, 2, p), np.nan)
        self.sens_actual[:, 0] = 0.0
        self.softened = np.zeros((m, n - 1), dtype=bool)
        self.failure: list[str | None] = [None] * m
        self.kstart = np.zeros(m, dtype=np.int64)
        self.warm = np.zeros((m, horizon + kernels.N_SLACKS), dtype=np.int64)
        self.nwarm = np.zeros(m, dtype=np.int64)
        self.status = np.zeros(m, dtype=np.int64)

    def weights_at(self, i: int, k: int) -> np.ndarray:
        return self.weights[i, k if self.weights.shape[1] > 1 else 0]

    def advance(self, chunk: slice) -> None:
        """Run sets ``chunk`` in compiled code until each ends or needs the reference."""
        d = self.data
        kernels.closed_loops(
            self.kstart[chunk],
            self.states[chunk],
            self.inputs[chunk],
            self.sens[chunk],
            self.want_sens,
            d.v,
            d.dt,
            d.zh,
            d.rh,
            d.zs,
            self.weights[chunk],
            self.factors[chunk],
            self.wcols,
            self.consts,
            kernels.make_work(self.settings.horizon),
            kernels.make_work(self.settings.horizon + kernels.N_SLACKS),
            self.warm[chunk],
            self.nwarm[chunk],
            self.status[chunk],
            self.softened[chunk],
            _NO_PLANT if self.plant is None else self.plant.arrays,
            self.dus[chunk],
            self.actual[chunk],
            self.sens_actual[chunk],
        )

    def reference_step(self, i: int) -> None:
        """Take step kstart[i] of set i with the reference planner (soft bounds if needed)."""
        drive, k = self.drive, int(self.kstart[i])
        x, p = self.states[i, k], self.weights_at(i, k)
        ref = drive.reference_at(k)
        v, s, dt = float(drive.v[k]), float(drive.s[k]), float(self.data.dt[k])
        try:
            plan = reference_planner(self.settings).solve(
                x, v, s, ref, p, infeasible=_proved(int(self.status[i]))
            )
        except SolverError as exc:
            self.failure[i] = f"sample {k} (t = {drive.t[k]:.2f} s): {exc}"
            self.kstart[i] = drive.n_samples - 1
            return
        self.inputs[i, k] = plan.u[0]
        self.softened[i, k] = plan.softened
        z = float(self.data.zs[k])
        if self.plant is None:
            a, b, e = discretize(v, dt)
            self.states[i, k + 1] = a @ x + b * plan.u[0] + e * z
        else:
            data = self.plant.data
            before = self.actual[i, k, 0]
            self.states[i, k + 1], self.actual[i, k + 1] = plants.advance(
                data, k, dt, v, z, x, self.actual[i, k], self.states[i], self.inputs[i]
            )
        if self.want_sens:
            du_dx, du_dp = step_derivative(x, v, s, ref, p, self.settings, plan)
            sk = self.sens[i, k]
            fac = self.factors[i, k if self.factors.shape[1] > 1 else 0]
            dus = du_dx @ sk
            dus[: len(self.wcols)] += (du_dp[:, None] * fac).ravel()[self.wcols]
            if self.plant is None:
                self.sens[i, k + 1] = a @ sk + np.outer(b, dus)
            else:
                self.dus[i, k] = dus
                limited = plants.rate_limited(data, k, dt, before, self.actual[i, k + 1, 0])
                self.sens[i, k + 1], self.sens_actual[i, k + 1] = plants.advance_sensitivity(
                    data, k, dt, v, limited, self.sens[i], self.sens_actual[i], self.dus[i],
                    (self.states[i], self.actual[i], self.inputs[i]),
                )  # fmt: skip
        self.kstart[i] = k + 1
        if abs(self.states[i, k + 1, 0]) > self.consts.bounds[11]:
            self.failure[i] = diverged(drive, self.settings, k + 1, self.states[i, k + 1])
            self.kstart[i] = drive.n_samples - 1

    def finish(
        self, should_stop: Callable[[], bool] | None, threads: int = 1
    ) -> list[tuple[Trace, np.ndarray]]:
        """Advance all sets to the end (compiled stretches split over ``threads``, the
        reference's steps in this thread) and return each set's trace and dx/dθ."""
        m, last = len(self.weights), self.drive.n_samples - 1
        size = -(-m // threads)
        chunks = [slice(lo, lo + size) for lo in range(0, m, size)]
        pool = ThreadPoolExecutor(len(chunks)) if len(chunks) > 1 else None
        try:
            while True:
                if should_stop is not None and should_stop():
                    raise Stopped
                if pool is None:
                    self.advance(chunks[0])
                else:
                    list(pool.map(self.advance, chunks))
                for i in np.flatnonzero(self.status == kernels.DIVERGED):
                    if self.failure[i] is None:
                        k = int(self.kstart[i])
                        self.failure[i] = diverged(self.drive, self.settings, k, self.states[i, k])
                        self.kstart[i] = last
                pending = np.flatnonzero(self.kstart < last)
                if pending.size == 0:
                    break
                for i in pending:
                    self.reference_step(int(i))
        finally:
            if pool is not None:
                pool.shutdown()
        return [
            (
                Trace(
                    self._vehicle(self.states[i], self.actual[i]),
                    self.inputs[i],
                    np.flatnonzero(self.softened[i]),
                    self.failure[i],
                ),
                self._theta_columns(self._vehicle(self.sens[i], self.sens_actual[i])),
            )
            for i in range(m)
        ]

    def _theta_columns(self, sens: np.ndarray) -> np.ndarray:
        """dx/dθ with a column for every entry of θ: the carried ones, 0 for the others."""
        if not self.want_sens or len(self.carried) == self.n_theta:
            return sens
        full = np.zeros((*sens.shape[:2], self.n_theta))
        full[:, :, self.carried] = sens
        return full

    def _vehicle(self, planner: np.ndarray, actual: np.ndarray) -> np.ndarray:
        """What the vehicle did: the planner's d and θ with, on a delay_lag plant, the
        vehicle's own κ_a and κ̇_a in place of the plan's (states or sensitivities)."""
        if self.plant is None or planner.shape[0] != actual.shape[0]:
            return planner
        out = planner.copy()
        out[:, 2:4] = actual
        return out


def _weight_columns(entries: int, columns: Sequence[int] | None) -> np.ndarray:
    """The weight entries of θ (of ``entries``) among ``columns`` (None: all), in order."""
    if columns is None:
        return np.arange(entries, dtype=np.int64)
    return np.array(sorted({int(c) for c in columns if c < entries}), dtype=np.int64)


def _by_plant(
    drive: DriveLog,
    sim: Simulation,
    theta: np.ndarray,
    sens: bool,
    should_stop: Callable[[], bool] | None,
    threads: int,
    columns: Sequence[int] | None = None,
) -> list[tuple[Trace, np.ndarray]]:
    """Runs of many parameter sets, grouped by the plant each one's θ names (a tuned
    T_d or τ makes each set's plant maps its own)."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    if not sim.plant.tuned:
        return _Runs(drive, sim, theta, sens, None, columns).finish(should_stop, threads)
    out: list[tuple[Trace, np.ndarray] | None] = [None] * len(theta)
    groups: dict[plants.Plant, list[int]] = {}
    for i, row in enumerate(theta):
        groups.setdefault(sim.plant_for(row), []).append(i)
    for plant, rows in groups.items():
        done = _Runs(drive, sim, theta[rows], sens, plant, columns).finish(should_stop, threads)
        for i, pair in zip(rows, done, strict=True):
            out[i] = pair
    return out  # type: ignore[return-value]


def run(
    drive: DriveLog,
    sim: Simulation | PlannerSettings,
    theta: np.ndarray,
    should_stop: Callable[[], bool] | None = None,
) -> Trace:
    """One closed-loop run (the backend's ``run``)."""
    return _by_plant(drive, Simulation.of(sim), theta, False, should_stop, 1)[0][0]


def run_with_sensitivities(
    drive: DriveLog,
    sim: Simulation | PlannerSettings,
    theta: np.ndarray,
    should_stop: Callable[[], bool] | None = None,
) -> tuple[Trace, np.ndarray]:
    """The run and its forward sensitivities dxₜ/dθ (n×4×P), exact on each QP's active set.

    The states are bit-for-bit those of :func:`run`. After a failure the
    sensitivities are NaN like the states.
    """
    return _by_plant(drive, Simulation.of(sim), theta, True, should_stop, 1)[0]


def run_many(
    drive: DriveLog,
    sim: Simulation | PlannerSettings,
    theta: np.ndarray,
    should_stop: Callable[[], bool] | None = None,
    *,
    threads: int | None = None,
) -> list[Trace]:
    """Runs for many parameter sets (m×P) in one pass, split over ``threads`` (default: all CPUs).

    The compiled code releases the GIL; each trace equals that of :func:`run`.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    threads = max(1, min(len(theta), threads or _usable_cpus()))
    runs = _by_plant(drive, Simulation.of(sim), theta, False, should_stop, threads)
    return [trace for trace, _ in runs]


def run_many_with_sensitivities(
    drive: DriveLog,
    sim: Simulation | PlannerSettings,
    theta: np.ndarray,
    should_stop: Callable[[], bool] | None = None,
    *,
    threads: int = 1,
    columns: Sequence[int] | None = None,
) -> list[tuple[Trace, np.ndarray]]:
    """:func:`run_with_sensitivities` for many parameter sets (m×P) in one pass; with
    ``columns`` (the entries of θ a tuning frees) only those weights' tangents are carried,
    and the other weights' columns are 0 (the backend's ``sensitivity_columns``)."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    threads = max(1, min(len(theta), threads))
    sim = Simulation.of(sim)
    if len(_weight_columns(sim.n_weight_entries, columns)) + len(sim.plant.tuned) == 0:
        # nothing asked has a tangent: plain runs, and dx/dθ all 0
        runs = _by_plant(drive, sim, theta, False, should_stop, threads)
        zero = np.zeros((drive.n_samples, 4, sim.n_weight_entries))
        return [(trace, zero.copy()) for trace, _ in runs]
    return _by_plant(drive, sim, theta, True, should_stop, threads, columns)


_STEP_WARM: weakref.WeakKeyDictionary[
    DriveLog, dict[tuple[PlannerSettings, int], tuple[np.ndarray, np.ndarray]]
] = weakref.WeakKeyDictionary()


def step(
    drive: DriveLog,
    sim: Simulation | PlannerSettings,
    k: int,
    states: np.ndarray,
    theta: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance m states from sample k with their own parameters θ in one compiled call.

    This is the compiled closed loop on the two-sample window k, k+1 (ideal plant
    only: a delayed plant's step depends on earlier commands, not on x alone).
    Working sets are kept between calls for the same drive and number of pairs (the
    UKF's sigma points, sample after sample) as warm starts; the solution does not
    depend on them. Pairs whose QP needs the reference planner take it; pairs where
    that fails too are marked failed, with input zero.
    """
    sim = Simulation.of(sim)
    if not sim.plant.ideal:
        raise ValueError("a single closed-loop step needs the ideal plant")
    settings = sim.planner
    states = np.atleast_2d(np.asarray(states, dtype=float))
    nw = len(sim.weight_names)
    hats = sim.schedule.hats(drive.v[k : k + 1])
    weights = np.ascontiguousarray(sim.schedule.per_sample(theta, hats, nw)[:, 0])
    m, horizon = len(states), settings.horizon
    d = drive_data(drive, settings)
    warm_by_size = _STEP_WARM.setdefault(drive, {})
    if (settings, m) not in warm_by_size:
        warm_by_size[settings, m] = (
            np.zeros((m, horizon + kernels.N_SLACKS), dtype=np.int64),
            np.zeros(m, dtype=np.int64),
        )
    warm, nwarm = warm_by_size[settings, m]
    window = np.empty((m, 2, 4))
    window[:, 0] = states
    kstart = np.zeros(m, dtype=np.int64)
    status = np.empty(m, dtype=np.int64)
    kernels.closed_loops(
        kstart,
        window,
        np.empty((m, 1)),
        np.empty((m, 1, 4, 5)),
        False,
        d.v[k : k + 2],
        d.dt[k : k + 1],
        d.zh[k : k + 1],
        d.rh[k : k + 1],
        d.zs[k : k + 1],
        weights[:, None, :],
        np.ones((m, 1, 5, 1)),
        np.arange(5, dtype=np.int64),
        constants(settings),
        kernels.make_work(horizon),
        kernels.make_work(horizon + kernels.N_SLACKS),
        warm,
        nwarm,
        status,
        np.zeros((m, 1), dtype=bool),
        _NO_PLANT,
        np.empty((m, 1, 1)),
        np.empty((m, 1, 2)),
        np.empty((m, 1, 2, 1)),
    )
    out = window[:, 1]
    failed = np.zeros(m, dtype=bool)
    pending = np.flatnonzero(kstart == 0)
    if pending.size:
        planner = reference_planner(settings)
        ref = drive.reference_at(k)
        v, s = float(drive.v[k]), float(drive.s[k])
        for i in pending:
            try:
                u = planner.solve(
                    states[i], v, s, ref, weights[i], infeasible=_proved(int(status[i]))
                ).u[0]
            except SolverError:
                failed[i], u = True, 0.0
            a, b, e = discretize(v, float(d.dt[k]))
            out[i] = a @ states[i] + b * u + e * float(d.zs[k])
    return out, failed


@dataclass(frozen=True)
class FastPlan:
    """One QP's solution: U, predicted states X (N×4), the active constraints and multipliers.

    ``active`` names constraints as ("u", n, side) or (state index c, n, side),
    side −1 lower and +1 upper; ``multipliers`` λ ≥ 0 satisfy H U + g = Σ λᵢ cᵢ
    with cᵢ = −side · (row of the constraint in U), i.e. the outward normal negated.
    ``status`` is "optimal", "infeasible" or "numerical".
    """

    u: np.ndarray
    x: np.ndarray
    active: tuple[tuple[str | int, int, int], ...]
    multipliers: np.ndarray
    status: str


_STATUS = {
    kernels.OPTIMAL: "optimal",
    kernels.INFEASIBLE: "infeasible",
    kernels.NUMERICAL: "numerical",
}


def solve_qp(
    x0: np.ndarray,
    v: float,
    s: float,
    reference: ReferencePath,
    weights: np.ndarray,
    settings: PlannerSettings,
) -> FastPlan:
    """Solve the planner's QP from x₀ at arc length s with the compiled solver (cold start)."""
    horizon = settings.horizon
    z, r = horizon_reference(reference, s, v, settings)
    w = kernels.make_work(horizon)
    warm = np.zeros(horizon, dtype=np.int64)
    status, m = kernels.plan(
        np.asarray(x0, dtype=float),
        float(v),
        np.ascontiguousarray(z),
        r.reshape(horizon, 4),
        np.asarray(weights, dtype=float),
        constants(settings),
        w,
        warm,
        0,
    )
    if status != kernels.OPTIMAL:
        nan = np.full(horizon, np.nan)
        return FastPlan(nan, np.full((horizon, 4), np.nan), (), np.empty(0), _STATUS[int(status)])
    act, dsc, cnu = w.iv[kernels.ACT], w.fv[kernels.DSC], w.fv[kernels.CNU]
    uact = w.fv[kernels.UACT]
    active, mult = [], []
    for i in range(m):
        ci, gid = int(act[i]), int(warm[i])
        if ci < 2 * horizon:
            active.append(("u", ci % horizon, -1 if ci < horizon else 1))
            mult.append(uact[i] / dsc[ci % horizon])
        else:
            row = gid - (2 if gid < 6 * horizon else 6) * horizon
            active.append((row % 4, row // 4, -1 if gid < 6 * horizon else 1))
            mult.append(uact[i] / cnu[ci - 2 * horizon])
    u, xp = w.fv[kernels.U, :horizon].copy(), w.sx[kernels.XP].copy()
    return FastPlan(u, xp, tuple(active), np.array(mult), "optimal")


@dataclass(frozen=True)
class SoftPlan:
    """One softened QP's solution: U, the slacks ε (per state component), ∂u₀/∂x₀, ∂u₀/∂p."""

    u: np.ndarray
    eps: np.ndarray
    du_dx0: np.ndarray
    du_dp: np.ndarray
    status: str


def solve_softened_qp(
    x0: np.ndarray,
    v: float,
    s: float,
    reference: ReferencePath,
    weights: np.ndarray,
    settings: PlannerSettings,
) -> SoftPlan:
    """The softened QP of ``Planner.solve_softened`` from x₀ with the compiled solver (cold
    start), with u₀'s derivative."""
    horizon = settings.horizon
    z, r = horizon_reference(reference, s, v, settings)
    ws, c = kernels.make_work(horizon + kernels.N_SLACKS), constants(settings)
    weights = np.asarray(weights, dtype=float)
    status, m = kernels.plan_soft(
        np.asarray(x0, dtype=float),
        float(v),
        np.ascontiguousarray(z),
        r.reshape(horizon, 4),
        weights,
        c,
        ws,
        np.zeros(horizon + kernels.N_SLACKS, dtype=np.int64),
        0,
    )
    y = ws.fv[kernels.U, : horizon + kernels.N_SLACKS].copy()
    if status != kernels.OPTIMAL:
        nan = np.full(9, np.nan)
        return SoftPlan(y * np.nan, nan[:4], nan[:4], nan[4:], _STATUS[int(status)])
    kernels.derivative_soft(m, horizon, float(v), r.reshape(horizon, 4), weights, c, ws)
    du = ws.fv[kernels.DERIV, :9].copy()
    return SoftPlan(y[:horizon], y[horizon:], du[:4], du[4:], "optimal")


def _run_many_in_this_thread(
    drive: DriveLog,
    settings: PlannerSettings,
    weights: np.ndarray,
    should_stop: Callable[[], bool] | None,
) -> list[Trace]:
    """The backend's ``run_many``: the evaluator, not the backend, spreads work over threads."""
    return run_many(drive, settings, weights, should_stop, threads=1)


BACKEND = Backend(
    name="fast",
    run=run,
    run_many=_run_many_in_this_thread,
    sensitivities=run_many_with_sensitivities,
    sensitivity_columns=True,
    step=step,
    prepare=lambda drive, sim: (drive_data(drive, sim), plant_data(drive, sim, sim.plant)),
    threadsafe=True,
)

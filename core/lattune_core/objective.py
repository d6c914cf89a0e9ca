"""What the tuners minimise: the paper's imitation cost J (``imitate``, the default) or a
grade of the KPIs (``kpi``), Apollo-style.

The KPI objective of weights ωₖ (``[objective]`` in a config) is

    J_kpi(θ) = Σ_i Σ_k ωₖ (sₖ,ᵢ(θ) / gₖ,ᵢ(θ₀))²

over the drives i, sₖ,ᵢ the smooth surrogate of KPI k on drive i
(:mod:`.explain.surrogates`) and gₖ,ᵢ(θ₀) that KPI at the start weights: each KPI counts
relative to where the tuning starts, so KPIs of different units add up, the start scores
Σₖ ωₖ per drive and halving a KPI takes three quarters off its term. (gₖ,ᵢ(θ₀) is the
surrogate's own start value, so that the start scores exactly that; the surrogate of a max
or p95 is within a fraction of :data:`TEMPERATURE` of the KPI.) Its residuals
√ωₖ sₖ,ᵢ/gₖ,ᵢ(θ₀) stand in for the imitation residuals where a drive's run is reduced
(:meth:`.evaluate.DriveResult.of`), so every tuner minimises it with exact gradients;
limits (:mod:`.limits`) add to it as to J.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import ConfigError
from .explain.kpis import DEFAULT_OPTIONS, NAMES, KpiOptions
from .explain.surrogates import smooth_kpis_of_run
from .sim import ClosedLoopRun, content_id

if TYPE_CHECKING:
    from .drive import DriveLog
    from .problem import TuningProblem

MODES = ("imitate", "kpi")
# after Apollo's control profiling grade (lateral error 3, heading error 2, harsh and peak
# events 4 and 4): tracking, heading, and the comfort a passenger feels
DEFAULT_WEIGHTS: dict[str, float] = {
    "lateral_error_rms": 3.0,
    "heading_error_rms": 2.0,
    "lateral_acceleration_max": 4.0,
    "lateral_jerk_max": 4.0,
}
TEMPERATURE = 0.01  # τ of a smooth max or p95, as a share of its start value
UNGRADED = ("steering_reversals_per_km",)  # counts of events: no gradient


@dataclass(frozen=True)
class ObjectiveSpec:
    """``[objective]``: the mode and, for ``kpi``, the weight of each graded KPI."""

    mode: str = "imitate"
    weights: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"objective {self.mode!r}: choose {' or '.join(MODES)}")
        for name, weight in self.weights:
            if name not in NAMES:
                raise ConfigError(f"objective: no KPI {name!r}; KPIs: {', '.join(NAMES)}")
            if name in UNGRADED:
                raise ConfigError(f"objective: {name} counts events and has no gradient")
            if not (math.isfinite(weight) and weight >= 0):
                raise ConfigError(f"objective.{name} must be 0 or more, got {weight}")

    @property
    def graded(self) -> tuple[tuple[str, float], ...]:
        """The KPIs graded and their weights (the defaults where none are given)."""
        pairs = self.weights or tuple(DEFAULT_WEIGHTS.items())
        return tuple((name, w) for name, w in pairs if w > 0)

    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, **dict(self.weights)}


def objective_from(table: Any) -> ObjectiveSpec:
    """A config's ``[objective]``: ``mode`` and KPI = weight."""
    if not isinstance(table, Mapping):
        raise ConfigError("[objective] must be a table: mode and KPI = weight")
    mode = table.get("mode", "imitate")
    if not isinstance(mode, str):
        raise ConfigError(f"objective.mode must be a string, got {mode!r}")
    weights = []
    for name, value in table.items():
        if name == "mode":
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"objective.{name} must be a number, got {value!r}")
        weights.append((name, float(value)))
    return ObjectiveSpec(mode, tuple(weights))


@dataclass(frozen=True)
class Grade:
    """One KPI on one drive (by :func:`.sim.content_id`): its weight, its surrogate's
    temperature τ and start value."""

    name: str
    drive: str
    weight: float
    tau: float
    start: float


@dataclass(frozen=True)
class KpiObjective:
    """The KPI objective's terms, as every evaluation replaces J by it."""

    grades: tuple[Grade, ...]
    component: str
    options: KpiOptions = DEFAULT_OPTIONS
    settings: Any = None  # the component's (its steering's unit; None: its defaults)

    def residuals(
        self, drive: DriveLog, states: np.ndarray, sensitivities: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """√ωₖ sₖ/gₖ(θ₀) of the drive's grades and their Jacobian ∂/∂θ (with the
        sensitivities); a failed run's are +inf."""
        key = content_id(drive)
        grades = [g for g in self.grades if g.drive == key]
        width = None if sensitivities is None else sensitivities.shape[-1]
        jac = None if width is None else np.zeros((len(grades), width))
        if not np.all(np.isfinite(states)):
            return np.full(len(grades), np.inf), jac
        wanted = [(g.name, g.tau) for g in grades]
        kpis = smooth_kpis_of_run(
            wanted, drive, states, sensitivities, self.component, self.options, self.settings
        )
        out = np.zeros(len(grades))
        for row, (grade, (kpi, ds)) in enumerate(zip(grades, kpis, strict=True)):
            scale = math.sqrt(grade.weight) / grade.start
            out[row] = scale * kpi.value
            if jac is not None and ds is not None:
                jac[row] = scale * ds
        return out, jac


def kpi_objective(problem: TuningProblem, start: Sequence[ClosedLoopRun]) -> KpiObjective:
    """The KPI objective of ``problem`` normalised by its start runs ``start``."""
    spec, settings = problem.objective, problem.settings
    grades = []
    for drive, run in zip(problem.drives, start, strict=True):
        wanted = [(name, 1.0) for name, _ in spec.graded]
        exact = smooth_kpis_of_run(
            wanted, drive, run.states, None, problem.component, settings=settings
        )
        for (name, weight), (kpi, _) in zip(spec.graded, exact, strict=True):
            if not kpi.exact > 0:
                raise ConfigError(
                    f"objective: {name} is {kpi.exact:g} at the start on "
                    f"{drive.source}: it cannot be graded relative to it"
                )
            tau = TEMPERATURE * kpi.exact
            ((smooth, _),) = smooth_kpis_of_run(
                [(name, tau)], drive, run.states, None, problem.component, settings=settings
            )
            grades.append(Grade(name, content_id(drive), weight, tau, smooth.value))
    return KpiObjective(tuple(grades), problem.component, settings=settings)


def objective_value(problem: TuningProblem, runs: Sequence[ClosedLoopRun]) -> float:
    """What ``problem`` minimises at ``runs`` (its drives' runs at one θ): J, or J_kpi."""
    grading = problem.grading
    if grading is None:
        return float(sum(run.cost for run in runs))
    total = 0.0
    for drive, run in zip(problem.drives, runs, strict=True):
        r, _ = grading.residuals(drive, run.states, None)
        total += float(r @ r)
    return total


def graded(problem: TuningProblem) -> TuningProblem:
    """``problem`` with its KPI objective normalised at its start (unchanged for
    ``imitate``, or when it has one already)."""
    if problem.objective.mode == "imitate" or problem.grading is not None:
        return problem
    start = problem.evaluate(problem.bounds.p0)
    if not all(run.ok for run in start):
        return problem  # the tuning says the start fails, in its own words
    return dataclasses.replace(problem, grading=kpi_objective(problem, start))


def objective_section(
    problem: TuningProblem, start: Sequence[ClosedLoopRun], tuned: Sequence[ClosedLoopRun]
) -> dict[str, Any]:
    """The result's ``objective``: the mode, the KPIs graded with their weights, and J_kpi
    at the start and tuned weights."""
    return {
        "mode": problem.objective.mode,
        "weights": dict(problem.objective.graded),
        "initial": objective_value(problem, start),
        "final": objective_value(problem, tuned),
    }

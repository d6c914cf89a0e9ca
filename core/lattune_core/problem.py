"""What to tune: drives, the simulation (planner settings, plant, schedule), the bounds of
the parameters θ, and which of them are free.

The MPC's solution is unchanged when all five weights are scaled by one factor,
so a drive fixes the weights only up to scale; ``held`` names parameters kept at
their start values to pin that scale down (default w_u, at every knot of a
schedule; empty: the paper's all-five parametrisation, whose optimum is a whole
ray of equal cost). A weight's name holds it at every knot, ``w_u@15`` one knot.

The component (``component``) brings its settings, parameters, bounds, held default
and default backend (:mod:`.components`); each left None is the component's. A free
entry searched linearly (not in log space) that starts on a bound, as a weight whose
default is 0, starts :data:`INSIDE` of its range inside it: the tanh substitution cannot
leave a bound.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .bounds import TanhBounds, WeightBounds
from .components import DEFAULT_COMPONENT, Component, get_component
from .cost import DEVIATIONS
from .drive import DriveLog
from .errors import ConfigError
from .evaluate.evaluator import RUNS, Evaluator, SerialEvaluator
from .objective import ObjectiveSpec
from .parameters import CONSTANT, Schedule
from .plants import IDEAL, Plant
from .sim import ClosedLoopRun, Simulation

if TYPE_CHECKING:
    from .limits import Limit, Penalty
    from .objective import KpiObjective

INSIDE = 1e-3  # how far inside its range a free linear entry on a bound starts


def component_bounds(spec: Component) -> WeightBounds:
    """The component's start values and bounds of its weights (each once)."""
    return WeightBounds(spec.p0, spec.p_min, spec.p_max, spec.weight_names, spec.weight_log)


def expand_bounds(bounds: WeightBounds, sim: Simulation) -> WeightBounds:
    """Bounds over θ from the five weights' (each weight's at every knot) and the plant's
    tuned parameters (start: the plant's value; bounds: :data:`.plants.TUNABLE`)."""
    if bounds.names == sim.parameter_names:
        return bounds
    if bounds.names != sim.weight_names:
        raise ConfigError(
            f"bounds name {list(bounds.names)}, but the parameters are {list(sim.parameter_names)}"
        )
    k = sim.schedule.knots
    tuned = sim.plant.tuned
    plant_lo = [lo for lo, _ in sim.plant_bounds()]
    plant_hi = [hi for _, hi in sim.plant_bounds()]
    return WeightBounds(
        p0=np.concatenate([np.repeat(bounds.p0, k), [getattr(sim.plant, n) for n in tuned]]),
        p_min=np.concatenate([np.repeat(bounds.p_min, k), plant_lo]),
        p_max=np.concatenate([np.repeat(bounds.p_max, k), plant_hi]),
        names=sim.parameter_names,
        log=tuple(np.repeat(bounds.log, k).tolist()) + (False,) * len(tuned),
    )


_UNIT_EDGE = 1e-9  # u this close to 0 or 1 would put a weight on its bound


@dataclass(frozen=True)
class FreeWeights:
    """Full parameters θ from free coordinates q: p̃ of the free entries set in p̃(θ₀),
    back through the tanh substitution; the held entries keep their start values."""

    transform: TanhBounds
    p0: np.ndarray
    free: np.ndarray

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Parameters (m×P) for free coordinates q (m×k)."""
        p_tilde = np.tile(self.transform.to_free(self.p0), (len(q), 1))
        p_tilde[:, self.free] = q
        p = np.array([self.transform.to_weights(row) for row in p_tilde])
        p[:, ~self.free] = self.p0[~self.free]
        return p


@dataclass(frozen=True, eq=False)
class TuningProblem:
    drives: tuple[DriveLog, ...]
    settings: Any = None
    bounds: WeightBounds | None = None
    backend: str | None = None
    held: tuple[str, ...] | None = None
    plant: Plant = IDEAL
    schedule: Schedule = CONSTANT
    component: str = DEFAULT_COMPONENT
    limits: tuple[Limit, ...] = ()  # upper limits on KPIs every drive's run must respect
    objective: ObjectiveSpec = field(default_factory=ObjectiveSpec)  # imitate, or grade KPIs
    grading: KpiObjective | None = None  # the KPI objective normalised at the start
    penalty: Penalty | None = None  # a round of the tuning within the limits (:mod:`.limits`)

    def __post_init__(self) -> None:
        object.__setattr__(self, "limits", tuple(self.limits))
        if isinstance(self.drives, DriveLog):
            object.__setattr__(self, "drives", (self.drives,))
        object.__setattr__(self, "drives", tuple(self.drives))
        if not self.drives:
            raise ConfigError("a tuning problem needs at least one drive")
        spec = get_component(self.component)
        object.__setattr__(self, "settings", self.simulation.planner)  # None: its defaults
        if self.bounds is None:
            object.__setattr__(self, "bounds", component_bounds(spec))
        if self.held is None:
            object.__setattr__(self, "held", spec.held_default)
        object.__setattr__(self, "held", tuple(self.held))
        object.__setattr__(self, "backend", self.backend or spec.default_backend)
        if self.backend not in spec.backends:
            raise ConfigError(
                f"unknown backend {self.backend!r} for {spec.name}; choose from "
                f"{', '.join(sorted(spec.backends))}"
            )
        object.__setattr__(self, "bounds", expand_bounds(self.bounds, self.simulation))
        names = self.names
        weights = spec.weight_names
        unknown = [name for name in self.held if name not in names and name not in weights]
        if unknown:
            raise ConfigError(f"cannot hold unknown parameter(s) {unknown}; names are {names}")
        if not self.free_mask.any():
            raise ConfigError("every parameter is held: nothing left to tune")
        object.__setattr__(self, "bounds", self._started_inside(self.bounds))

    def _started_inside(self, bounds: WeightBounds) -> WeightBounds:
        """The bounds with each free linear entry that starts on a bound moved inside."""
        p0, free, log = bounds.p0.copy(), self.free_mask, np.array(bounds.log)
        span = bounds.p_max - bounds.p_min
        low = free & ~log & (p0 <= bounds.p_min)
        high = free & ~log & (p0 >= bounds.p_max)
        if not (low.any() or high.any()):
            return bounds
        p0[low] = bounds.p_min[low] + INSIDE * span[low]
        p0[high] = bounds.p_max[high] - INSIDE * span[high]
        return WeightBounds(p0, bounds.p_min, bounds.p_max, bounds.names, bounds.log)

    @property
    def simulation(self) -> Simulation:
        return Simulation(
            self.settings, self.plant, self.schedule, self.component, self.grading, self.penalty
        )

    @property
    def names(self) -> tuple[str, ...]:
        """θ's entry names (the weights, per knot when scheduled, then tuned plant parameters)."""
        return self.bounds.names

    @property
    def log_mask(self) -> np.ndarray:
        return np.array(self.bounds.log)

    @property
    def transform(self) -> TanhBounds:
        return TanhBounds(self.bounds.p_min, self.bounds.p_max)

    @property
    def free_mask(self) -> np.ndarray:
        """Entries not held: a weight's name holds it at every knot of a schedule."""
        held = set(self.held)
        return np.array([n not in held and n.split("@")[0] not in held for n in self.names])

    @property
    def n_samples(self) -> int:
        return sum(drive.n_samples for drive in self.drives)

    @property
    def free_weights(self) -> FreeWeights:
        """q ↦ p without the drives: small enough to ship to a worker."""
        return FreeWeights(self.transform, self.bounds.p0, self.free_mask)

    def weights_from_free(self, q: np.ndarray) -> np.ndarray:
        """Full parameters θ from the free coordinates q (p̃ of the free entries)."""
        return self.free_weights(np.atleast_2d(q))[0]

    def free_from_weights(self, p: np.ndarray) -> np.ndarray:
        return self.transform.to_free(p)[self.free_mask]

    def free_from_unit(self, u: np.ndarray) -> np.ndarray:
        """Free coordinates q from u ∈ (0, 1)ᵏ spread log-uniformly inside the bounds.

        This is where global search and spread starts live: log w = log w_min +
        u·(log w_max − log w_min) for each free weight (linear in u for a plant's
        dead time or lag); u is kept off 0 and 1.
        """
        lo, hi = self._unit_scale()
        free = self.free_mask
        u = np.clip(np.asarray(u, dtype=float), _UNIT_EDGE, 1.0 - _UNIT_EDGE)
        p = self._scaled(self.bounds.p0)
        p[free] = lo[free] + u * (hi[free] - lo[free])
        return self.free_from_weights(self._unscaled(p))

    def unit_from_free(self, q: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`free_from_unit`."""
        lo, hi = self._unit_scale()
        free = self.free_mask
        p = self._scaled(self.weights_from_free(q))
        return np.clip((p[free] - lo[free]) / (hi[free] - lo[free]), 0.0, 1.0)

    def _scaled(self, p: np.ndarray) -> np.ndarray:
        """θ in the coordinates the unit cube spreads evenly: log for weights."""
        return np.where(self.log_mask, np.log(np.where(self.log_mask, p, 1.0)), p)

    def _unscaled(self, y: np.ndarray) -> np.ndarray:
        return np.where(self.log_mask, np.exp(np.where(self.log_mask, y, 0.0)), y)

    def _unit_scale(self) -> tuple[np.ndarray, np.ndarray]:
        return self._scaled(self.bounds.p_min), self._scaled(self.bounds.p_max)

    def evaluate(
        self,
        weights: np.ndarray,
        should_stop: Callable[[], bool] | None = None,
        evaluator: Evaluator | None = None,
    ) -> list[ClosedLoopRun]:
        """One closed-loop run per drive with ``weights``: a pure function of its inputs."""
        evaluator = evaluator or SerialEvaluator()
        evaluator.prepare(self.drives, self.simulation, self.backend)
        return list(evaluator.evaluate(weights, want=RUNS, should_stop=should_stop)[0].runs)


def total_cost(runs: Sequence[ClosedLoopRun]) -> float:
    return float(sum(run.cost for run in runs))


def total_deviations(runs: Sequence[ClosedLoopRun]) -> dict[str, float]:
    return {key: float(sum(run.deviations[key] for run in runs)) for key in DEVIATIONS}

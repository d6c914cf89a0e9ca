"""What to tune: drives, planner settings, weight bounds, and which weights are free.

The MPC's solution is unchanged when all five weights are scaled by one factor,
so a drive fixes the weights only up to scale; ``held`` names weights kept at
their start values to pin that scale down (default w_u; empty: the paper's
all-five parametrisation, whose optimum is a whole ray of equal cost).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .backends import DEFAULT_BACKEND
from .bounds import TanhBounds
from .drive import DriveLog
from .errors import ConfigError
from .evaluate import RUNS, Evaluator, SerialEvaluator
from .settings import HELD_DEFAULT, WEIGHT_NAMES, PlannerSettings, WeightBounds
from .sim import ClosedLoopRun

_UNIT_EDGE = 1e-9  # u this close to 0 or 1 would put a weight on its bound


@dataclass(frozen=True)
class FreeWeights:
    """Full weights p from free coordinates q: p̃ of the free weights set in p̃(p₀),
    back through the tanh substitution; the held weights keep their start values."""

    transform: TanhBounds
    p0: np.ndarray
    free: np.ndarray

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Weights (m×5) for free coordinates q (m×k)."""
        p_tilde = np.tile(self.transform.to_free(self.p0), (len(q), 1))
        p_tilde[:, self.free] = q
        p = np.array([self.transform.to_weights(row) for row in p_tilde])
        p[:, ~self.free] = self.p0[~self.free]
        return p


@dataclass(frozen=True, eq=False)
class TuningProblem:
    drives: tuple[DriveLog, ...]
    settings: PlannerSettings = field(default_factory=PlannerSettings)
    bounds: WeightBounds = field(default_factory=WeightBounds)
    backend: str = DEFAULT_BACKEND
    held: tuple[str, ...] = HELD_DEFAULT

    def __post_init__(self) -> None:
        if isinstance(self.drives, DriveLog):
            object.__setattr__(self, "drives", (self.drives,))
        object.__setattr__(self, "drives", tuple(self.drives))
        if not self.drives:
            raise ConfigError("a tuning problem needs at least one drive")
        unknown = [name for name in self.held if name not in WEIGHT_NAMES]
        if unknown:
            raise ConfigError(f"cannot hold unknown weight(s) {unknown}; names are {WEIGHT_NAMES}")
        if len(set(self.held)) == len(WEIGHT_NAMES):
            raise ConfigError("all five weights are held: nothing left to tune")

    @property
    def transform(self) -> TanhBounds:
        return TanhBounds(self.bounds.p_min, self.bounds.p_max)

    @property
    def free_mask(self) -> np.ndarray:
        return np.array([name not in self.held for name in WEIGHT_NAMES])

    @property
    def n_samples(self) -> int:
        return sum(drive.n_samples for drive in self.drives)

    @property
    def free_weights(self) -> FreeWeights:
        """q ↦ p without the drives: small enough to ship to a worker."""
        return FreeWeights(self.transform, self.bounds.p0, self.free_mask)

    def weights_from_free(self, q: np.ndarray) -> np.ndarray:
        """Full weights p from the free coordinates q (p̃ of the free weights)."""
        return self.free_weights(np.atleast_2d(q))[0]

    def free_from_weights(self, p: np.ndarray) -> np.ndarray:
        return self.transform.to_free(p)[self.free_mask]

    def free_from_unit(self, u: np.ndarray) -> np.ndarray:
        """Free coordinates q from u ∈ (0, 1)ᵏ spread log-uniformly inside the bounds.

        This is where global search and spread starts live: log w = log w_min +
        u·(log w_max − log w_min) for each free weight; u is kept off 0 and 1.
        """
        lo, hi = np.log(self.bounds.p_min), np.log(self.bounds.p_max)
        free = self.free_mask
        u = np.clip(np.asarray(u, dtype=float), _UNIT_EDGE, 1.0 - _UNIT_EDGE)
        p = self.bounds.p0.copy()
        p[free] = np.exp(lo[free] + u * (hi[free] - lo[free]))
        return self.free_from_weights(p)

    def unit_from_free(self, q: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`free_from_unit`."""
        lo, hi = np.log(self.bounds.p_min), np.log(self.bounds.p_max)
        free = self.free_mask
        p = self.weights_from_free(q)
        return np.clip((np.log(p[free]) - lo[free]) / (hi[free] - lo[free]), 0.0, 1.0)

    def evaluate(
        self,
        weights: np.ndarray,
        should_stop: Callable[[], bool] | None = None,
        evaluator: Evaluator | None = None,
    ) -> list[ClosedLoopRun]:
        """One closed-loop run per drive with ``weights``: a pure function of its inputs."""
        evaluator = evaluator or SerialEvaluator()
        evaluator.prepare(self.drives, self.settings, self.backend)
        return list(evaluator.evaluate(weights, want=RUNS, should_stop=should_stop)[0].runs)


def total_cost(runs: Sequence[ClosedLoopRun]) -> float:
    return float(sum(run.cost for run in runs))


def total_deviations(runs: Sequence[ClosedLoopRun]) -> dict[str, float]:
    return {key: float(sum(run.deviations[key] for run in runs)) for key in ("d", "theta", "kappa")}

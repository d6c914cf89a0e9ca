"""Planner settings and weight bounds, with the paper's defaults.

Weights p = [w_d, w_θ, w_κ, w_κ̇, w_u]: Q = diag(w_d, w_θ, w_κ, w_κ̇) on the
state error and w_u on u² in the planner's cost.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .errors import ConfigError

WEIGHT_NAMES: tuple[str, ...] = ("w_d", "w_theta", "w_kappa", "w_kappa_dot", "w_u")
P0 = np.array([3.443, 0.535, 0.535, 0.03, 2.26e-6])
P_MIN = np.full(5, 1e-6)
P_MAX = np.array([1e5, 1e5, 1e5, 1e5, 1e-3])
# The MPC ignores a common factor on all five weights, so tuning holds one at its start
# value. w_u by default: its bounds span 3 decades (the others 11), so pinning it costs
# the least room, and it is the weight a drive determines worst.
HELD_DEFAULT: tuple[str, ...] = ("w_u",)


@dataclass(frozen=True)
class PlannerSettings:
    """The MPC's horizon N, step Ts (s), state bounds x_min/x_max, input bounds u_min/u_max.

    ``soft_penalty`` prices the slack of softened state bounds (only used where the
    hard QP is infeasible). ``heading_hold`` says which reference heading z = θ_r
    a step holds: ``"midstep"``, θ_r halfway along the step, which is exact for a
    heading that changes linearly along the step (straights, arcs); or
    ``"base"``, θ_r at the step's start as in the paper, which on a curve of
    curvature κ makes each step drift by v²T²κ/2 and leaves the closed loop
    offset outward by an amount no choice of weights removes.
    """

    horizon: int = field(default=20, metadata={"help": "N: steps the planner looks ahead"})
    ts: float = field(default=0.3, metadata={"help": "Ts: the planner's step in seconds"})
    x_min: tuple[float, float, float, float] = field(
        default=(-2.0, -1000.0, -0.04, -0.15),
        metadata={"help": "lower state bounds of d, θ, κ, κ̇"},
    )
    x_max: tuple[float, float, float, float] = field(
        default=(2.0, 1000.0, 0.04, 0.15), metadata={"help": "upper state bounds of d, θ, κ, κ̇"}
    )
    u_min: float = field(default=-0.07, metadata={"help": "lower bound of the input u = κ̈"})
    u_max: float = field(default=0.07, metadata={"help": "upper bound of the input u = κ̈"})
    soft_penalty: float = field(
        default=1e6, metadata={"help": "price of the slack where hard state bounds are infeasible"}
    )
    heading_hold: Literal["midstep", "base"] = field(
        default="midstep",
        metadata={"help": "midstep: θ_r halfway along a step (exact on arcs); base: the paper's"},
    )

    def __post_init__(self) -> None:
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ConfigError(f"planner horizon N must be a positive integer, got {self.horizon}")
        if not (np.isfinite(self.ts) and self.ts > 0):
            raise ConfigError(
                f"planner step Ts must be a positive number of seconds, got {self.ts}"
            )
        if len(self.x_min) != 4 or len(self.x_max) != 4:
            raise ConfigError(
                "state bounds x_min and x_max need 4 values each: d, theta, kappa, kappa_dot"
            )
        for lo, hi, name in zip(
            self.x_min, self.x_max, ("d", "theta", "kappa", "kappa_dot"), strict=True
        ):
            if not lo < hi:
                raise ConfigError(
                    f"state bound for {name}: x_min ({lo}) must be below x_max ({hi})"
                )
        if self.heading_hold not in ("midstep", "base"):
            raise ConfigError(
                f"heading_hold must be 'midstep' or 'base', got {self.heading_hold!r}"
            )
        if not (np.isfinite(self.soft_penalty) and self.soft_penalty > 0):
            raise ConfigError(f"soft_penalty must be a positive number, got {self.soft_penalty}")
        if not self.u_min < self.u_max:
            raise ConfigError(
                f"input bounds: u_min ({self.u_min}) must be below u_max ({self.u_max})"
            )


@dataclass(frozen=True)
class WeightBounds:
    """Start values p₀ and bounds p_min ≤ p ≤ p_max of the tuned parameters θ, by ``names``,
    validated so a tuner can trust them.

    The default is the paper planner's five constant weights. ``log`` says which
    entries are searched in log space (the weights: their lower bound must be
    positive); the others (a plant's dead time or lag, an Autoware weight whose default
    is 0) may have 0 as lower bound and start on a bound (tuning starts such a free entry
    just inside it, :class:`~lattune_core.problem.TuningProblem`).
    """

    p0: np.ndarray = field(default_factory=lambda: P0.copy())
    p_min: np.ndarray = field(default_factory=lambda: P_MIN.copy())
    p_max: np.ndarray = field(default_factory=lambda: P_MAX.copy())
    names: tuple[str, ...] = WEIGHT_NAMES
    log: tuple[bool, ...] = ()

    def __post_init__(self) -> None:
        names = tuple(self.names)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "log", tuple(self.log) or (True,) * len(names))
        if len(self.log) != len(names):
            raise ConfigError("log needs one flag per parameter")
        for attr in ("p0", "p_min", "p_max"):
            arr = np.asarray(getattr(self, attr), dtype=float)
            if arr.shape != (len(names),):
                raise ConfigError(f"{attr} needs {len(names)} values ({', '.join(names)})")
            object.__setattr__(self, attr, arr)
        for i, name in enumerate(names):
            lo, start, hi = self.p_min[i], self.p0[i], self.p_max[i]
            if not np.all(np.isfinite([lo, start, hi])):
                raise ConfigError(f"{name}: start and bounds must be finite numbers")
            if self.log[i] and lo <= 0:
                raise ConfigError(f"{name}: lower bound must be positive, got {lo:g}")
            if self.log[i] and not lo < start < hi:
                raise ConfigError(
                    f"{name}: need lower < start < upper, got {lo:g} < {start:g} < {hi:g}"
                )
            if not self.log[i] and not (lo <= start <= hi and lo < hi):
                raise ConfigError(
                    f"{name}: need lower ≤ start ≤ upper, got {lo:g} ≤ {start:g} ≤ {hi:g}"
                )

    def values(self, which: str = "p0") -> dict[str, float]:
        """``p0``, ``p_min`` or ``p_max`` by name."""
        return {n: float(v) for n, v in zip(self.names, getattr(self, which), strict=True)}


def weights_dict(p: np.ndarray, names: tuple[str, ...] = WEIGHT_NAMES) -> dict[str, float]:
    return {name: float(value) for name, value in zip(names, p, strict=True)}

"""The paper planner's settings and its weights with their defaults and bounds.

Weights p = [w_d, w_θ, w_κ, w_κ̇, w_u]: Q = diag(w_d, w_θ, w_κ, w_κ̇) on the
state error and w_u on u² in the planner's cost.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ...bounds import WeightBounds
from ...errors import ConfigError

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


def weight_bounds(
    p0: np.ndarray = P0, p_min: np.ndarray = P_MIN, p_max: np.ndarray = P_MAX
) -> WeightBounds:
    """The paper planner's five constant weights as tuned parameters (its defaults)."""
    return WeightBounds(p0.copy(), p_min.copy(), p_max.copy(), WEIGHT_NAMES)

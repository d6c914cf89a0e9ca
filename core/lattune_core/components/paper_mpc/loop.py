"""The paper planner's closed-loop step on the ideal plant, shared by both its backends.

The run starts from the first recorded state with κ̇ = 0; the step x⁺ = A x + B u + E z
is the exact discretisation over t_{k+1} − t_k at vₖ with the reference heading z held.
"""

from __future__ import annotations

import numpy as np

from ...drive import DriveLog
from .model import discretize
from .settings import PlannerSettings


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

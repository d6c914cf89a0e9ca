"""The reference path: heading θ_r(s) and curvature κ_r(s) along arc length s.

The planner reads x_r = [0, θ_r, κ_r, κ̇_r] at predicted arc lengths; κ̇_r is the
time rate of curvature, v · dκ_r/ds. Past the end of the path it is extended
straight (last heading, zero curvature), because a horizon near the end of a log
must still have something to track.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class ReferencePath:
    """Piecewise-linear θ_r(s), κ_r(s); s strictly increasing, at least two points."""

    s: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray

    @property
    def length(self) -> float:
        return float(self.s[-1] - self.s[0])

    def sample(self, s_query: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ_r, κ_r and dκ_r/ds at ``s_query`` (straight past the end)."""
        s_query = np.asarray(s_query, dtype=float)
        s = self.s
        theta = np.interp(s_query, s, self.theta)
        kappa = np.interp(s_query, s, self.kappa)
        seg = np.clip(np.searchsorted(s, s_query, side="right") - 1, 0, len(s) - 2)
        slope = (self.kappa[seg + 1] - self.kappa[seg]) / (s[seg + 1] - s[seg])
        beyond = s_query > s[-1]
        kappa = np.where(beyond, 0.0, kappa)
        slope = np.where(beyond, 0.0, slope)
        theta = np.where(beyond, self.theta[-1], theta)
        return theta, kappa, slope

"""A recorded drive: the expert's lateral motion along a reference path.

This is the in-memory form that the closed loop and the tuners consume; reading
and writing files lives in :mod:`lattune_core.io`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .reference import ReferencePath


@dataclass(frozen=True, eq=False)
class DriveLog:
    """Samples k = 0..n-1 of a drive.

    ``t`` is seconds since the first sample; ``s`` the arc length of the
    vehicle's base point along the reference (m), ``v`` the speed (m/s), ``d``
    the lateral offset (m, left positive), ``theta`` the heading (rad) and
    ``kappa`` the curvature (1/m). ``references[reference_index[k]]`` is the
    reference path that applies at sample k (the latest published at or before
    it). ``sha256`` is the hex SHA-256 of the log file's bytes as the loader read
    them (None for a drive built in memory), so a result names the file it came from
    even if the file changes later. ``cost_scale`` divides the cost's d, θ, κ, κ̇
    channels (:mod:`lattune_core.cost`; None: the paper's, all 1). ``steer`` is the
    recorded steering (tyre) angle δ (rad) where the recording has a steering report
    (an Autoware bag's ``/vehicle/status/steering_status``), else None.
    """

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    d: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    references: tuple[ReferencePath, ...]
    reference_index: np.ndarray
    metadata: Mapping[str, str] = field(default_factory=dict)
    source: str | None = None
    start_time_ns: int = 0
    notes: tuple[str, ...] = ()
    sha256: str | None = None
    cost_scale: tuple[float, ...] | None = None
    steer: np.ndarray | None = None

    @property
    def n_samples(self) -> int:
        return len(self.t)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def dt(self) -> np.ndarray:
        """Interval from each sample to the next (n-1 values)."""
        return np.diff(self.t)

    def reference_at(self, k: int) -> ReferencePath:
        return self.references[int(self.reference_index[k])]

    def measured_states(self) -> np.ndarray:
        """C y_d: recorded [d, θ, κ, 0] per sample, shape (n, 4)."""
        return np.column_stack([self.d, self.theta, self.kappa, np.zeros_like(self.d)])


def straight_drive(n: int = 200) -> DriveLog:
    """A small straight drive that starts 0.5 m off the line: warm-ups and step timings
    run every compiled path of a component on it."""
    t = 0.1 * np.arange(n)
    v = np.full(n, 10.0)
    s = v * t
    road = ReferencePath(np.array([0.0, s[-1] + 100.0]), np.zeros(2), np.zeros(2))
    return DriveLog(
        t=t,
        s=s,
        v=v,
        d=0.5 * np.exp(-t / 3.0),
        theta=np.zeros(n),
        kappa=np.zeros(n),
        references=(road,),
        reference_index=np.zeros(n, dtype=int),
    )

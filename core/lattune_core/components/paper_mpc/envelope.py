"""Where a recorded drive asks for more than the planner's state bounds allow.

The planner bounds κ and κ̇ (``PlannerSettings.x_min``/``x_max``). A drive that
turns tighter (a city corner of 7 m radius, κ = 0.14 1/m, against the paper's
0.04) cannot be followed: the QPs are softened, the simulated vehicle leaves the
road, and a tuner spends minutes on costs of 1e18. :func:`envelope` finds each
stretch where the recorded κ, its rate κ̇ = dκ/dt or the reference's κ_r goes
beyond its bound, before any tuning, and says where and which bound would fit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...drive import DriveLog
from .settings import PlannerSettings

# A bound that fits leaves this much room above the largest recorded value.
ROOM = 1.1
_QUANTITIES = (
    ("kappa", 2, "the recorded κ", "1/m"),
    ("kappa_dot", 3, "the recorded κ̇ (dκ/dt)", "1/(m·s)"),
    ("kappa_r", 2, "the reference's κ_r", "1/m"),
)


@dataclass(frozen=True)
class Exceedance:
    """A quantity beyond its bound on ``samples`` samples of a drive, first at ``first_t``."""

    source: str
    quantity: str  # kappa, kappa_dot or kappa_r
    what: str
    unit: str
    state: int  # index of the bounded state (2: κ, 3: κ̇)
    first_t: float
    worst_t: float
    worst: float  # the value farthest beyond (signed)
    bound: float  # the bound it passes (signed)
    samples: int
    fit: float  # a symmetric bound that would hold the whole drive

    def sentence(self) -> str:
        return (
            f"{self.source}: {self.what} goes beyond the planner's bound of {self.bound:g} "
            f"{self.unit} from t = {self.first_t:.2f} s ({self.samples} sample(s)), up to "
            f"{self.worst:.3g} {self.unit} at t = {self.worst_t:.2f} s: the planner cannot "
            f"follow it there; a bound of ±{self.fit:.3g} {self.unit} would fit "
            f"([planner] x_min[{self.state}], x_max[{self.state}])"
        )


def _recorded(drive: DriveLog, quantity: str) -> np.ndarray:
    if quantity == "kappa":
        return drive.kappa
    if quantity == "kappa_dot":
        return np.gradient(drive.kappa, drive.t) if drive.n_samples > 1 else np.zeros(1)
    kappa_r = np.empty(drive.n_samples)
    for j, reference in enumerate(drive.references):
        at = drive.reference_index == j
        kappa_r[at] = reference.sample(drive.s[at])[1]
    return kappa_r


def envelope(drive: DriveLog, settings: PlannerSettings) -> list[Exceedance]:
    """Each of κ, κ̇ and κ_r that goes beyond the planner's bounds somewhere on ``drive``."""
    found = []
    for quantity, state, what, unit in _QUANTITIES:
        values = _recorded(drive, quantity)
        lo, hi = settings.x_min[state], settings.x_max[state]
        beyond = np.maximum(values - hi, lo - values)
        out = np.flatnonzero(beyond > 0)
        if not out.size:
            continue
        k = int(out[np.argmax(beyond[out])])
        value = float(values[k])
        found.append(
            Exceedance(
                source=drive.source or "<memory>",
                quantity=quantity,
                what=what,
                unit=unit,
                state=state,
                first_t=float(drive.t[out[0]]),
                worst_t=float(drive.t[k]),
                worst=value,
                bound=float(hi if value > hi else lo),
                samples=int(out.size),
                fit=float(ROOM * np.abs(values).max()),
            )
        )
    return found


def envelope_warnings(drives: Sequence[DriveLog], settings: PlannerSettings) -> list[str]:
    """The sentences of :func:`envelope` for every drive, in order (none for another
    component's settings: the envelope is the paper planner's bounds on κ, κ̇)."""
    if not isinstance(settings, PlannerSettings):
        return []
    return [e.sentence() for drive in drives for e in envelope(drive, settings)]

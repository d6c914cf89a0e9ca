"""The paper planner's checks of a run: the corridor it must stay in, and its notes.

A simulated vehicle that leaves the corridor (the planner's bound on |d| plus a margin)
has left the road; the notes say where the horizon runs past the reference's end and
where the QP needed softened state bounds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...drive import DriveLog
from .settings import PlannerSettings

# A simulated vehicle farther than this beyond the planner's bound on |d| has left the road:
# its QPs are softened at every step and it runs off to 1e9 m, so the run ends there.
CORRIDOR_MARGIN_M = 5.0


def corridor(settings: PlannerSettings) -> float:
    """|d| (m) beyond which a simulated vehicle counts as diverged: the bound on d plus a margin."""
    return max(abs(settings.x_min[0]), abs(settings.x_max[0])) + CORRIDOR_MARGIN_M


def diverged(drive: DriveLog, settings: PlannerSettings, k: int, x: np.ndarray) -> str:
    """The failure of a run whose state x at sample k has left the corridor: time and cause."""
    return (
        f"sample {k} (t = {drive.t[k]:.2f} s): diverged: the simulated vehicle is "
        f"{float(x[0]):+.1f} m from the reference, beyond the corridor of "
        f"±{corridor(settings):g} m (the bound on d plus {CORRIDOR_MARGIN_M:g} m)"
    )


def first_divergence(drive: DriveLog, settings: PlannerSettings, states: np.ndarray) -> str | None:
    """The failure at the first state outside the corridor, if any (any backend's trace)."""
    with np.errstate(invalid="ignore"):
        out = np.flatnonzero(np.abs(states[:, 0]) > corridor(settings))
    return diverged(drive, settings, int(out[0]), states[out[0]]) if out.size else None


def softening_note(drive: DriveLog, softened: np.ndarray) -> tuple[str, ...]:
    """Say how often and where the QP needed softened state bounds."""
    if softened.size == 0:
        return ()
    first, last = int(softened[0]), int(softened[-1])
    return (
        f"state bounds softened at {softened.size} of {drive.n_samples - 1} steps "
        f"(samples {first}…{last}, t = {drive.t[first]:.2f}…{drive.t[last]:.2f} s)",
    )


def horizon_note(drive: DriveLog, sim: Any) -> tuple[str, ...]:
    """Say once where the horizon first runs past the end of the reference."""
    reach = drive.s + drive.v * sim.planner.ts * sim.planner.horizon
    # one lookup per reference, not per sample: this runs with every closed-loop run
    ends = np.array([ref.s[-1] for ref in drive.references])[drive.reference_index]
    past = np.flatnonzero(reach > ends)
    if past.size == 0:
        return ()
    k = int(past[0])
    return (
        f"the planner's horizon runs past the end of the reference from sample {k} "
        f"(t = {drive.t[k]:.2f} s); the reference is extended straight there",
    )


def checks(drive: DriveLog, sim: Any, trace: Any) -> tuple[tuple[str, ...], str | None]:
    """The paper planner's notes on a run (horizon, softening) and where it diverged."""
    notes = horizon_note(drive, sim) + softening_note(drive, trace.softened)
    return notes, first_divergence(drive, sim.planner, trace.states)

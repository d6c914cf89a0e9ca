"""Where a re-simulated Stanley run has left the road: the component's checks."""

from __future__ import annotations

from typing import Any

import numpy as np

from lattune_core.drive import DriveLog

# The controller has no bound on d of its own: this far from the reference the simulated
# car has left its lane and the road, and the run ends there.
CORRIDOR_M = 5.0


def checks(drive: DriveLog, sim: Any, trace: Any) -> tuple[tuple[str, ...], str | None]:
    """A run's notes (none) and where the car left the corridor, if it did."""
    with np.errstate(invalid="ignore"):
        out = np.flatnonzero(~(np.abs(trace.states[:, 0]) <= CORRIDOR_M))
    if not out.size:
        return (), None
    k = int(out[0])
    return (), (
        f"sample {k} (t = {drive.t[k]:.2f} s): diverged: the simulated vehicle is "
        f"{float(trace.states[k, 0]):+.1f} m from the reference, beyond ±{CORRIDOR_M:g} m"
    )

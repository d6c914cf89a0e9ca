"""The planner re-simulated in closed loop along a recorded drive: the one-run public API.

See :mod:`.sim` for what a run is (a pure function of drive, simulation
and parameters) and :mod:`.backends` for the implementations; tuners and campaigns
evaluate many runs through :mod:`.evaluate` instead.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .backends import get_backend
from .drive import DriveLog
from .sim import ClosedLoopRun, Simulation, Stopped, run_from_trace

# Stopped is what callers of one run need besides the functions
__all__ = ["ClosedLoopRun", "Stopped", "closed_loop", "closed_loop_step"]


def closed_loop_step(
    drive: DriveLog,
    settings: Any,
    k: int,
    states: np.ndarray,
    weights: np.ndarray,
    *,
    backend: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance m states (m×4) from sample k to k+1, each planned with its own θ (m×P).

    Returns the next states and a mask of the pairs whose QP failed (their input
    was taken as zero): the UKF's process model, batched over sigma points.
    """
    sim = Simulation.of(settings)
    step = get_backend(backend, sim.component).step
    if step is None:
        raise ValueError(f"the {backend} backend of {sim.component} has no single-step function")
    return step(drive, sim, k, np.atleast_2d(states), np.atleast_2d(weights))


def closed_loop(
    drive: DriveLog,
    settings: Any,
    weights: np.ndarray,
    *,
    backend: str | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> ClosedLoopRun:
    """Run the component with ``weights`` (θ) along ``drive``; see :mod:`.sim`.

    ``settings``: a :class:`~.sim.Simulation`, or the default component's settings alone
    (the ideal plant, constant weights); ``backend`` None: the component's default.
    """
    sim = Simulation.of(settings)
    weights = np.asarray(weights, dtype=float)
    trace = get_backend(backend, sim.component).run(drive, sim, weights, should_stop)
    return run_from_trace(drive, sim, trace)

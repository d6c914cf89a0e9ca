"""The backend protocol: how a planner implementation runs the closed loop, and the registry.

A backend is a :class:`Backend` record of functions, each optional but ``run``:

- ``run(drive, sim, theta, should_stop) -> Trace``: one closed-loop run of the
  :class:`~.sim.Simulation` ``sim`` with parameters θ (P, see ``sim.parameter_names``);
- ``run_many(drive, sim, theta (m×P), should_stop) -> list[Trace]``: m runs
  in one pass, each trace equal to that of ``run`` (default: ``run`` m times);
- ``sensitivities(drive, sim, theta (m×P), should_stop) -> list[(Trace, dx/dθ)]``:
  runs with their forward sensitivities (n×4×P), for exact gradients; where
  ``sensitivity_columns`` is set it also takes ``columns=`` (the entries of θ whose
  derivatives are read, a tuning's free ones) and may leave the other columns 0, so that
  a run carries only the tangents a tuner uses;
- ``step(drive, sim, k, states (m×4), theta (m×P)) -> (next states, failed)``:
  one closed-loop step for many (x, θ) pairs (ideal plant), the UKF's process model
  (behind a delay plant it moves the vehicle by the plant's map around this step);
- ``prepare(drive, sim) -> object``: the weight-independent per-drive data,
  computed once; whoever holds the returned object keeps it cached.

- ``validate(settings, where)``: refuses, with the fix, settings this backend cannot
  run (a solver it lacks), before any drive is loaded.

``threadsafe`` says that runs may go on in several threads at once.

Each component names its backends (``Component.backends``), each a module imported only
when the backend is first asked for, so a run on a reference backend never imports numba.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .components import get_component
from .drive import DriveLog
from .sim import Simulation, Trace

StopCheck = Callable[[], bool] | None


@dataclass(frozen=True)
class Backend:
    """One planner implementation (see the module docstring for each function's contract)."""

    name: str
    run: Callable[[DriveLog, Simulation, np.ndarray, StopCheck], Trace]
    run_many: Callable[[DriveLog, Simulation, np.ndarray, StopCheck], list[Trace]] | None = None
    sensitivities: Callable[..., list[tuple[Trace, np.ndarray]]] | None = None
    step: (
        Callable[[DriveLog, Simulation, int, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
        | None
    ) = None
    prepare: Callable[[DriveLog, Simulation], Any] | None = None
    validate: Callable[[Any, str], None] | None = None
    threadsafe: bool = False  # runs may go on in several threads at once (and release the GIL)
    sensitivity_columns: bool = False  # ``sensitivities`` takes ``columns=`` (see above)

    def runs(
        self,
        drive: DriveLog,
        settings: Simulation,
        weights: np.ndarray,
        should_stop: StopCheck = None,
    ) -> list[Trace]:
        """m runs (weights m×5) by ``run_many`` where the backend has it, else one by one."""
        weights = np.atleast_2d(np.asarray(weights, dtype=float))
        if self.run_many is not None:
            return self.run_many(drive, settings, weights, should_stop)
        return [self.run(drive, settings, w, should_stop) for w in weights]


def get_backend(name: str | None, component: str) -> Backend:
    """The backend ``name`` of ``component`` (None: the component's default)."""
    return get_component(component).backend(name)

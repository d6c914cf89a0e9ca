"""The paper planner's state for the ukf, sample by sample (the contract's ``step_model``).

The filter's vehicle state is x = [d, θ, κ, κ̇] behind the ideal plant; behind a
``delay_lag`` plant it is [d, θ, κ_p, κ̇_p, κ_a, κ̇_a]: the plan's curvature and rate (which
the planner stitches from) and the vehicle's; the step is the planner's QP and the
plant's map of that step, whose delayed commands from earlier samples are the filter's
own mean commands (the unscented mean of the sigma points' [κ_p, κ̇_p, u] at each
sample), and the measurements are d, θ, κ_a and κ̇_a = 0.
"""

from __future__ import annotations

import dataclasses
import weakref
from typing import Any

import numpy as np

from ...drive import DriveLog
from ...plants import IDEAL, PlantData
from ...sim import Simulation
from . import CHANNELS
from .loop import held_heading, initial_state

_Q_J = np.array([c.weight for c in CHANNELS])


_MAPS: weakref.WeakKeyDictionary[DriveLog, dict[Simulation, PlantData]] = (
    weakref.WeakKeyDictionary()
)


def _plant_maps(drive: DriveLog, sim: Simulation) -> PlantData:
    """The delay_lag plant's per-step maps for ``drive`` (computed once per drive)."""
    known = _MAPS.setdefault(drive, {})
    if sim not in known:
        zs = np.array([held_heading(drive, sim.planner, k) for k in range(drive.n_samples - 1)])
        known[sim] = sim.plant.prepare(drive, zs)
    return known[sim]


def delayed_step(
    backend: Any,
    drive: DriveLog,
    sim: Simulation,
    k: int,
    x: np.ndarray,
    theta: np.ndarray,
    commands: np.ndarray,
    wm: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Sigma points' [d, θ, κ_p, κ̇_p, κ_a, κ̇_a] at k+1 behind the delay_lag plant.

    The planner's QP is the ideal plant's step from [d, θ, κ_p, κ̇_p] (its model is
    the same; u from its κ̇_p⁺); the vehicle moves by the plant's map of step k, the
    commands it reaches back to being the filter's mean ones (``commands``, filled
    in here for sample k).
    """
    planner_x = x[:, :4]
    nxt, failed = backend.step(drive, dataclasses.replace(sim, plant=IDEAL), k, planner_x, theta)
    dt = float(drive.dt[k])
    u = (nxt[:, 3] - planner_x[:, 3]) / dt
    now = np.column_stack([planner_x[:, 2], planner_x[:, 3], u])
    commands[k] = wm @ now
    maps = _plant_maps(drive, sim)
    xi = x[:, [0, 1, 4, 5]]
    out = xi @ maps.f[k].T + maps.const[k]
    for lidx, j in enumerate(maps.src[k]):
        if j >= 0:
            out += (now if j == k else commands[j][None, :]) @ maps.g[k, lidx].T
    limit = maps.rate_limit * dt
    over = np.abs(out[:, 2] - xi[:, 2]) > limit
    if over.any():  # as plants.advance: κ_a moves by r·Δt, a ramp for θ and d
        sign = np.sign(out[over, 2] - xi[over, 2])
        y1 = xi[over, 2] + sign * limit
        v, z = float(drive.v[k]), held_heading(drive, sim.planner, k)
        out[over, 0] = (
            xi[over, 0] + dt * v * (xi[over, 1] - z) + v * v * dt * dt * (2 * xi[over, 2] + y1) / 6
        )
        out[over, 1] = xi[over, 1] + v * dt * (xi[over, 2] + y1) / 2
        out[over, 2], out[over, 3] = y1, sign * maps.rate_limit
    return np.column_stack([out[:, :2], nxt[:, 2:4], out[:, 2:]]), failed


class PaperStepModel:
    """What the ukf needs of the paper planner beyond its backend's one-step function."""

    def size(self, sim: Simulation) -> int:
        """How many of the filter's states are the vehicle's (before p̃)."""
        return 4 if sim.plant.ideal else 6

    def measured(self, sim: Simulation) -> np.ndarray:
        """Which filter states the measurements C y_d = [d, θ, κ, 0] see."""
        return np.arange(4) if sim.plant.ideal else np.array([0, 1, 4, 5])

    def process_noise(self, sim: Simulation) -> np.ndarray:
        """The vehicle states' part of Q_e: Q_J (the plan's κ, κ̇ again behind a plant)."""
        return _Q_J if sim.plant.ideal else np.concatenate([_Q_J, _Q_J[2:]])

    def initial(self, drive: DriveLog, sim: Simulation) -> np.ndarray:
        x0 = initial_state(drive)
        if not sim.plant.ideal:  # the plan and the vehicle start on the recorded curvature
            x0 = np.r_[x0, x0[2:]]
        return x0

    def commands(
        self, drive: DriveLog, sim: Simulation, k0: int, before: np.ndarray | None
    ) -> np.ndarray | None:
        """The mean commands a delay plant reaches back to (None behind the ideal plant)."""
        if sim.plant.ideal:
            return None
        commands = np.full((drive.n_samples - 1, 3), np.nan)
        if before is not None:
            commands[:k0] = before[:k0]
        return commands

    def step(
        self,
        backend: Any,
        drive: DriveLog,
        sim: Simulation,
        k: int,
        x: np.ndarray,
        theta: np.ndarray,
        commands: np.ndarray | None,
        wm: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Sigma points' vehicle states at k+1 and which of their QPs failed."""
        if commands is None:
            return backend.step(drive, sim, k, x[:, :4], theta)
        return delayed_step(backend, drive, sim, k, x, theta, commands, wm)


MODEL = PaperStepModel()

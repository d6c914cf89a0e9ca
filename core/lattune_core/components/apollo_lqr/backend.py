"""Apollo's LQR behind the backend protocol (:mod:`lattune_core.backends`).

``fast``: the compiled loop (:mod:`.fast`, :mod:`.kernels`) with exact forward
sensitivities; ``reference``: the NumPy port (:mod:`.loop`, no sensitivities). θ is the
tuned parameters in :data:`~.tuned.NAMES` order (matrix_q, the lateral then the heading
scheduler's ratios), then the plant's tuned ``delay_s`` and ``tau_s``; the simulation's
settings (an :class:`~.settings.LqrSettings`) give everything else. A trace's states are
[d, θ, κ, steering %] at the recorded samples, the component's cost channels, the
steering in percent of the steering wheel's single-direction travel as Apollo's chassis
reports it; its inputs are the steering (percent) at every sample but the last.

The plant is the :class:`~lattune_core.plants.DynamicBicycle` of the settings'
cf, cr and masses (the car the conf describes; tuned cf, cr would be the controller's
model only). ``ideal``: behind the steering latency of the settings' vehicle
(``vehicle_param``'s dead time and rise time); ``delay_lag``: behind the plant's
``delay_s`` and ``tau_s``. The dynamic bicycle has no steering-rate limit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ...backends import Backend
from ...drive import DriveLog
from ...errors import ConfigError
from ...plants import DynamicBicycle
from ...prepared import PreparedCache
from ...reference import ReferencePath
from ...sim import Simulation, Stopped, Trace
from .loop import at_samples, reference_loop, steering_plant
from .loop import prepare as prepare_loop
from .settings import LqrSettings
from .tuned import NAMES, with_values

StopCheck = Callable[[], bool] | None
CORRIDOR_M = 5.0  # |d| beyond which the car has left its lane and the road: the run ends
_PLANT_NAMES = {"delay_s": "dead_time", "tau_s": "tau"}


def _prepare(drive: DriveLog, settings: LqrSettings) -> Any:
    from . import fast

    return fast.prepare(drive, settings)


# the drive's FastInputs, made once per drive content and settings
inputs_for: PreparedCache[LqrSettings, Any] = PreparedCache(_prepare)


def plant_of(sim: Simulation, theta: np.ndarray) -> DynamicBicycle:
    """The car and steering actuator that θ's run drives (module docstring)."""
    settings: LqrSettings = sim.planner
    plant = sim.plant_for(theta)
    if np.isfinite(plant.rate_limit):
        raise ConfigError("apollo_lqr's dynamic bicycle has no steering-rate limit: leave it out")
    if plant.steer_bias:
        raise ConfigError("apollo_lqr's dynamic bicycle has no steering offset: leave it out")
    if plant.ideal:
        return steering_plant(settings)
    return steering_plant(settings, dead_time=plant.delay_s, tau=plant.tau_s)


def settings_of(sim: Simulation, theta: np.ndarray) -> LqrSettings:
    """The simulation's settings with θ's tuned controller parameters."""
    values = np.asarray(theta, dtype=float)[: len(NAMES)]
    return with_values(sim.planner, dict(zip(NAMES, map(float, values), strict=True)))


def _trace(states: np.ndarray) -> Trace:
    return Trace(states, states[:-1, 3].copy(), np.empty(0, dtype=int))


def _checked(should_stop: StopCheck) -> None:
    if should_stop is not None and should_stop():
        raise Stopped


def fast_run(drive: DriveLog, sim: Simulation, theta: np.ndarray, should_stop: StopCheck) -> Trace:
    from . import fast

    _checked(should_stop)
    inputs = inputs_for(drive, sim.planner)
    ran = fast.run(drive, inputs, settings_of(sim, theta), plant_of(sim, theta))
    return _trace(fast.at_samples(drive, inputs, ran))


def fast_sensitivities(
    drive: DriveLog,
    sim: Simulation,
    thetas: np.ndarray,
    should_stop: StopCheck,
    columns: Sequence[int] | None = None,
) -> list[tuple[Trace, np.ndarray]]:
    """Runs with d[d, θ, κ, steering %]/dθ (n×4×P). ``columns``: the entries of θ whose
    derivatives are wanted (the free ones; None: all), the others left 0. Each Q entry
    that a wanted column moves is one tangent through the Riccati iterations, so asking
    for the free ones only (matrix_q_1 and matrix_q_3 are held by default) halves the
    solve's share of the cost."""
    from . import fast

    names = list(sim.parameter_names)
    wanted = range(len(names)) if columns is None else sorted(set(columns))
    asked = [_PLANT_NAMES.get(names[c], names[c]) for c in wanted]
    inputs = inputs_for(drive, sim.planner)
    out = []
    for theta in np.atleast_2d(np.asarray(thetas, dtype=float)):
        _checked(should_stop)
        ran = fast.run(drive, inputs, settings_of(sim, theta), plant_of(sim, theta), asked)
        full = np.zeros((drive.n_samples, 4, len(names)))
        full[:, :, list(wanted)] = fast.sensitivities_at_samples(drive, inputs, ran)
        out.append((_trace(fast.at_samples(drive, inputs, ran)), full))
    return out


def reference(drive: DriveLog, sim: Simulation, theta: np.ndarray, should_stop: StopCheck) -> Trace:
    _checked(should_stop)
    settings = settings_of(sim, theta)
    inputs = prepare_loop(drive, settings.ts)
    trace = reference_loop(drive, settings, plant_of(sim, theta), inputs)
    return _trace(at_samples(drive, trace, settings, inputs))


def checks(drive: DriveLog, sim: Any, trace: Trace) -> tuple[tuple[str, ...], str | None]:
    """A run's notes (none) and where the car left the corridor (the registry's ``checks``)."""
    with np.errstate(invalid="ignore"):
        out = np.flatnonzero(np.abs(trace.states[:, 0]) > CORRIDOR_M)
    if not out.size:
        return (), None
    k = int(out[0])
    return (), (
        f"sample {k} (t = {drive.t[k]:.2f} s): diverged: the simulated vehicle is "
        f"{float(trace.states[k, 0]):+.1f} m from the reference, beyond ±{CORRIDOR_M:g} m"
    )


def warmup() -> None:
    """Compile the kernels (a run with sensitivities on a one-second drive)."""
    from . import fast

    t = np.arange(11) * 0.1
    path = ReferencePath(np.linspace(0.0, 100.0, 5), np.zeros(5), np.zeros(5))
    zeros = np.zeros(len(t))
    drive = DriveLog(
        t, 5.0 * t, np.full(len(t), 5.0), zeros, zeros, zeros, (path,), zeros.astype(int)
    )
    settings = LqrSettings()
    fast.run(drive, fast.prepare(drive, settings), settings, steering_plant(settings), NAMES)


FAST = Backend(
    name="fast",
    run=fast_run,
    sensitivities=fast_sensitivities,
    prepare=lambda drive, sim: inputs_for(drive, sim.planner),
    threadsafe=True,
    sensitivity_columns=True,
)
REFERENCE = Backend(name="reference", run=reference)

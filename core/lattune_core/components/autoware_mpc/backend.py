"""Autoware's MPC behind the backend protocol (:mod:`lattune_core.backends`).

``fast``: the compiled Riccati kernel (:mod:`.kernels`; ``unconstraint_fast``, and
``osqp``'s QP solved exactly by an active-set method) with exact forward sensitivities;
``reference``: the NumPy port of ``mpc.cpp`` (:mod:`.port`, both solvers, OSQP itself for
``osqp``, no sensitivities). θ is the 18 weights in
:data:`~.port.PARAMETER_NAMES` order, then the plant's tuned ``delay_s`` and
``tau_s``. A trace's states are [d, θ, κ, δ] at the recorded samples, the component's
cost channels; its inputs are δ at every sample but the last (the controller's steering
command goes through the actuator; δ is what reached the wheels).

The plant: ``delay_lag`` is the dead time ``delay_s`` and lag ``tau_s`` of the
:class:`~.port.DelayLagPlant` (its rate limit, a |κ̇| in 1/(m·s), taken as a
steering rate of L·|κ̇| rad/s); ``ideal`` is the controller's own model, a dead time of
``input_delay`` and a lag of ``vehicle_model_steer_tau``. Wheelbase and steering limit
are the settings'.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from ...backends import Backend
from ...drive import DriveLog, straight_drive
from ...prepared import PreparedCache
from ...sim import Simulation, Stopped, Trace
from .port import (
    PARAMETER_NAMES,
    PARAMETERS,
    DelayLagPlant,
    MpcSettings,
    PreparedReference,
    _osqp,
    prepare_reference,
    reference_run,
)

StopCheck = Callable[[], bool] | None
_PLANT_NAMES = {"delay_s": "dead_time", "tau_s": "tau"}
# the drive's prepared reference, made once per drive content and settings
reference_for: PreparedCache[MpcSettings, PreparedReference] = PreparedCache(prepare_reference)


def steer_rate(settings: MpcSettings) -> float:
    """Steering rad/s per 1/(m·s) of the plant's |κ̇| limit: the wheel base (κ = tan δ / L,
    taken at small δ as the node's rate limit is)."""
    return float(settings.wheelbase)


def plant_of(sim: Simulation, theta: np.ndarray) -> DelayLagPlant:
    """The actuator and car that θ's run drives (module docstring)."""
    settings: MpcSettings = sim.planner
    plant = sim.plant_for(theta)
    if plant.ideal:
        dead_time, tau = settings.input_delay, settings.steer_tau
    else:
        dead_time, tau = plant.delay_s, plant.tau_s
    limit = plant.rate_limit
    rate = limit * steer_rate(settings) if math.isfinite(limit) else None
    bias = plant.steer_bias
    return DelayLagPlant(dead_time, tau, settings.wheelbase, settings.steer_lim, rate, bias)


def weights_of(theta: np.ndarray) -> dict[str, float]:
    return dict(zip(PARAMETER_NAMES, map(float, theta[: len(PARAMETER_NAMES)]), strict=True))


def _trace(
    states: np.ndarray, steer: np.ndarray, failure: str | None, plant: DelayLagPlant
) -> Trace:
    """δ as the steering report gives it (the wheels' angle plus the plant's ``steer_bias``),
    the recording's counterpart; the inputs are the wheels' angle."""
    report = steer + plant.steer_bias
    return Trace(np.column_stack([states, report]), steer[:-1].copy(), np.empty(0, int), failure)


def _checked(should_stop: StopCheck) -> None:
    if should_stop is not None and should_stop():
        raise Stopped


def fast_run(drive: DriveLog, sim: Simulation, theta: np.ndarray, should_stop: StopCheck) -> Trace:
    from .kernels import kernel_inputs, kernel_run

    _checked(should_stop)
    theta = np.asarray(theta, dtype=float)
    ref = reference_for(drive, sim.planner)
    plant = plant_of(sim, theta)
    inputs = kernel_inputs(drive, sim.planner, plant, ref)
    return _trace(*kernel_run(drive, inputs, weights_of(theta)), plant)


def _active(settings: MpcSettings) -> list[str]:
    """The weights that can move the run: the low-curvature set only where it applies, and
    never its steer rate and acceleration (mpc.cpp reads the nominal ones)."""
    low = settings.low_curvature_thresh_curvature > 0.0
    never = ("low_curvature_steer_rate", "low_curvature_steer_acc")
    return [
        n for n in PARAMETER_NAMES if not n.startswith("low_curvature_") or (low and n not in never)
    ]


def fast_sensitivities(
    drive: DriveLog,
    sim: Simulation,
    thetas: np.ndarray,
    should_stop: StopCheck,
    columns: Sequence[int] | None = None,
) -> list[tuple[Trace, np.ndarray]]:
    """Runs with d[d, θ, κ, δ]/dθ (n×4×P). Only the tangents of ``columns`` (the entries of
    θ a tuning frees; None: all) that can move the run are propagated, each on its own, so
    they are the ones all of them give; the others are 0 (five of Autoware's eighteen
    weights are free by default: the kernel's work per step follows the count)."""
    from .kernels import kernel_inputs, kernel_run, kernel_sensitivities

    names = list(sim.parameter_names)
    wanted = range(len(names)) if columns is None else set(columns)
    moving = [n for n in _active(sim.planner) + list(sim.plant.tuned) if names.index(n) in wanted]
    asked = [_PLANT_NAMES.get(n, n) for n in moving]
    where = [names.index(n) for n in moving]
    ref = reference_for(drive, sim.planner)
    out = []
    for theta in np.atleast_2d(np.asarray(thetas, dtype=float)):
        _checked(should_stop)
        plant = plant_of(sim, theta)
        inputs = kernel_inputs(drive, sim.planner, plant, ref)
        full = np.zeros((drive.n_samples, 4, len(names)))
        if asked:
            states, steer, sens, failure = kernel_sensitivities(
                drive, inputs, weights_of(theta), asked
            )
            full[:, :, where] = sens
        else:  # no free parameter moves the run: its tangents are all 0
            states, steer, failure = kernel_run(drive, inputs, weights_of(theta))
        out.append((_trace(states, steer, failure, plant), full))
    return out


def reference(drive: DriveLog, sim: Simulation, theta: np.ndarray, should_stop: StopCheck) -> Trace:
    _checked(should_stop)
    theta = np.asarray(theta, dtype=float)
    plant = plant_of(sim, theta)
    return _trace(*reference_run(drive, sim.planner, weights_of(theta), plant), plant)


def reference_validate(settings: MpcSettings, where: str) -> None:
    """osqp needs its package: one message, with the fix, when it is missing."""
    if settings.qp_solver_type == "osqp":
        _osqp()


def warmup() -> None:
    """Compile the kernels (or load numba's cache): a run and one with sensitivities."""
    sim = Simulation(component="autoware_mpc")
    drive = straight_drive(20)
    theta = np.array([p.default for p in PARAMETERS])
    fast_sensitivities(drive, sim, theta[None, :], None)


FAST = Backend(
    name="fast",
    run=fast_run,
    sensitivities=fast_sensitivities,
    sensitivity_columns=True,
    prepare=lambda drive, sim: reference_for(drive, sim.planner),
    threadsafe=True,
)
REFERENCE = Backend(name="reference", run=reference, validate=reference_validate)

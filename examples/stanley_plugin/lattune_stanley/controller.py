"""The Stanley law in closed loop along a recorded drive, and its backend.

At each recorded sample k the controller sees the car's offset d (left positive), heading
θ and steering angle δ, and the reference's heading θ_r and curvature κ_r at the
recorded arc length s_k. With the heading error ψ = θ − θ_r and the front axle's offset
e = d + L sin ψ it commands

    δ_c = −ψ − atan(k e / (k_soft + v)) − k_yaw (v tan(δ) / L − v κ_r),

the Stanley law (Hoffmann et al., 2007) with its yaw-rate damping, clipped to the steering
limit. The command reaches the wheels through a dead time and a first-order lag τ (the
settings' on the ideal plant, the plant's own on ``delay_lag``, with its rate limit as a
steering rate L·r), and the car moves as a kinematic bicycle at the rear axle with the
recorded speed. A trace's states are [d, θ, κ = tan(δ)/L, δ] at the samples, its inputs
the commands: a pure function of the drive, the simulation and the gains θ.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lattune_core.backends import Backend
from lattune_core.drive import DriveLog
from lattune_core.errors import ConfigError
from lattune_core.sim import Simulation, Stopped, Trace

from .settings import GAIN_NAMES, StanleySettings

StopCheck = Callable[[], bool] | None


@dataclass(frozen=True)
class Actuator:
    """The steering between the command and the wheels: dead time, lag τ, rate (rad/s)."""

    dead_time: float
    tau: float
    rate: float  # inf: not limited


def actuator_of(sim: Simulation, theta: np.ndarray) -> Actuator:
    """The settings' steering on the ideal plant; the plant's (θ's tuned part too) else."""
    settings: StanleySettings = sim.planner
    plant = sim.plant_for(theta)
    if plant.steer_bias:
        raise ConfigError("stanley reads the wheels' angle, not a report: leave steer_bias out")
    if plant.ideal:
        return Actuator(settings.steer_delay, settings.steer_tau, math.inf)
    return Actuator(plant.delay_s, plant.tau_s, plant.rate_limit * settings.wheelbase)


def reference_samples(drive: DriveLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """θ_r and κ_r at every sample, and θ_r halfway along each step, from the reference
    that applies at the sample (the step's start)."""
    theta_r, kappa_r = np.empty(drive.n_samples), np.empty(drive.n_samples)
    theta_mid = np.empty(drive.n_samples - 1)
    s_mid = 0.5 * (drive.s[1:] + drive.s[:-1])
    for j, ref in enumerate(drive.references):
        here = np.flatnonzero(drive.reference_index == j)
        theta_r[here], kappa_r[here], _ = ref.sample(drive.s[here])
        steps = here[here < drive.n_samples - 1]
        theta_mid[steps] = ref.sample(s_mid[steps])[0]
    return theta_r, kappa_r, theta_mid


def initial_steer(drive: DriveLog, settings: StanleySettings) -> float:
    """The recorded steering at the start if the drive has it, else atan(L κ₀)."""
    if drive.steer is not None:
        return float(drive.steer[0])
    return math.atan(settings.wheelbase * float(drive.kappa[0]))


def _delays(t: np.ndarray, dead_time: float) -> tuple[np.ndarray, np.ndarray]:
    """For each sample, the command issued ``dead_time`` earlier as (index j, fraction):
    commands j and j + 1 mixed linearly; j = −1 before the first (the initial steering)."""
    when = t - dead_time
    j = np.searchsorted(t, when, side="right") - 1
    inside = (j >= 0) & (j < len(t) - 1)
    frac = np.zeros(len(t))
    jj = j[inside]
    frac[inside] = (when[inside] - t[jj]) / (t[jj + 1] - t[jj])
    return j, frac


def stanley_loop(
    drive: DriveLog, settings: StanleySettings, gains: np.ndarray, actuator: Actuator
) -> tuple[np.ndarray, np.ndarray]:
    """The closed loop: states [d, θ, κ, δ] per sample (n×4) and the commands δ_c (n−1)."""
    k_gain, k_soft, k_yaw = (float(g) for g in gains)
    wheelbase, limit = settings.wheelbase, settings.max_steer
    theta_r, kappa_r, theta_mid = reference_samples(drive)
    t, v = drive.t.tolist(), drive.v.tolist()
    source, frac = _delays(drive.t, actuator.dead_time)
    n = drive.n_samples
    d, theta, steer = float(drive.d[0]), float(drive.theta[0]), initial_steer(drive, settings)
    steer0 = steer
    states = np.empty((n, 4))
    commands = np.empty(n - 1)
    states[0] = d, theta, math.tan(steer) / wheelbase, steer
    for k in range(n - 1):
        psi = math.remainder(theta - theta_r[k], math.tau)
        e = d + wheelbase * math.sin(psi)
        yaw_error = v[k] * (math.tan(steer) / wheelbase - kappa_r[k])
        command = -psi - math.atan(k_gain * e / (k_soft + v[k])) - k_yaw * yaw_error
        commands[k] = min(max(command, -limit), limit)
        j = source[k]
        if j < 0:
            applied = steer0
        else:
            later = commands[j + 1] if frac[k] > 0.0 else 0.0  # j = k: no later one yet
            applied = commands[j] + frac[k] * (later - commands[j])
        dt = t[k + 1] - t[k]
        decay = math.exp(-dt / actuator.tau) if actuator.tau else 0.0
        new = applied + (steer - applied) * decay
        reach = actuator.rate * dt
        new = min(max(new, steer - reach, -limit), steer + reach, limit)
        speed = 0.5 * (v[k] + v[k + 1])
        new_theta = theta + dt * speed * math.tan(0.5 * (steer + new)) / wheelbase
        d += dt * speed * math.sin(0.5 * (theta + new_theta) - theta_mid[k])
        theta, steer = new_theta, new
        states[k + 1] = d, theta, math.tan(steer) / wheelbase, steer
    return states, commands


def run(drive: DriveLog, sim: Simulation, theta: np.ndarray, should_stop: StopCheck) -> Trace:
    """One closed-loop run (the backend's ``run``): θ is the gains, then the plant's tuned
    parameters."""
    if should_stop is not None and should_stop():
        raise Stopped
    theta = np.asarray(theta, dtype=float)
    gains = theta[: len(GAIN_NAMES)]
    states, commands = stanley_loop(drive, sim.planner, gains, actuator_of(sim, theta))
    return Trace(states, commands, np.empty(0, dtype=int))


BACKEND = Backend(name="numpy", run=run)

"""Apollo's LQR in closed loop: the dynamic bicycle plant, the messages the controller
reads along a drive, and the NumPy reference run."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from lattune_core.components.apollo_lqr.loop import (
    at_samples,
    placed,
    prepare,
    reference_loop,
    reference_run,
    steering_plant,
)
from lattune_core.components.apollo_lqr.settings import LqrSettings
from lattune_core.drive import DriveLog
from lattune_core.plants import DynamicBicycle
from lattune_core.reference import ReferencePath


def arc_drive(
    duration: float = 6.0, v: float = 10.0, kappa: float = 0.0, d0: float = 0.5, rate: float = 10.0
) -> DriveLog:
    """A drive at constant speed along a path of constant curvature, starting off by d0."""
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    s = v * t
    path_s = np.linspace(0.0, s[-1] + 200.0, 400)
    path = ReferencePath(path_s, 0.3 + kappa * path_s, np.full_like(path_s, kappa))
    theta = path.sample(s)[0]
    return DriveLog(
        t=t,
        s=s,
        v=np.full_like(t, v),
        d=np.where(t == 0, d0, 0.0),
        theta=theta,
        kappa=np.full_like(t, kappa),
        references=(path,),
        reference_index=np.zeros(len(t), dtype=int),
    )


def test_the_bicycle_corners_as_its_steady_state_says() -> None:
    """Held δ at speed v: the yaw rate settles to v δ / (L + K v²) with the understeer
    gradient K = m (lr cr − lf cf) / (L cf cr); a front-heavy car understeers."""
    car = DynamicBicycle(
        cf=120000.0, cr=140000.0, mass_front=1200.0, mass_rear=800.0, wheelbase=2.8
    )
    v, delta = 15.0, 0.02
    xi = np.array([0.0, 0.0, 0.0, 0.0])
    for _ in range(3000):
        xi = car.step(xi, delta, delta, v, 0.0, 0.01)
    gradient = car.mass * (car.lr * car.cr - car.lf * car.cf) / (car.wheelbase * car.cf * car.cr)
    assert gradient > 0
    assert xi[3] == pytest.approx(v * delta / (car.wheelbase + gradient * v * v), rel=1e-9)


def test_the_bicycle_is_stable_at_walking_pace() -> None:
    """The tyres' 1/v makes the lateral modes stiff at low speed; the trapezoidal rule
    keeps a step of 10 ms stable there and the car turns as a kinematic bicycle."""
    car = steering_plant(LqrSettings())
    xi = np.zeros(4)
    for _ in range(500):
        xi = car.step(xi, 0.05, 0.05, 0.3, 0.0, 0.01)
    assert np.all(np.isfinite(xi))
    assert xi[3] == pytest.approx(0.3 * 0.05 / car.wheelbase, rel=1e-3)


def test_the_actuator_waits_then_lags() -> None:
    car = DynamicBicycle(1e5, 1e5, 1000.0, 1000.0, 2.8, dead_time=0.1, tau=0.2, max_steer=0.5)
    assert car.actuate(0.0, 0.1, 0.2) == pytest.approx(0.1 * (1 - math.exp(-1.0)), rel=1e-15)
    assert car.actuate(0.0, 3.0, 10.0) == 0.5


def test_the_shipped_cars_lag_rises_in_rise_time() -> None:
    """The MKZ's steering latency: 0.1 s dead time, 10–90 % in 0.17 s."""
    car = steering_plant(LqrSettings())
    assert car.dead_time == 0.1
    t10, t90 = -car.tau * math.log(0.9), -car.tau * math.log(0.1)
    assert t90 - t10 == pytest.approx(0.17, rel=1e-12)


def test_the_path_is_placed_in_the_plane_by_its_headings() -> None:
    """A circle of radius 50 m placed from θ_r(s): its points are 50 m from the centre."""
    s = np.linspace(0.0, 100.0, 201)
    path = ReferencePath(s, s / 50.0, np.full_like(s, 1 / 50.0))
    x, y = placed(path, np.linspace(-10.0, 100.0, 50))
    inside = np.linspace(-10.0, 100.0, 50) >= 0
    assert np.hypot(x[inside], y[inside] - 50.0) == pytest.approx(50.0, abs=1e-12)
    # before the start it goes on straight along the first heading
    assert y[0] == pytest.approx(0.0, abs=1e-12) and x[0] == pytest.approx(-10.0, abs=1e-12)


def test_the_controller_sees_the_plants_offset() -> None:
    """At the first tick the trajectory's point under the car is the path at the car's s,
    and the car sits d₀ to its left."""
    drive = arc_drive(kappa=0.01)
    inputs = prepare(drive, 0.01)
    traj = inputs.trajectory(0, 0.01)
    assert traj.relative_time[0] == pytest.approx(-0.1) and traj.relative_time[-1] == 8.0
    under = int(np.flatnonzero(traj.relative_time == 0.0)[0])
    assert traj.x[under] == inputs.base_x[0] and traj.theta[under] == drive.theta[0]


def test_the_loop_brings_the_car_onto_the_path() -> None:
    """From 0.5 m off a 100 m-radius arc at 10 m/s, the shipped conf's LQR steers the
    dynamic bicycle towards the path behind the MKZ's steering latency and settles 9 cm
    inside it (an LQR without integral action, its error at the centre of mass against
    the rear axle's path), steering at the arc's curvature."""
    drive = arc_drive(duration=12.0, kappa=0.01)
    states = reference_run(drive, LqrSettings())
    assert abs(states[0, 0]) == 0.5
    assert np.ptp(states[-20:, 0]) < 1e-3
    assert states[-1, 0] == pytest.approx(0.094, abs=0.005)
    assert states[-1, 2] == pytest.approx(0.01, rel=0.02)
    kinematic = math.atan(2.8448 * 0.01) * 16 / 8.20304748437 * 100
    assert states[-1, 3] == pytest.approx(kinematic, rel=0.1)


def test_a_run_is_a_pure_function_of_its_inputs() -> None:
    drive = arc_drive(duration=2.0, kappa=-0.02)
    settings = LqrSettings()
    first = reference_run(drive, settings)
    assert np.array_equal(first, reference_run(drive, settings))
    other = reference_run(drive, replace(settings, matrix_q=(0.2, 0.0, 1.0, 0.0)))
    assert not np.array_equal(first, other)


def test_the_gain_is_solved_per_speed_sample() -> None:
    """The controller reads the held recorded speed, and every step runs 150 iterations
    with the shipped conf (its stopping rule does not fire)."""
    drive = arc_drive(duration=1.0)
    settings = LqrSettings()
    inputs = prepare(drive, settings.ts)
    trace = reference_loop(drive, settings, None, inputs)
    assert np.all(trace.iterations == 150)
    assert np.all(inputs.v_ctrl == 10.0)
    states = at_samples(drive, trace, settings, inputs)
    assert states.shape == (drive.n_samples, 4)

"""Benchmark of the Autoware MPC component: ``python -m lattune_bench.suite --only autoware``.

Autoware's file as shipped (``qp_solver_type: "osqp"``, the steering limit and rate rows):
µs per control step (N = 50, ctrl_period 0.03 s) of the compiled Riccati kernel, with and
without the sensitivities of the default free weights (and of all 18, as the backend
carried them before it took only a tuning's free columns), beside its ``unconstraint_fast``
run, and of the NumPy reference with both QP solvers; then a 1 h drive's preparation,
run and Levenberg–Marquardt tune of the default free weights from Autoware's defaults
(lattune's ``lm`` through the registered component, the fast backend's exact Jacobian).
The drives are a winding town road at 8 to 11 m/s; the 1 h drive's recording is the
kernel with planted weights plus white sensor noise (the NumPy reference would take the
better part of an hour to make it).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from lattune_bench.samples import speed_profile
from lattune_bench.samples_autoware import PLANTED_AUTOWARE_WEIGHTS
from lattune_core.components.autoware_mpc.kernels import (
    kernel_inputs,
    kernel_run,
    kernel_sensitivities,
)
from lattune_core.components.autoware_mpc.port import (
    DEFAULT_FREE,
    PARAMETER_NAMES,
    PARAMETERS,
    DelayLagPlant,
    MpcSettings,
    reference_run,
)
from lattune_core.drive import DriveLog
from lattune_core.io import drive_from_arrays
from lattune_core.problem import TuningProblem
from lattune_core.reference import ReferencePath
from lattune_core.tuning import tune

SETTINGS = MpcSettings()  # lateral_controller_defaults.param.yaml's settings: osqp
UNCONSTRAINED = MpcSettings(qp_solver_type="unconstraint_fast")
DEFAULTS = {p.name: p.default for p in PARAMETERS}
NOISE = (0.02, 0.001, 2e-4)  # m, rad, 1/m: white on the recorded d, θ, κ


def town_drive(duration_s: float, rate_hz: float = 10.0) -> DriveLog:
    """κ_r(s) = 0.02 sin(2π s / 400 m) (radii down to 50 m), speed 8 ↔ 11 m/s, 0.3 m off."""
    t = np.arange(round(duration_s * rate_hz) + 1) / rate_hz
    minutes = range(int(t[-1] // 60) + 1)
    changes = [(60.0 * k + 5.0, 8.0, 11.0 if k % 2 == 0 else 8.0) for k in minutes]
    v = speed_profile(t, 8.0, changes)
    s = np.concatenate([[0.0], np.cumsum(np.diff(t) * (v[1:] + v[:-1]) / 2)])
    grid = np.arange(0.0, s[-1] + 200.0, 1.0)
    kappa = 0.02 * np.sin(2 * np.pi * grid / 400.0)
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]))])
    road = ReferencePath(s=grid, theta=theta, kappa=kappa)
    theta_r, kappa_r, _ = road.sample(s)
    d = np.zeros_like(t)
    d[0] = 0.3
    return drive_from_arrays(t, s, v, d, theta_r, kappa_r, road)


def recorded(drive: DriveLog, seed: int = 3) -> DriveLog:
    """``drive`` as the kernel with the planted weights drives it, with white sensor noise."""
    states, _, failure = kernel_run(
        drive, kernel_inputs(drive, SETTINGS, DelayLagPlant()), PLANTED_AUTOWARE_WEIGHTS
    )
    if failure is not None:
        raise RuntimeError(f"bench drive: {failure}")
    rng = np.random.default_rng(seed)
    noisy = states + rng.standard_normal(states.shape) * np.asarray(NOISE)
    noisy[0] = states[0]
    return drive_from_arrays(drive.t, drive.s, drive.v, *noisy.T, drive.references[0])


def fit(drive: DriveLog, max_iter: int | None = None) -> dict[str, Any]:
    """lattune's ``lm`` of the default free weights from Autoware's defaults, through the
    component seam (the fast backend's exact Jacobian), as ``--component autoware_mpc`` runs it."""
    problem = TuningProblem(drive, SETTINGS, component="autoware_mpc")
    planted = np.array([PLANTED_AUTOWARE_WEIGHTS[n] for n in PARAMETER_NAMES])
    result = tune(problem, method="lm", max_iter=max_iter, explain=False)
    return {
        "tune_s": result.wall_s,
        "nfev": result.nfev,
        "njev": result.njev,
        "cost_start": result.cost_initial,
        "cost_tuned": result.cost_final,
        "cost_planted": problem.evaluate(planted)[0].cost,
    }


def _times(fn: Callable[[], object], repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def _median(fn: Callable[[], object], repeats: int) -> float:
    return statistics.median(_times(fn, repeats))


def bench_autoware(quick: bool) -> dict[str, Any]:
    """The figures (see the module's docstring); ``quick``: a 10 min drive instead of 1 h."""
    plant = DelayLagPlant()
    short = town_drive(20.0)
    medium = town_drive(600.0)
    inputs = kernel_inputs(medium, SETTINGS, plant)
    steps = len(inputs.ref.dt)
    free = list(DEFAULT_FREE)
    kernel_sensitivities(short, kernel_inputs(short, SETTINGS, plant), DEFAULTS, free)  # compile
    repeats = 3 if quick else 7
    out: dict[str, Any] = {"horizon": SETTINGS.horizon, "ctrl_period_s": SETTINGS.ctrl_period}
    # the best of the repeats too: on a shared machine the median carries the others' load
    runs = _times(lambda: kernel_run(medium, inputs, DEFAULTS), repeats)
    out["kernel_us_per_step"] = 1e6 * statistics.median(runs) / steps
    out["kernel_us_per_step_best"] = 1e6 * min(runs) / steps
    free_inputs = kernel_inputs(medium, UNCONSTRAINED, plant)
    runs = _times(lambda: kernel_run(medium, free_inputs, DEFAULTS), repeats)
    out["kernel_unconstrained_us_per_step"] = 1e6 * statistics.median(runs) / steps
    out["kernel_unconstrained_us_per_step_best"] = 1e6 * min(runs) / steps
    runs = _times(lambda: kernel_sensitivities(medium, inputs, DEFAULTS, free), repeats)
    out["kernel_sensitivities_us_per_step"] = 1e6 * statistics.median(runs) / steps
    out["kernel_sensitivities_us_per_step_best"] = 1e6 * min(runs) / steps
    # every weight's tangent, held ones too: what the backend carried before it took only
    # a tuning's free columns
    every = list(PARAMETER_NAMES)
    runs = _times(lambda: kernel_sensitivities(medium, inputs, DEFAULTS, every), repeats)
    out["kernel_sensitivities_all_us_per_step"] = 1e6 * statistics.median(runs) / steps
    out["kernel_sensitivities_all_us_per_step_best"] = 1e6 * min(runs) / steps
    out["sensitivity_weights"] = free
    short_steps = len(kernel_inputs(short, SETTINGS, plant).ref.dt)
    for solver in ("unconstraint_fast", "osqp"):
        settings = MpcSettings(qp_solver_type=solver)
        seconds = _median(lambda s=settings: reference_run(short, s, DEFAULTS, plant), 1)
        out[f"reference_{solver}_us_per_step"] = 1e6 * seconds / short_steps
    hour = 600.0 if quick else 3600.0
    start = time.perf_counter()
    drive = recorded(town_drive(hour))
    out["long_drive_s"] = hour
    out["long_make_s"] = time.perf_counter() - start
    start = time.perf_counter()
    long_inputs = kernel_inputs(drive, SETTINGS, plant)
    out["long_prepare_s"] = time.perf_counter() - start
    out["long_run_s"] = _median(lambda: kernel_run(drive, long_inputs, DEFAULTS), 3)
    out["long_sensitivities_s"] = _median(
        lambda: kernel_sensitivities(drive, long_inputs, DEFAULTS, free), 1
    )
    out["long_tune"] = fit(drive)
    return out


def report_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    a = r["autoware"]
    tune = a["long_tune"]
    seconds = a["long_drive_s"]  # 1 h, or 10 min with --quick
    length = f"{seconds / 3600:g} h" if seconds >= 3600 else f"{seconds / 60:g} min"
    return [
        (f"Autoware MPC kernel (N = {a['horizon']}, osqp): µs per control step, run / with "
         f"{len(a['sensitivity_weights'])} sensitivities / unconstraint_fast's run, median (best)",
         f"{a['kernel_us_per_step']:.1f} ({a['kernel_us_per_step_best']:.1f}) / "
         f"{a['kernel_sensitivities_us_per_step']:.1f} "
         f"({a['kernel_sensitivities_us_per_step_best']:.1f}) / "
         f"{a['kernel_unconstrained_us_per_step']:.1f} "
         f"({a['kernel_unconstrained_us_per_step_best']:.1f})"),
        (f"Autoware MPC kernel with sensitivities: µs per control step, the "
         f"{len(a['sensitivity_weights'])} free weights' tangents / all "
         f"{len(PARAMETER_NAMES)}, median (best)",
         f"{a['kernel_sensitivities_us_per_step']:.1f} "
         f"({a['kernel_sensitivities_us_per_step_best']:.1f}) / "
         f"{a['kernel_sensitivities_all_us_per_step']:.1f} "
         f"({a['kernel_sensitivities_all_us_per_step_best']:.1f})"),
        ("Autoware MPC NumPy reference: µs per control step, unconstraint_fast / osqp",
         f"{a['reference_unconstraint_fast_us_per_step']:.0f} / "
         f"{a['reference_osqp_us_per_step']:.0f}"),
        (f"Autoware MPC, {length} drive: prepare, run, run with sensitivities",
         f"{a['long_prepare_s']:.1f} s, {a['long_run_s']:.1f} s, "
         f"{a['long_sensitivities_s']:.1f} s"),
        (f"Autoware MPC, {length} drive: lm tune of the default free weights from the "
         "defaults (cost start → tuned, planted)",
         f"{tune['tune_s']:.0f} s, {tune['nfev']} runs, {tune['njev']} Jacobians: "
         f"{tune['cost_start']:.4g} → "
         f"{tune['cost_tuned']:.4g} ({tune['cost_planted']:.4g})"),
    ]  # fmt: skip

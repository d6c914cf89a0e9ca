"""µs per control step of the Autoware MPC's fast backend, osqp beside unconstraint_fast.

``python scripts/bench_autoware_qp.py [--seconds S] [--repeats R] [--json FILE]``

Drives of ``S`` s at N = 50, ctrl_period 0.03 s, Autoware's sample vehicle: the bench's
winding town road (``lattune_bench.autoware``, 8 to 11 m/s, radii down to 50 m) at
Autoware's default weights, where the steering limit and rate rows of ``osqp`` never bind;
and a slalom of 15 m arcs at 10 m/s (κ ±0.08 1/m, the steering swinging ±0.22 rad every
1.5 s), at the default weights (rows held on about 40 % of the steps) and at stiff ones
(on every step, up to 40 rows). For each, the compiled loop with each solver, with and
without the sensitivities of the default free weights: the median of the repeats and the
best (on a shared machine the median carries the others' load), the share of steps whose
solution holds a row and the extra µs per such step; and the NumPy reference with OSQP
itself on the first 10 s, for scale. The load average is printed beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from typing import Any

import numpy as np

from lattune_bench.autoware import town_drive
from lattune_core.components.autoware_mpc.kernels import (
    held_rows,
    kernel_inputs,
    kernel_loop,
    kernel_sensitivities,
)
from lattune_core.components.autoware_mpc.port import (
    DEFAULT_FREE,
    PARAMETERS,
    DelayLagPlant,
    MpcSettings,
    reference_loop,
)
from lattune_core.io import drive_from_arrays
from lattune_core.reference import ReferencePath

DEFAULTS = {p.name: p.default for p in PARAMETERS}
STIFF = {**DEFAULTS, "lat_error": 100.0, "heading_error": 5.0, "steering_input_squared_vel": 0.05}


def slalom(seconds: float, speed: float = 10.0, amplitude: float = 0.08, length: float = 30.0):
    """Arcs of κ = ±``amplitude`` in turn, ``length`` / 2 m each, driven at ``speed`` on them."""
    t = 0.1 * np.arange(round(seconds / 0.1) + 1)
    s = speed * t
    grid = np.arange(0.0, s[-1] + 100.0, 0.25)
    kappa = amplitude * np.sign(np.sin(2 * np.pi * grid / length))
    theta = np.concatenate([[0.0], np.cumsum(0.125 * (kappa[1:] + kappa[:-1]))])
    road = ReferencePath(s=grid, theta=theta, kappa=kappa)
    theta_r, kappa_r, _ = road.sample(s)
    zero = np.zeros_like(t)
    return drive_from_arrays(t, s, np.full_like(t, speed), zero, theta_r, kappa_r, road)


def case(drive, weights: dict[str, float], repeats: int) -> dict[str, Any]:
    """The figures of one drive; the two solvers' runs alternate, so that a change in the
    machine's load falls on both."""
    plant = DelayLagPlant()
    free = list(DEFAULT_FREE)
    solvers = ("unconstraint_fast", "osqp")
    inputs = {s: kernel_inputs(drive, MpcSettings(qp_solver_type=s), plant) for s in solvers}
    runs: dict[str, list[float]] = {}
    for s in solvers:
        kernel_sensitivities(drive, inputs[s], weights, free)  # compiled and warm
    for _ in range(repeats):
        for s in solvers:
            for key, run in (
                (s, lambda i=inputs[s]: kernel_loop(i, weights)),
                (
                    f"{s}_sensitivities",
                    lambda i=inputs[s]: kernel_sensitivities(drive, i, weights, free),
                ),
            ):
                start = time.perf_counter()
                run()
                runs.setdefault(key, []).append(time.perf_counter() - start)
    steps = len(inputs["osqp"].ref.dt)
    out: dict[str, Any] = {}
    for key, seconds in runs.items():
        out[f"{key}_us_per_step"] = 1e6 * statistics.median(seconds) / steps
        out[f"{key}_us_per_step_best"] = 1e6 * min(seconds) / steps
    rows = held_rows(inputs["osqp"], weights)
    out["steps"] = steps
    out["steps_holding_a_row"] = int(np.count_nonzero(rows))
    out["rows_held_most"] = int(rows.max())
    extra = out["osqp_us_per_step_best"] - out["unconstraint_fast_us_per_step_best"]
    held = out["steps_holding_a_row"]
    out["extra_us_per_step_holding_a_row_best"] = extra * out["steps"] / held if held else None
    cut = int(np.searchsorted(drive.t, 10.0)) + 1
    short = drive_from_arrays(
        drive.t[:cut],
        drive.s[:cut],
        drive.v[:cut],
        drive.d[:cut],
        drive.theta[:cut],
        drive.kappa[:cut],
        drive.references[0],
    )  # the first 10 s, for the NumPy reference
    start = time.perf_counter()
    trace = reference_loop(short, MpcSettings(), weights, plant)
    out["reference_osqp_us_per_step"] = 1e6 * (time.perf_counter() - start) / len(trace.commands)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args()
    cases = {
        "town, defaults": (town_drive(args.seconds), DEFAULTS),
        "slalom, defaults": (slalom(args.seconds), DEFAULTS),
        "slalom, stiff": (slalom(args.seconds), STIFF),
    }
    result: dict[str, Any] = {"horizon": MpcSettings().horizon, "drive_s": args.seconds}
    for name, (drive, weights) in cases.items():
        result[name] = case(drive, weights, args.repeats)
    result["load_average"] = os.getloadavg()
    for name in cases:
        r = result[name]
        extra = r["extra_us_per_step_holding_a_row_best"]
        print(
            f"{name}: µs/step, median (best): "
            f"unconstraint_fast {r['unconstraint_fast_us_per_step']:.1f} "
            f"({r['unconstraint_fast_us_per_step_best']:.1f}), "
            f"osqp {r['osqp_us_per_step']:.1f} ({r['osqp_us_per_step_best']:.1f}); "
            f"with sensitivities {r['unconstraint_fast_sensitivities_us_per_step']:.1f} "
            f"({r['unconstraint_fast_sensitivities_us_per_step_best']:.1f}) / "
            f"{r['osqp_sensitivities_us_per_step']:.1f} "
            f"({r['osqp_sensitivities_us_per_step_best']:.1f}); "
            f"{r['steps_holding_a_row']} of {r['steps']} steps hold a row (up to "
            f"{r['rows_held_most']})"
            + (f", +{extra:.1f} µs each; " if extra is not None else "; ")
            + f"NumPy reference with OSQP {r['reference_osqp_us_per_step']:.0f}"
        )
    print(f"load average {result['load_average']}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as stream:
            json.dump(result, stream, indent=2)


if __name__ == "__main__":
    main()

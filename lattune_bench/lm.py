"""lm's footprint (``--only lm``): what one Jacobian costs to ship, lm on Dask, its peak memory.

- bytes per drive per Jacobian: a drive's result as a worker pickles it, with the residuals
  and the Jacobian (n·4 and n·4×P floats) or with the normal equations (JᵀJ, Jᵀr, rows);
- lm on a ``local:2`` Dask cluster against the serial lm on the test track, both from the
  normal equations: costs, the largest relative difference of the weights (target ≤ 1e-9),
  closed-loop runs and walls;
- the peak resident memory of a one-hour drive's lm tuning (target ≤ 300 MB), alone and with
  the diagnosis that ``tune`` and the CLI make after it (its batch of runs), in a fresh
  process (its VmHWM: getrusage's peak would include the benchmark's own, inherited through
  fork and exec), with the memory before the drive was made for comparison.
"""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
from typing import Any

import numpy as np

from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.drive import DriveLog
from lattune_core.evaluate.evaluator import JACOBIAN, NORMAL, SerialEvaluator

TARGETS = {"dask_lm_rel_weights": 1e-9, "hour_lm_peak_mb": 300.0}

# One hour of the test track driven lap after lap, tuned by lm (serial, the fast backend).
_MEMORY_CHILD = r"""
import json, re, sys
from lattune_core import TuningProblem, tune
from lattune_bench.suite import SAMPLES, repeat_drive
from lattune_core.io import load_drive_log

def peak_mb() -> float:
    # VmHWM, not getrusage's ru_maxrss: Linux carries that over exec from the parent's fork
    status = open("/proc/self/status").read()
    return int(re.search(r"VmHWM:\s+(\d+) kB", status).group(1)) / 1024

lap = load_drive_log(SAMPLES / "test_track.mcap")
before = peak_mb()
drive = repeat_drive(lap, max(1, round(3600.0 / (lap.t[-1] - lap.t[0]))))
explain = sys.argv[2] == "explain"
result = tune(TuningProblem(drive), "lm", {"max_nfev": int(sys.argv[1])}, explain=explain)
print(json.dumps({"samples": drive.n_samples, "hours": (drive.t[-1] - drive.t[0]) / 3600,
                  "before_mb": before, "peak_mb": peak_mb(), "evaluations": result.nfev,
                  "wall_s": result.wall_s}))
"""


def bytes_per_jacobian(drive: DriveLog) -> dict[str, Any]:
    """One drive's result at p₀ as it crosses the network, with r and J or with JᵀJ, Jᵀr."""
    evaluator = SerialEvaluator()
    evaluator.prepare([drive], PlannerSettings(), "fast")
    full = evaluator.evaluate(P0, want=JACOBIAN)[0].per_drive[0]
    lean = evaluator.evaluate(P0, want=NORMAL)[0].per_drive[0]
    return {
        "samples": drive.n_samples,
        "residuals_jacobian_bytes": len(pickle.dumps(full)),
        "normal_equations_bytes": len(pickle.dumps(lean)),
        "residuals_jacobian_floats": full.residuals.size + full.jacobian.size,
        "normal_equations_floats": lean.normal.jtj.size + lean.normal.jtr.size + 1,
    }


def dask_lm(drive: DriveLog) -> dict[str, Any]:
    """lm on ``local:2`` against the serial lm, on the same drive: one path, the same weights."""
    from lattune_core.evaluate.cluster import DaskEvaluator
    from lattune_core.problem import TuningProblem
    from lattune_core.tuning import tune

    serial = tune(TuningProblem(drive), "lm", evaluator=SerialEvaluator(), explain=False)
    with DaskEvaluator("local:2") as evaluator:
        dask = tune(TuningProblem(drive), "lm", evaluator=evaluator, explain=False)
    return {
        "serial_cost": serial.cost_final,
        "dask_cost": dask.cost_final,
        "dask_lm_rel_cost": abs(dask.cost_final - serial.cost_final) / serial.cost_final,
        "dask_lm_rel_weights": float(np.max(np.abs(dask.weights / serial.weights - 1.0))),
        "serial_evaluations": serial.nfev,
        "dask_evaluations": dask.nfev,
        "serial_wall_s": serial.wall_s,
        "dask_wall_s": dask.wall_s,
        "dask_normal_equations": bool(dask.extra.get("normal_equations")),
    }


def hour_lm_memory(max_nfev: int, explain: bool) -> dict[str, Any]:
    """The peak of the tuning alone, or with the diagnosis that tune() and the CLI add."""
    proc = subprocess.run(
        [sys.executable, "-c", _MEMORY_CHILD, str(max_nfev), "explain" if explain else "bare"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_lm(test_track: DriveLog, quick: bool) -> dict[str, Any]:
    from lattune_bench.suite import repeat_drive

    hour = repeat_drive(test_track, round(3600.0 / (test_track.t[-1] - test_track.t[0])))
    return {
        "targets": TARGETS,
        "bytes": {"test_track": bytes_per_jacobian(test_track), "hour": bytes_per_jacobian(hour)},
        "dask": dask_lm(test_track),
        "memory": hour_lm_memory(10 if quick else 100, explain=False),
        "memory_explained": hour_lm_memory(10 if quick else 100, explain=True),
    }


def report_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    """The section's figures as (measure, value) rows, each with its target."""
    s = r["lm"]
    t, d, m, e = s["targets"], s["dask"], s["memory"], s["memory_explained"]
    rows = [
        (f"bytes per drive per Jacobian ({b['samples']} samples): r and ∂r/∂p, normal equations",
         f"{b['residuals_jacobian_bytes']:,} B, {b['normal_equations_bytes']:,} B "
         f"({b['residuals_jacobian_floats']:,} and {b['normal_equations_floats']} floats)")
        for b in s["bytes"].values()
    ]  # fmt: skip
    return [
        *rows,
        ("lm on Dask local:2 vs serial lm on test_track: cost, weights' largest relative "
         "difference (target), runs",
         f"{d['dask_cost']:.10g} vs {d['serial_cost']:.10g}, {d['dask_lm_rel_weights']:.1e} "
         f"(≤ {t['dask_lm_rel_weights']:.0e}), {d['dask_evaluations']} vs "
         f"{d['serial_evaluations']}; wall {d['dask_wall_s']:.1f} s vs "
         f"{d['serial_wall_s']:.1f} s"),
        (f"lm on a {m['hours']:.2f} h drive ({m['samples']} samples, {m['evaluations']} "
         "runs): peak RSS (target), with the diagnosis after it, before the drive",
         f"{m['peak_mb']:.0f} MB (≤ {t['hour_lm_peak_mb']:.0f} MB), {e['peak_mb']:.0f} MB, "
         f"{m['before_mb']:.0f} MB"),
    ]  # fmt: skip

"""Benchmark of Apollo's LQR through the engine: ``python -m lattune_bench.suite --only apollo``.

What a tuner's evaluation costs when the evaluator hands the kernel the free columns
(``Want.columns``): a :class:`~lattune_core.evaluate.evaluator.SerialEvaluator` on the
sweep drive evaluates at the shipped conf the cost alone, the normal equations lm asks
for (JᵀJ, Jᵀr) with the sensitivities of the default free set only, and those of all 16
parameters (what every evaluation paid before). CPU seconds of this process (the kernel
runs on one thread; on a shared machine wall time counts the other jobs' turns), medians
of the repeats, the three taken in turn.

The drive (:func:`sweep_drive`) weaves along a winding road (κ_r = 0.01 cos(s / 40 m))
while the speed sweeps 2 → 22 m/s and back every two minutes, across every knot of the
shipped conf's gain schedulers and below the 3 m/s switch speed (the lead-lag).
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from lattune_core.drive import DriveLog
from lattune_core.evaluate.evaluator import COST, NORMAL, SerialEvaluator
from lattune_core.problem import TuningProblem
from lattune_core.reference import ReferencePath


def sweep_drive(minutes: float, rate_hz: float) -> DriveLog:
    """The bench's drive (module docstring), 0.3 m off the road at the start."""
    t = np.arange(round(minutes * 60 * rate_hz) + 1) / rate_hz
    v = 2.0 + 10.0 * (1.0 - np.cos(2 * np.pi * t / 120.0))
    s = np.concatenate([[0.0], np.cumsum(np.diff(t) * (v[1:] + v[:-1]) / 2)])
    grid = np.arange(0.0, s[-1] + 300.0, 1.0)
    kappa = 0.01 * np.cos(grid / 40.0)
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]))])
    road = ReferencePath(s=grid, theta=theta, kappa=kappa)
    theta_r, kappa_r, _ = road.sample(s)
    d = np.where(t == 0, 0.3, 0.0)
    return DriveLog(t, s, v, d, theta_r, kappa_r, (road,), np.zeros(len(t), dtype=int))


def _interleaved(works: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median CPU seconds of each work, run in turn ``repeats`` times (so that a drift of
    the machine's load falls on all alike)."""
    seconds: dict[str, list[float]] = {key: [] for key in works}
    for _ in range(repeats):
        for key, work in works.items():
            start = time.process_time()
            work()
            seconds[key].append(time.process_time() - start)
    return {key: statistics.median(values) for key, values in seconds.items()}


def _evaluations(minutes: float, rate_hz: float, repeats: int) -> dict[str, Any]:
    problem = TuningProblem(sweep_drive(minutes, rate_hz), component="apollo_lqr", backend="fast")
    free = tuple(int(i) for i in np.flatnonzero(problem.free_mask))
    evaluator = SerialEvaluator()
    evaluator.prepare(problem.drives, problem.simulation, problem.backend)
    p0 = problem.bounds.p0
    wants = {"cost_s": COST, "normal_free_s": dataclasses.replace(NORMAL, columns=free),
             "normal_all_s": NORMAL}  # fmt: skip
    for want in wants.values():  # compile, or load numba's cache
        evaluator.evaluate(p0, want=want)
    out: dict[str, Any] = {"minutes": minutes, "recorded_rate_hz": rate_hz,
                           "free": len(free), "parameters": len(p0)}  # fmt: skip
    out |= _interleaved(
        {key: lambda want=want: evaluator.evaluate(p0, want=want) for key, want in wants.items()},
        repeats,
    )
    (lean,) = evaluator.evaluate(p0, want=wants["normal_free_s"])
    (full,) = evaluator.evaluate(p0, want=NORMAL)
    block = np.ix_(free, free)
    out["normal_free_rel_diff"] = float(
        np.abs(lean.normal.jtj[block] - full.normal.jtj[block]).max()
        / np.abs(full.normal.jtj).max()
    )
    out["free_over_all"] = out["normal_free_s"] / out["normal_all_s"]
    out["free_over_cost"] = out["normal_free_s"] / out["cost_s"]
    return out


def bench_apollo(quick: bool) -> dict[str, Any]:
    """The cost, and the normal equations with the free or with every column (module
    docstring), on sweep drives recorded at 10 Hz and at 100 Hz (an Apollo record at the
    controller's rate: a Riccati solve at nearly every step), 10 minutes (2 with ``quick``)."""
    minutes, repeats = (2.0, 3) if quick else (10.0, 5)
    return {f"{rate:g}_hz": _evaluations(minutes, rate, repeats) for rate in (10.0, 100.0)}


def report_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    rows = []
    for a in r["apollo"].values():
        rows.append((
            f"Apollo LQR, {a['minutes']:g} min drive at {a['recorded_rate_hz']:g} Hz through "
            f"the evaluator: cost, normal equations of the {a['free']} free / all "
            f"{a['parameters']} parameters (CPU s)",
            f"{a['cost_s']:.3f}, {a['normal_free_s']:.3f} / {a['normal_all_s']:.3f} "
            f"(free {a['free_over_all']:.2f}× all, {a['free_over_cost']:.2f}× a run)",
        ))  # fmt: skip
    return rows

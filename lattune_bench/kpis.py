"""What the KPIs and limits cost (``python -m lattune_bench.suite --only kpis``).

A result's KPIs are computed once per drive and once pooled, after the tuning, from the
start and tuned runs it already has (:func:`lattune_core.campaign.run_campaign`); they add no
closed-loop run. Measured on the test track and on one hour of it driven lap after lap
(fast backend, numba compiled first; medians, each KPI report timed in turn with the run
it is compared with, so both see the same machine load):

- one KPI report (recording, start and tuned rows, changes) against one closed-loop run;
- the KPIs a one-drive ``--batch`` makes (:func:`lattune_core.explain.kpis.drive_reports`: the
  drive's, which is also the pooled) against that tuning's wall (lm from p₀ to its own
  stop, explained), the share the target is about;
- a tuning within a limit against the same tuning without it, in closed-loop runs (the
  target: at most 3×), the limit 90 % of what the unlimited tuning reaches so that it
  binds: lm on the test track within ``lateral_error_p95``, and lm of Autoware's MPC on its
  40 s example bag (``scripts/make_autoware_sample.py``, Autoware's shipped parameter file,
  as the README tunes it) within ``steering_rate_max``.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from lattune_bench.samples_autoware import write_autoware_sample
from lattune_bench.suite import SAMPLES, SETTINGS, interleaved_medians, repeat_drive
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import P0
from lattune_core.config import config_from_dict
from lattune_core.drive import DriveLog
from lattune_core.explain.kpis import drive_reports, kpi_report
from lattune_core.io import load, load_drive_log
from lattune_core.limits import Limit
from lattune_core.problem import TuningProblem
from lattune_core.tuning import tune

TARGETS = {"kpis_over_tuning": 0.05, "limited_over_unlimited_runs": 3.0}
SHARE = 0.9  # a limit's share of its KPI after the unlimited tuning


def per_run(drive: DriveLog, repeats: int) -> dict[str, Any]:
    """One KPI report against one closed-loop run on ``drive``."""
    start = closed_loop(drive, SETTINGS, P0, backend="fast")
    tuned = closed_loop(drive, SETTINGS, P0 * np.array([3.0, 1, 1, 1, 1]), backend="fast")
    medians = interleaved_medians(
        {
            "run": lambda: closed_loop(drive, SETTINGS, P0, backend="fast"),
            "kpis": lambda: kpi_report([drive], [start], [tuned], "paper_mpc"),
        },
        repeats,
    )
    return {
        "samples": drive.n_samples,
        "run_s": medians["run"],
        "kpis_s": medians["kpis"],
        "kpis_over_run": medians["kpis"] / medians["run"],
    }


def per_tuning(drive: DriveLog, repeats: int) -> dict[str, Any]:
    """The KPIs of a one-drive ``--batch`` against the wall of that tuning (lm, explained),
    the median of ``repeats`` tunings."""
    walls, kpis, nfev = [], [], 0
    for _ in range(repeats):
        begin = time.perf_counter()
        result = tune(TuningProblem(drive, backend="fast"), "lm")
        walls.append(time.perf_counter() - begin)
        nfev = result.nfev
        begin = time.perf_counter()
        drive_reports([drive], result.runs_initial, result.runs_final, "paper_mpc")
        kpis.append(time.perf_counter() - begin)
    wall, spent = float(np.median(walls)), float(np.median(kpis))
    return {"tuning_s": wall, "nfev": nfev, "kpis_s": spent, "kpis_over_tuning": spent / wall}


def limited(problem: TuningProblem, name: str) -> dict[str, Any]:
    """lm without and within a limit on KPI ``name`` at :data:`SHARE` of what the unlimited
    tuning reaches: closed-loop runs, rounds, wall, J and the limit's report."""
    begin = time.perf_counter()
    free = tune(problem, "lm", explain=False)
    free_s = time.perf_counter() - begin
    drives, component = list(problem.drives), problem.component
    reached = kpi_report(drives, free.runs_initial, free.runs_final, component)
    limit = Limit(name, SHARE * float(reached.tuned.values[name]))
    begin = time.perf_counter()
    within = tune(dataclasses.replace(problem, limits=(limit,)), "lm", explain=False)
    within_s = time.perf_counter() - begin
    return {
        "component": component,
        "limit": {"name": limit.name, "value": limit.value},
        "unlimited": {"nfev": free.nfev, "wall_s": free_s, "cost": free.cost_final},
        "limited": {
            "nfev": within.nfev,
            "wall_s": within_s,
            "cost": within.cost_final,
            "status": within.status.name.lower(),
            "rounds": within.extra["limit_rounds"],
            "report": within.extra["limits"][name],
        },
        "limited_over_unlimited_runs": within.nfev / free.nfev,
    }


def autoware_problem(folder: Path) -> TuningProblem:
    """Autoware's MPC on its 40 s example bag, written into ``folder``, from the shipped
    parameter file (its settings and start weights), as the README's example tunes it."""
    bag = write_autoware_sample(folder)
    params = SAMPLES / "autoware" / "lateral_controller_defaults.param.yaml"
    with warnings.catch_warnings():  # the file's keys a re-simulation ignores, by name
        warnings.simplefilter("ignore")
        config = config_from_dict({"component": "autoware_mpc", "params": str(params)})
        return config.problem(tuple(load(bag.parent)))


def bench_kpis(quick: bool) -> dict[str, Any]:
    """The figures (see the module's docstring); ``quick``: fewer repeats."""
    repeats = 7 if quick else 21
    lap = load_drive_log(SAMPLES / "test_track.mcap")
    hour = repeat_drive(lap, max(1, round(3600.0 / lap.duration_s)))
    closed_loop(lap, SETTINGS, P0, backend="fast")  # numba's compilation, before any timing
    out = {
        "targets": TARGETS,
        "test_track": per_run(lap, repeats),
        "hour": per_run(hour, max(3, repeats // 7)),
        "tuning": per_tuning(lap, 3),
        "limits": limited(TuningProblem(lap, backend="fast"), "lateral_error_p95"),
    }
    with tempfile.TemporaryDirectory() as folder:
        out["limits_autoware"] = limited(autoware_problem(Path(folder)), "steering_rate_max")
    return out


def limit_row(limits: dict[str, Any], where: str) -> tuple[str, str]:
    within, free, limit = limits["limited"], limits["unlimited"], limits["limit"]
    report, rounds = within["report"], len(within["rounds"])
    return (
        f"lm within {limit['name']} ≤ {limit['value']:.4g} {report['unit']} vs without, "
        f"{where}: closed-loop runs (target)",
        f"{within['nfev']} vs {free['nfev']}, {limits['limited_over_unlimited_runs']:.2f}× "
        f"(≤ {TARGETS['limited_over_unlimited_runs']:g}×); {rounds} "
        f"round{'s' if rounds != 1 else ''}, {within['wall_s']:.1f} s vs {free['wall_s']:.1f} s; "
        f"J {free['cost']:.5g} → {within['cost']:.5g}; tuned {limit['name']} "
        f"{report['value']:.4g} {report['unit']}",
    )


def report_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    """The section's figures as (measure, value) rows, each with its target."""
    k = r["kpis"]
    lap, hour, tuning = k["test_track"], k["hour"], k["tuning"]
    return [
        (f"one KPI report vs one closed-loop run, test track ({lap['samples']} samples)",
         f"{1e3 * lap['kpis_s']:.2f} ms vs {1e3 * lap['run_s']:.2f} ms "
         f"({100 * lap['kpis_over_run']:.0f} %)"),
        (f"one KPI report vs one closed-loop run, 1 h ({hour['samples']} samples)",
         f"{1e3 * hour['kpis_s']:.1f} ms vs {1e3 * hour['run_s']:.1f} ms "
         f"({100 * hour['kpis_over_run']:.0f} %)"),
        (f"a --batch's KPIs vs its lm tuning, test track ({tuning['nfev']} runs): share "
         "(target)",
         f"{1e3 * tuning['kpis_s']:.1f} ms of {tuning['tuning_s']:.2f} s, "
         f"{100 * tuning['kpis_over_tuning']:.2f} % (≤ {100 * TARGETS['kpis_over_tuning']:.0f} %)"),
        limit_row(k["limits"], "test track"),
        limit_row(k["limits_autoware"], "Autoware's MPC, 40 s example"),
    ]  # fmt: skip

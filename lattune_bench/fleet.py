"""The fleet benchmark: one evaluation of a generated campaign, serial, threaded and on Dask.

``fleet`` in ``python -m lattune_bench.suite``; alone: ``python -m lattune_bench.fleet
[--quick] [--json FILE]`` (or ``python -m lattune_bench.suite --only fleet``). A generated
campaign of 200 drives of 60 s, each on its own random road, is evaluated at p₀: in this
thread, on a thread per CPU, and on a ``local:2`` Dask cluster (drives scattered once;
the time is per iteration after that). An evaluation brings back the costs only, as a
population's does (:data:`~.evaluate.COST`); the section also weighs what comes back
per drive for a cost and for a gradient, and per sample for a whole run. The Dask
overhead per iteration is its wall time beyond its tasks' own run time (as the workers
measure it) spread evenly over the workers: scheduling, transfer, waiting. From the
per-sample time and that overhead the section projects one evaluation of 1000 one-hour
drives on 100 workers, taking the overhead as growing with the number of tasks (each
one-hour drive is a task of its own; the scheduler handles tasks one after another):
an estimate, not a measurement.
Dask is imported only when this section runs.
"""

from __future__ import annotations

import argparse
import json
import pickle
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lattune_bench.samples import build_planted_campaign
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.drive import DriveLog
from lattune_core.evaluate.evaluator import (
    COST,
    GRADIENT,
    RUNS,
    Evaluator,
    SerialEvaluator,
    ThreadedEvaluator,
    make_evaluator,
)

FLEET_DRIVES, FLEET_SEED = 200, 20261216
DASK_WORKERS = 2
PROJECTED_DRIVES, PROJECTED_HOURS, PROJECTED_WORKERS = 1000, 1.0, 100


def fleet_drives(count: int = FLEET_DRIVES, seed: int = FLEET_SEED) -> list[DriveLog]:
    """The generated campaign: ``count`` drives of 60 s, each on its own random road
    (the campaign section's generator, :func:`~.samples.build_planted_campaign`)."""
    return build_planted_campaign(count, 60.0, seed=seed)


def _time_evaluations(
    evaluator: Evaluator, repeats: int, on_each: Callable[[float], None] | None = None
) -> tuple[float, float]:
    """Median seconds of one evaluation at p₀ after a first one (set-up, caches), and its J;
    ``on_each`` sees each timed evaluation's seconds."""
    cost = evaluator.evaluate(P0)[0].cost
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        evaluator.evaluate(P0)
        times.append(time.perf_counter() - start)
        if on_each is not None:
            on_each(times[-1])
    return statistics.median(times), cost


def bench_fleet(quick: bool, log: Callable[[str], None] = print) -> dict[str, Any]:
    repeats = 1 if quick else 3
    drives = fleet_drives()
    settings = PlannerSettings()
    samples = sum(d.n_samples for d in drives)
    out: dict[str, Any] = {"drives": len(drives), "samples": samples, "repeats": repeats}
    costs = {}
    for name, make in (("serial", SerialEvaluator), ("threaded", ThreadedEvaluator)):
        log(f"fleet: {name} …")
        with make() as evaluator:
            evaluator.prepare(drives, settings, "fast")
            out[f"{name}_s"], costs[name] = _time_evaluations(evaluator, repeats)
            if name == "threaded":
                out["threads"] = evaluator.describe()["threads"]
            else:  # what one weight set's results weigh when they come back from workers
                for want, key, per in ((COST, "cost", len(drives)), (GRADIENT, "gradient",
                                       len(drives)), (RUNS, "run", samples)):  # fmt: skip
                    per_drive = list(evaluator.evaluate(P0, want=want)[0].per_drive)
                    unit = "drive" if per == len(drives) else "sample"
                    out[f"{key}_bytes_per_{unit}"] = len(pickle.dumps(per_drive)) / per
    log(f"fleet: dask local:{DASK_WORKERS} …")
    start = time.perf_counter()
    with make_evaluator("dask", address=f"local:{DASK_WORKERS}") as evaluator:
        out["dask_start_s"] = time.perf_counter() - start
        evaluator.prepare(drives, settings, "fast")  # warms the component up first
        out["dask_warm_up_s"] = evaluator.describe()["warm_up_s"]
        out["dask_prepare_s"] = evaluator.prepare_s
        out["dask_tasks"] = len(evaluator.edges) - 1
        # overhead: an iteration's wall time beyond its tasks' own time spread over the workers
        overheads: list[float] = []
        out["dask_s"], costs["dask"] = _time_evaluations(
            evaluator,
            repeats,
            lambda wall: overheads.append(wall - evaluator.task_s / DASK_WORKERS),
        )
        out["dask_task_s"] = evaluator.task_s
    out["same_cost"] = len(set(costs.values())) == 1
    out["dask_overhead_s"] = statistics.median(overheads)
    out["dask_over_threaded"] = out["dask_s"] / out["threaded_s"]
    out["serial_per_drive_s"] = out["serial_s"] / len(drives)
    per_sample = out["serial_s"] / samples
    rate = samples / sum(d.duration_s for d in drives)  # samples per second of driving
    hour_samples = PROJECTED_HOURS * 3600.0 * rate
    total = PROJECTED_DRIVES * hour_samples
    compute = total * per_sample / PROJECTED_WORKERS
    tasks = PROJECTED_DRIVES  # a one-hour drive is more than a shard's work: a task of its own
    overhead = max(out["dask_overhead_s"], 0.0) / out["dask_tasks"] * tasks
    out["projection"] = {
        "drives": PROJECTED_DRIVES,
        "hours_each": PROJECTED_HOURS,
        "workers": PROJECTED_WORKERS,
        "per_drive_s": hour_samples * per_sample,
        "compute_s": compute,
        "overhead_s": overhead,
        "evaluation_s": compute + overhead,
        "tasks": tasks,
        "cost_result_mb": PROJECTED_DRIVES * out["cost_bytes_per_drive"] / 1e6,
        "gradient_result_mb": PROJECTED_DRIVES * out["gradient_bytes_per_drive"] / 1e6,
        "run_result_gb": total * out["run_bytes_per_sample"] / 1e9,
    }
    return out


def report_rows(fleet: dict[str, Any]) -> list[tuple[str, str]]:
    """The section's figures as (measure, value) rows for the README's table."""
    p = fleet["projection"]
    return [
        (f"fleet: {fleet['drives']} drives ({fleet['samples']} samples), one evaluation: "
         f"serial, {fleet['threads']} threads, Dask local:{DASK_WORKERS}",
         f"{fleet['serial_s']:.2f} s, {fleet['threaded_s']:.2f} s, {fleet['dask_s']:.2f} s"),
        ("fleet: Dask over threaded; Dask overhead per iteration",
         f"{fleet['dask_over_threaded']:.2f}×; {fleet['dask_overhead_s']:.3f} s"),
        ("fleet: Dask start, warm-up, drives scattered and set up (once per tuning)",
         f"{fleet['dask_start_s']:.1f} s, {fleet['dask_warm_up_s']:.1f} s, "
         f"{fleet['dask_prepare_s']:.1f} s"),
        (f"projected: {p['drives']} one-hour drives on {p['workers']} workers, per evaluation",
         f"{p['evaluation_s']:.1f} s ({p['compute_s']:.1f} s closed loops, "
         f"{p['overhead_s']:.1f} s overhead; {p['per_drive_s']:.2f} s per drive)"),
        ("projected: results coming back per weight set: cost, gradient; whole runs",
         f"{p['cost_result_mb']:.2f} MB, {p['gradient_result_mb']:.2f} MB "
         f"({fleet['cost_bytes_per_drive']:.0f}, {fleet['gradient_bytes_per_drive']:.0f} "
         f"bytes per drive); {p['run_result_gb']:.1f} GB "
         f"({fleet['run_bytes_per_sample']:.0f} bytes per sample)"),
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lattune_bench.fleet", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="one timed evaluation per mode")
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args(argv)
    fleet = bench_fleet(args.quick, log=lambda line: print(line, file=sys.stderr))
    print("| measure | value |\n|---|---|")
    for label, value in report_rows(fleet):
        print(f"| {label} | {value} |")
    if args.json:
        args.json.write_text(json.dumps({"fleet": fleet}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Time the import of an hour-long Apollo cyber record, as lattune's loader reads one.

The record is written first (not timed) by cyber_record's writer
(:func:`lattune_core.io.apollo.record_writer.write_drive_record`): a car weaving about
the bench's winding road (``lattune_bench.suite.bench_road``) at 8-20 m/s, across the
speeds of Apollo's gain schedulers, localization and chassis at 100 Hz, planning
snapshots 10 m behind to 100 m ahead at 10 Hz, as Apollo's modules publish them. The
import then runs ``--repeats`` times, each in a fresh process, at the controller's
100 Hz; the median is the figure, of the wall time and of the process's CPU time (on a
shared machine the CPU time is the figure that compares across runs).

    python scripts/bench_apollo_import.py            # one hour
    python scripts/bench_apollo_import.py --minutes 5 --repeats 1
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lattune_bench.suite import bench_road
from lattune_core.io.apollo.record_writer import write_drive_record

RATE_HZ = 100.0

_CHILD = """
import json, sys, time
from lattune_core.io import ImportSettings, load
start, cpu = time.perf_counter(), time.process_time()
drives = load(sys.argv[1], settings=ImportSettings(rate_hz=float(sys.argv[2])))
took, cpu = time.perf_counter() - start, time.process_time() - cpu
print(json.dumps({"import_s": took, "cpu_s": cpu, "drives": len(drives),
                  "samples": sum(len(d.t) for d in drives)}))
"""


def write_bench_record(path: Path, minutes: float) -> None:
    """An hour (or ``minutes``) of a car weaving ±0.3 m about the bench road."""
    t = np.arange(0.0, 60.0 * minutes, 1.0 / RATE_HZ)
    speed_of = 14.0 - 6.0 * np.cos(2 * np.pi * t / 600.0)  # 8..20 m/s, a 10 min cycle
    s = 20.0 + np.concatenate([[0.0], np.cumsum(speed_of[:-1] / RATE_HZ)])
    road = bench_road(float(s[-1]) + 200.0)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(road, axis=0).T))])
    tangent = np.gradient(road, axis=0)
    heading_r = np.interp(s, arc, np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0])))
    offset = 0.3 * np.sin(2 * np.pi * t / 15.0)
    x = np.interp(s, arc, road[:, 0]) - offset * np.sin(heading_r)
    y = np.interp(s, arc, road[:, 1]) + offset * np.cos(heading_r)
    dx, dy = np.gradient(x, t), np.gradient(y, t)
    heading = np.unwrap(np.arctan2(dy, dx))
    steering = 20.0 * np.sin(2 * np.pi * t / 9.0)
    write_drive_record(
        path, t, x, y, heading, np.hypot(dx, dy), np.gradient(heading, t), steering, road
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="recorded minutes")
    parser.add_argument("--repeats", type=int, default=3, help="imports timed, each fresh")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        record = Path(tmp) / "bench.record"
        start = time.perf_counter()
        write_bench_record(record, args.minutes)
        written = time.perf_counter() - start
        runs = []
        for _ in range(args.repeats):
            proc = subprocess.run(
                [sys.executable, "-c", _CHILD, str(record), str(RATE_HZ)],
                capture_output=True, text=True, check=True,
            )  # fmt: skip
            runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        size = record.stat().st_size
    times = [run["import_s"] for run in runs]
    median = float(np.median(times))
    cpu = float(np.median([run["cpu_s"] for run in runs]))
    report = {
        "recorded_s": 60.0 * args.minutes,
        "record_mb": size / 2**20,
        "write_s": written,
        "import_runs_s": times,
        "import_s": median,
        "s_per_hour": median * 60.0 / args.minutes,
        "import_cpu_runs_s": [run["cpu_s"] for run in runs],
        "cpu_s_per_hour": cpu * 60.0 / args.minutes,
        "drives": runs[-1]["drives"],
        "samples": runs[-1]["samples"],
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

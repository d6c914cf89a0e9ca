"""Time the README's test command: ``python scripts/bench_suite.py [--runs N] [--json FILE]``.

Runs ``python -m pytest -q -n auto`` (this interpreter, the repository's root) N times
in turn and prints each run's wall time and tests passed; their median is the figure
held to the target, 4 min on the idle 2-core machine. With ``--json``
(``docs/bench.json``) it puts the figures under ``"suite"`` in that benchmark file and
leaves the rest of it as it was; the README's table shows them
(``scripts/readme_tables.py``). A run with a failure is reported and ends the script
with exit 1: a suite that fails has no time to report.

The machine's speed drifts (a VM's host is shared): on one day the same suite took
2 min 45 s and 4 min 17 s. Before each run a fixed pure-Python loop is timed, and
its seconds are kept beside the run's, so that runs on a slowed machine are seen as such.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMAND = [sys.executable, "-m", "pytest", "-q", "-n", "auto"]
TARGET_S = 240.0
SUMMARY = re.compile(r"^(?P<counts>\d+ passed.*) in [\d.]+s", re.MULTILINE)


def probe_s() -> float:
    """The CPU seconds of a fixed pure-Python loop: this machine's speed at the moment."""
    start = time.process_time()
    total = 0
    for i in range(10_000_000):
        total += i * i
    return time.process_time() - start


def run_once() -> tuple[float, str]:
    """One run of the suite: its wall time and pytest's summary line (counts only)."""
    start = time.perf_counter()
    done = subprocess.run(COMMAND, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - start
    summary = SUMMARY.search(done.stdout)
    if done.returncode != 0 or summary is None:
        sys.stdout.write(done.stdout[-4000:])
        raise SystemExit(f"the suite failed (exit {done.returncode}); no time to report")
    return wall, summary["counts"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs, one after another")
    parser.add_argument("--json", type=Path, help="benchmark file to put the figures in")
    args = parser.parse_args()
    runs, probes, counts = [], [], ""
    for number in range(1, args.runs + 1):
        probes.append(probe_s())
        wall, counts = run_once()
        runs.append(wall)
        print(
            f"run {number}: {wall:.1f} s ({counts}); target ≤ {TARGET_S:.0f} s; "
            f"the speed probe before it {probes[-1]:.2f} s"
        )
    suite = {
        "command": "python -m pytest -q -n auto",
        "runs_s": runs,
        "median_s": statistics.median(runs),
        "probe_s": probes,
        "target_s": TARGET_S,
        "tests": counts,
        "cores": len(os.sched_getaffinity(0)),
        "measured": date.today().isoformat(),
    }
    print(f"median {suite['median_s']:.1f} s; target ≤ {TARGET_S:.0f} s")
    if args.json:
        report = json.loads(args.json.read_text())
        report["suite"] = suite
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

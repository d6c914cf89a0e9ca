"""Start-up benchmark: what a user waits for before lattune works (``--only startup``).

Each figure is measured in fresh processes, as a user meets it, and printed next to its
target (issue 19): ``lattune-tui --version``; ``--batch test_track.mcap --tuner lm``, whose
wall time less the tuning's own ``wall_s`` is the start-up and the writing of the result; the
app's first frame (the open screen, headless) after the process starts; and ``import
lattune_core`` with the heavy libraries it leaves unloaded. Medians of ``repeats`` runs,
after one untimed run that fills numba's cache and the OS's file cache.
"""

from __future__ import annotations

import importlib.util
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"  # lattune_bench/ beside it
HEAVY = ("casadi", "numba", "scipy", "rosbags", "mcap", "textual", "cma", "filterpy")
TARGETS = {"version_s": 0.5, "batch_overhead_s": 1.5, "first_screen_s": 1.5}

_IMPORT_CHILD = """
import json, sys, time
start = time.perf_counter()
import lattune_core
elapsed = time.perf_counter() - start
heavy = [m for m in sys.argv[1:] if m in sys.modules]
print(json.dumps({"import_s": elapsed, "heavy_loaded": heavy}))
"""

# The app headless, until its first frame is shown (Textual's Ready): the wall-clock time then.
_APP_CHILD = """
import json, sys, time
from pathlib import Path
from lattune_tui.app import LattuneApp

class FirstScreen(LattuneApp):
    CSS_PATH = Path(sys.modules[LattuneApp.__module__].__file__).with_name("app.tcss")

    def on_ready(self) -> None:
        self.shown = (time.time(), type(self.screen).__name__)
        self.exit()

app = FirstScreen(start_dir=Path(sys.argv[1]))
app.run(headless=True, size=(100, 30))
print(json.dumps({"shown_at": app.shown[0], "screen": app.shown[1]}))
"""


def _command() -> list[str]:
    """The installed ``lattune-tui`` script beside this interpreter, else ``-m lattune_tui``."""
    script = Path(sys.executable).with_name("lattune-tui")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "lattune_tui"]


def _wall(argv: list[str]) -> tuple[float, subprocess.CompletedProcess[str]]:
    start = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, check=True)
    return time.perf_counter() - start, proc


def bench_version(repeats: int) -> dict[str, Any]:
    _wall([*_command(), "--version"])
    walls = [_wall([*_command(), "--version"])[0] for _ in range(repeats)]
    return {"version_s": statistics.median(walls), "version_runs_s": walls}


def bench_batch(repeats: int) -> dict[str, Any]:
    """``--batch`` with lm on the test track: wall time, the tuning's wall_s, their gap; and
    of the gap, the diagnosis after the tuning (closed-loop runs, ``explain_s``) and the rest
    (imports, loading the log, writing the result)."""
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "x.json"
        argv = [*_command(), "--batch", str(SAMPLES / "test_track.mcap"), "--tuner", "lm"]
        for _ in range(repeats + 1):  # the first fills numba's cache: not counted
            wall, _ = _wall([*argv, "--out", str(out), "--force"])
            document = json.loads(out.read_text())
            tuning, explain = document["wall_s"], document["details"].get("explain_s", 0.0)
            runs.append(
                {"wall_s": wall, "tuning_wall_s": tuning, "overhead_s": wall - tuning,
                 "explain_s": explain, "start_and_write_s": wall - tuning - explain}
            )  # fmt: skip
    runs = runs[1:]
    return {
        "batch_overhead_s": statistics.median(r["overhead_s"] for r in runs),
        "batch_wall_s": statistics.median(r["wall_s"] for r in runs),
        "batch_tuning_wall_s": statistics.median(r["tuning_wall_s"] for r in runs),
        "batch_explain_s": statistics.median(r["explain_s"] for r in runs),
        "batch_start_and_write_s": statistics.median(r["start_and_write_s"] for r in runs),
    }


def bench_first_screen(repeats: int) -> dict[str, Any]:
    """From the app's process start to its first frame, headless (no terminal to draw on)."""
    firsts, screen = [], ""
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats + 1):
            start = time.time()
            _, proc = _wall([sys.executable, "-c", _APP_CHILD, tmp])
            shown = json.loads(proc.stdout.strip().splitlines()[-1])
            firsts.append(shown["shown_at"] - start)
            screen = shown["screen"]
    return {"first_screen_s": statistics.median(firsts[1:]), "first_screen": screen}


def bench_import() -> dict[str, Any]:
    _, proc = _wall([sys.executable, "-c", _IMPORT_CHILD, *HEAVY])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_startup(quick: bool) -> dict[str, Any]:
    """The section; the command's and the app's figures need the app (``lattune_tui``) installed."""
    repeats = 3 if quick else 5
    out: dict[str, Any] = {"targets": TARGETS}
    out.update(bench_import())
    if importlib.util.find_spec("lattune_tui") is None:
        return out
    out.update(bench_version(repeats))
    out.update(bench_batch(repeats))
    out.update(bench_first_screen(repeats))
    return out


def report_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    """The section's figures as (measure, value) rows, each with its target."""
    s, t = r["startup"], r["startup"]["targets"]
    heavy = ", ".join(s["heavy_loaded"]) or "none"
    rows = [
        ("import lattune_core: time, heavy libraries loaded (target: none of casadi, numba, "
         "rosbags, mcap)", f"{s['import_s']:.2f} s, {heavy}"),
    ]  # fmt: skip
    if "version_s" not in s:
        return rows
    return [
        *rows,
        ("lattune-tui --version (target)", f"{s['version_s']:.2f} s (≤ {t['version_s']} s)"),
        ("--batch test_track --tuner lm: wall, tuning's wall_s, wall − wall_s (target); of "
         "which the diagnosis's runs, and start-up + load + write",
         f"{s['batch_wall_s']:.2f} s, {s['batch_tuning_wall_s']:.2f} s, "
         f"{s['batch_overhead_s']:.2f} s (≤ {t['batch_overhead_s']} s); "
         f"{s['batch_explain_s']:.2f} s, {s['batch_start_and_write_s']:.2f} s"),
        (f"app's first screen ({s['first_screen']}, headless) after start (target)",
         f"{s['first_screen_s']:.2f} s (≤ {t['first_screen_s']} s)"),
    ]  # fmt: skip

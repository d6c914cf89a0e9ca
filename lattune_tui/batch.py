"""Headless tuning: ``lattune-tui --batch LOG``. Imports the engine and rich, never Textual.

Progress goes to stderr (a rich live line on a terminal, plain throttled lines
otherwise); the paper-style tables go to stdout; the result file is written
atomically. The first Ctrl-C asks the tuner to stop and keeps the best weights
(exit 130); a second one exits at once.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

from rich.console import Console
from rich.table import Table

from lattune_core import WEIGHT_NAMES, TuningProblem, tune
from lattune_core.compute import ClusterLost
from lattune_core.config import TuningConfig
from lattune_core.errors import LattuneError
from lattune_core.evaluate import Evaluator
from lattune_core.export import write_result
from lattune_core.logformat import load_drive_segments
from lattune_core.tuning import IterationInfo, TuningResult

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class BatchError(Exception):
    """Bad input or usage: reported as one line, exit code 2, nothing written."""


@dataclass
class _Progress:
    """Reports iterations on stderr, at most a few times a second."""

    console: Console
    interval_s: float = 0.5
    _last: float = 0.0

    def __call__(self, info: IterationInfo) -> None:
        now = time.monotonic()
        if now - self._last < self.interval_s:
            return
        self._last = now
        line = (
            f"iteration {info.iteration}  cost {info.cost:.6g}  best {info.best_cost:.6g}  "
            f"evaluations {info.evaluations}  {info.elapsed_s:.1f} s"
        )
        if info.progress is not None:
            line += f"  {100 * info.progress:.0f} %"
        if self.console.is_terminal:
            self.console.print(line, highlight=False, style="dim")
        else:
            print(line, file=sys.stderr, flush=True)


def stderr_console() -> Console:
    """Rich on a terminal; whole lines when piped, so a pipeline can grep them.

    Rich wraps at 80 columns when it cannot ask a terminal, which split messages with
    long paths across lines in CI logs.
    """
    return Console(stderr=True, highlight=False, soft_wrap=not sys.stderr.isatty())


def check_output_path(out: Path, force: bool) -> None:
    """Refuse before tuning what would fail after it: no FILE on bad input."""
    if out.suffix.lower() not in (".json", ".yaml", ".yml"):
        raise BatchError(f"--out {out}: choose a .json (result) or .yaml (ROS 2 parameters) file")
    if out.exists() and not force:
        raise BatchError(f"--out {out}: exists already; pass --force to overwrite it")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise BatchError(f"--out {out}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise BatchError(f"--out {out}: directory {parent} is not writable")


def results_table(result: TuningResult) -> Table:
    """The paper's Tables I and II: start vs tuned weights, squared deviations, cost."""
    table = Table(title=f"lattune · {result.method}", show_edge=False)
    table.add_column("")
    table.add_column("start", justify="right")
    table.add_column("tuned", justify="right")
    for i, name in enumerate(WEIGHT_NAMES):
        table.add_row(name, f"{result.initial_weights[i]:.6g}", f"{result.weights[i]:.6g}")
    table.add_section()
    for key, label in (("d", "Σ Δd²"), ("theta", "Σ Δθ²"), ("kappa", "Σ Δκ²")):
        table.add_row(
            label, f"{result.deviations_initial[key]:.6g}", f"{result.deviations_final[key]:.6g}"
        )
    table.add_row("cost J", f"{result.cost_initial:.6g}", f"{result.cost_final:.6g}")
    return table


def _install_interrupt(stop: threading.Event, console: Console) -> None:
    def handler(_sig: int, _frame: FrameType | None) -> None:
        if stop.is_set():
            os._exit(EXIT_INTERRUPTED)
        stop.set()
        console.print("interrupted: stopping with the best weights so far (Ctrl-C again: quit now)")

    signal.signal(signal.SIGINT, handler)


def run_batch(
    log: Path,
    out: Path,
    config: TuningConfig,
    *,
    max_iter: int | None = None,
    force: bool = False,
    use_intact: bool = False,
) -> int:
    """Tune ``config.tuner`` on ``log`` and write ``out``; returns the exit code."""
    err = stderr_console()
    check_output_path(out, force)
    try:
        drives = load_drive_segments(log, use_intact=use_intact)
        problem = TuningProblem(
            drives=tuple(drives),
            settings=config.planner,
            bounds=config.bounds,
            backend=config.backend,
            fixed=config.fixed,
        )
        options = config.options_for(config.tuner)
    except LattuneError as exc:
        raise BatchError(str(exc)) from None
    for note in dict.fromkeys(note for drive in drives for note in drive.notes):
        err.print(f"note: {note}", markup=False)
    evaluator = _evaluator(config, err)
    stop = threading.Event()
    _install_interrupt(stop, err)
    parts = f" in {len(drives)} segments" if len(drives) > 1 else ""
    err.print(
        f"tuning {log} ({problem.n_samples} samples, "
        f"{sum(d.duration_s for d in drives):.1f} s{parts}) with "
        f"{config.tuner} on the {config.backend} backend",
        markup=False,
    )
    try:
        result = tune(
            problem,
            config.tuner,
            options,
            callback=_Progress(err),
            stop=stop,
            max_iter=max_iter,
            evaluator=evaluator,
        )
    except ClusterLost as exc:
        err.print(f"lattune-tui: {exc}; nothing was written", markup=False)
        return EXIT_FAILURE
    except LattuneError as exc:
        raise BatchError(str(exc)) from None
    finally:
        if evaluator is not None:
            evaluator.close()
        signal.signal(signal.SIGINT, signal.default_int_handler)
    for note in dict.fromkeys(n for run in result.runs_final for n in run.notes):
        err.print(f"note: {note}", markup=False)
    Console().print(results_table(result))
    write_result(out, result, problem.drives, config, force=force)
    err.print(
        f"{result.message}; {result.iterations} iterations, {result.evaluations} closed-loop runs, "
        f"{result.wall_s:.1f} s; cost {result.cost_initial:.6g} → {result.cost_final:.6g} "
        f"({100 * result.improvement:.1f} % lower); wrote {out}"
    )
    if "cluster_lost" in result.extra:
        return EXIT_FAILURE
    return EXIT_INTERRUPTED if result.interrupted else EXIT_OK


def _evaluator(config: TuningConfig, err: Console) -> Evaluator | None:
    """The Dask evaluator when the config asks for one (Dask is imported only then)."""
    if config.dask is None:
        return None
    from lattune_core.evaluate import make_evaluator

    err.print(f"Dask: connecting to {config.dask} …", markup=False)
    try:
        evaluator = make_evaluator("dask", address=config.dask)
    except LattuneError as exc:
        raise BatchError(str(exc)) from None
    info = evaluator.describe()
    err.print(
        f"Dask: {info['workers']} workers, {info['threads']} threads at {info['address']}; "
        f"warm-up {info['warm_up_s']:.1f} s",
        markup=False,
    )
    return evaluator

"""Watch a tuning run live, and stop it keeping the best weights so far.

The engine runs on a worker thread and reports through its callback; the
callback only posts a small message. The screen keeps the latest iteration and
the cost history, and redraws on a timer at most four times a second when
something changed, so a fast backend cannot flood the terminal (or a slow SSH
link) and keys are answered at once.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import ClassVar

import numpy as np
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Container, Horizontal
from textual.markup import escape
from textual.screen import Screen
from textual.widgets import Footer, Header, Static
from textual.worker import Worker, WorkerState

from lattune_core import (
    ClosedLoopRun,
    IterationInfo,
    TuningResult,
    closed_loop,
    tune,
)
from lattune_core.closed_loop import Stopped
from lattune_core.problem import total_cost

from ..format import change, display_path, duration, number, plural
from ..messages import (
    RunRequest,
    StartRunReady,
    TuningCancelled,
    TuningFinished,
    TuningProgress,
)
from ..series import drive_series
from ..widgets.plot import Plot, Series
from ..widgets.weights_table import WeightsTable
from .results import ResultsScreen

REDRAW_S = 0.25


def time_left(info: IterationInfo, limit: int | None) -> str:
    """An estimate from the tuner's progress, else an upper bound from the iteration limit."""
    if info.progress is not None and 0 < info.progress < 1:
        return f"≈ {duration(info.elapsed_s * (1 - info.progress) / info.progress)} left"
    if limit is not None and info.iteration > 0:
        per_iteration = info.elapsed_s / info.iteration
        return f"≤ {duration(per_iteration * max(limit - info.iteration, 0))} left"
    return "time left unknown"


class RunScreen(Screen[None]):
    """A tuning run in progress."""

    HELP = """\
The tuner is running. The cost J falls as the closed loop with the current best
weights comes closer to the recorded drive; the d and κ plots show the recording,
the planner with the start weights, and with the best weights so far.

**s** (or Escape) stops the run and keeps the best weights found so far; the
results follow at once. **l** switches the cost plot to a log scale.
*Runs* counts the closed-loop runs of the planner along the whole drive. Time left
is an estimate: *≈* from the tuner's progress, *≤* from the iteration limit.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("s,escape", "stop", "Stop", id="run.stop"),
        Binding("l", "log_scale", "Log cost", id="run.log"),
        Binding("escape", "back", "Back", id="run.back"),
    ]

    clock: Callable[[], float] = staticmethod(time.monotonic)

    def __init__(self, request: RunRequest) -> None:
        super().__init__()
        self.request = request
        self.stop_event = threading.Event()
        self.start_runs: tuple[ClosedLoopRun, ...] = ()  # one per segment, once known
        self.latest: IterationInfo | None = None
        self.history: list[tuple[int, float, float]] = []
        self.failed: str | None = None
        self.result: TuningResult | None = None
        self.shown_iteration = -1
        self._dirty = True
        self._status_text = ""
        self._started = self.clock()

    def compose(self) -> ComposeResult:
        yield Header()
        yield Static("", id="run-status")
        with Horizontal(id="run-top"):
            yield Plot("cost J", x_unit="it.", id="plot-cost")
            table = WeightsTable(id="run-weights")
            table.border_title = "Weights"
            yield table
        with Container(classes="plots"):
            yield Plot("d [m]", x_unit="s", id="plot-d")
            yield Plot("κ [1/m]", x_unit="s", id="plot-kappa")
        yield Footer()

    def on_mount(self) -> None:
        config = self.request.config
        log = display_path(self.request.drives[0].source or "")
        self.sub_title = f"Tuning · {config.tuner} · {log}"
        self.set_interval(REDRAW_S, self.flush)
        self.flush()
        self.tune_in_background()

    def on_unmount(self) -> None:
        self.stop_event.set()

    @work(thread=True, exit_on_error=False, group="tune")
    def tune_in_background(self) -> None:
        """Runs off the UI thread; everything it learns goes out as a message."""
        request = self.request
        config = request.config
        try:
            start = tuple(
                closed_loop(
                    drive,
                    config.planner,
                    config.bounds.p0,
                    backend=config.backend,
                    should_stop=self.stop_event.is_set,
                )
                for drive in request.drives
            )
        except Stopped:
            self.post_message(TuningCancelled())
            return
        self.post_message(StartRunReady(start))
        result = tune(
            request.problem(),
            method=config.tuner,
            options=config.options_for(config.tuner),
            callback=lambda info: self.post_message(TuningProgress(info)),
            stop=self.stop_event,
            max_iter=request.max_iter,
        )
        self.post_message(TuningFinished(result))

    @property
    def running(self) -> bool:
        return self.failed is None and not self.stop_event.is_set()

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "stop":
            return self.running
        if action == "back":
            return self.failed is not None
        return True

    def action_stop(self) -> None:
        self.stop_event.set()
        self._dirty = True
        self.refresh_bindings()
        self.flush()

    def action_back(self) -> None:
        self.dismiss()

    def action_log_scale(self) -> None:
        plot = self.query_one("#plot-cost", Plot)
        plot.log_y = not plot.log_y

    def on_start_run_ready(self, message: StartRunReady) -> None:
        self.start_runs = message.runs
        cost = total_cost(message.runs)
        self.history.append((0, cost, cost))
        self._dirty = True

    def on_tuning_progress(self, message: TuningProgress) -> None:
        info = message.info
        self.latest = info
        self.history.append((info.iteration, info.cost, info.best_cost))
        self._dirty = True

    def on_tuning_finished(self, message: TuningFinished) -> None:
        # The next tick shows the results: the screen is mounted by then, even for a run
        # that ended at once, and its last iterations have been drawn.
        self.result = message.result
        self._dirty = True

    def on_tuning_cancelled(self) -> None:
        self.notify("stopped before the first iteration: no result", title="Run stopped")
        self.dismiss()

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        if event.state == WorkerState.ERROR:
            error = event.worker.error
            self.failed = str(error) or repr(error)
            self.notify(self.failed, title="Tuning failed", severity="error")
            self._dirty = True
            self.refresh_bindings()
            self.flush()

    def flush(self) -> None:
        """The timer's tick: redraw what changed; once the tuner has returned, show the results."""
        if self._dirty:
            self.redraw()
        if self.result is not None and self.is_current:
            request = self.request
            self.app.switch_screen(ResultsScreen(self.result, request.drives, request.config))
            return
        status = self._status()
        if status != self._status_text:
            self._status_text = status
            self.query_one("#run-status", Static).update(status)

    def redraw(self) -> None:
        """Plots and weights from the latest iteration (and the start run, once known)."""
        self._dirty = False
        request, info = self.request, self.latest
        if self.history:
            its = np.array([h[0] for h in self.history], dtype=float)
            self.query_one("#plot-cost", Plot).set_series(
                [
                    Series("cost", its, np.array([h[1] for h in self.history]), "primary", "·"),
                    Series("best", its, np.array([h[2] for h in self.history]), "success", "+"),
                ]
            )
        best = info.best_runs if info is not None else ()
        d, kappa = drive_series(request.drives, self.start_runs, best)
        self.query_one("#plot-d", Plot).set_series(d)
        self.query_one("#plot-kappa", Plot).set_series(kappa)
        self.query_one(WeightsTable).show(
            {
                "start": request.config.bounds.p0,
                "best": None if info is None else info.best_weights,
                "last": None if info is None else info.weights,
            },
            held=request.config.held,
        )
        self.shown_iteration = 0 if info is None else info.iteration

    def _status(self) -> str:
        config, info = self.request.config, self.latest
        seconds = int(self.clock() - self._started)
        running = f"running {seconds // 60}:{seconds % 60:02d}"
        head = f"[b]{config.tuner}[/b] on {config.backend}"
        if self.failed is not None:
            failed = escape(self.failed)
            return f"{head} · [b $error]failed[/]: {failed}\nEscape goes back to the set-up."
        if self.stop_event.is_set():
            state = "[b]stopping…[/b] the best weights so far are kept"
        elif info is None:
            state = (
                "closed loop with the start weights… (a backend may compile on first use)"
                if not self.start_runs
                else "waiting for the first iteration…"
            )
        else:
            state = time_left(info, self.request.iteration_limit())
        start_cost = total_cost(self.start_runs) if self.start_runs else float("nan")
        if info is None:
            start = f" · start J {number(start_cost)}" if self.start_runs else ""
            return f"{head} · {running}{start}\n{state}"
        limit = self.request.iteration_limit()
        of = f"/{limit}" if limit is not None else ""
        return (
            f"{head} · iteration {info.iteration}{of} · "
            f"{plural(info.evaluations, 'run')} · {duration(info.elapsed_s)} · {state}\n"
            f"best J {number(info.best_cost)} (start {number(start_cost)}, "
            f"{change(start_cost, info.best_cost)}) · last J {number(info.cost)} · {running}"
        )

"""Watch a tuning run live, and stop it keeping the best weights so far.

The engine runs on a worker thread and reports through its callback; the
callback only posts a small message. The screen keeps the latest iteration and
the cost history, and redraws on a timer at most four times a second when
something changed, so a fast backend cannot flood the terminal (or a slow SSH
link) and keys are answered at once. A run on the fast backend first waits for
the app's compilation of the planner (started with the app); Stop then returns
at once, saying that the run did not start. When the tuner returns, the screen
hands the result to the app (:class:`~..messages.RunEnded`), which keeps it in
the history, and gives way to the results once nothing is over it (a question
being asked stays until answered: :class:`~..messages.ResultsReady`).

The worker also makes the evaluator the run's closed loops go through: threads on
this machine, or a Dask cluster when the set-up names one (starting or reaching
it, and warming the workers up, takes seconds, so never on the UI thread). A
cluster that cannot be reached or is lost is said in place. The run is
:func:`lattune_core.campaign.run_campaign`, as ``--batch`` runs it: a campaign's
validation drives are scored and its folds tuned before the results show, each
stage said in the status; the plots show one training drive at a time (**n** picks
the next), from the tuner's own start run and the best weights' runs it reports.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable
from multiprocessing import resource_tracker
from typing import Any, ClassVar

from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Container, Horizontal
from textual.markup import escape
from textual.screen import Screen
from textual.widgets import Header, Static
from textual.worker import Worker, WorkerState

from lattune_core import ClosedLoopRun, IterationInfo, TuningResult
from lattune_core.campaign import run_campaign
from lattune_core.errors import LattuneError
from lattune_core.evaluate.compute import dask_evaluator
from lattune_core.evaluate.evaluator import Evaluator, make_evaluator
from lattune_core.problem import total_cost

from ..format import change, duration, number, plural, titled_path
from ..messages import (
    ComputeReady,
    KernelsCompiling,
    ResultsReady,
    RunEnded,
    RunRequest,
    StartRunReady,
    TuningCancelled,
    TuningFailed,
    TuningFinished,
    TuningProgress,
    TuningStage,
)
from ..series import cost_series, drive_series, steer_column, steer_label, steer_series
from ..warmup import needs_warming, warm_component
from ..widgets.footer import Footer
from ..widgets.plot import Plot
from ..widgets.weights_table import WeightsTable
from .drive import drive_name
from .styled_once import StyledOnce

REDRAW_S = 0.25
# While a run goes on, the UI thread spends at most about this share of its time redrawing:
# a redraw of Autoware's three drive plots and 18 weights costs ~0.15 s of CPU, which at
# every tick took ~60 % of a core from the tuner's thread (they share the GIL).
REDRAW_SHARE = 0.25


def on_dask(compute: dict[str, Any]) -> bool:
    return compute.get("kind") == "dask"


def compute_text(compute: dict[str, Any]) -> str:
    """Which Dask cluster the closed loops run on, in a few words (``Evaluator.describe()``)."""
    where = "a local Dask cluster" if compute.get("local_cluster") else "Dask"
    warm = compute.get("warm_up_s")
    warm_text = f", warm-up {duration(warm)}" if isinstance(warm, float) else ""
    workers = plural(int(compute.get("workers", 0)), "worker")
    return f"{where} at {compute.get('address')}: {workers}{warm_text}"


def make_run_evaluator(dask: str | None) -> Evaluator:
    """Threads on this machine, or the Dask cluster ``dask`` names (connected or started here).

    Textual captures ``sys.stderr`` with a stand-in whose ``fileno()`` is -1, and
    multiprocessing's resource tracker hands that descriptor to its own process, which
    refuses it; a local cluster's workers would not start. So the tracker is started
    first, with the real stderr.
    """
    if dask is None:
        return make_evaluator("threads")
    with contextlib.redirect_stderr(sys.__stderr__):
        resource_tracker.ensure_running()
    return dask_evaluator(dask)


# closed-loop runs timed before their pace says anything about the time left
TIMED_RUNS = 3


def time_left(info: IterationInfo, budget: int | None) -> str:
    """An estimate from the tuner's progress, else an upper bound from the most iterations
    the run may take (``budget``: its limit, or the tuner's budget of evaluations) at the
    pace of those so far, once a few runs have been timed."""
    if info.evaluations < TIMED_RUNS:
        return "timing the first runs…"
    if info.progress is not None and 0 < info.progress < 1:
        return f"≈ {duration(info.elapsed_s * (1 - info.progress) / info.progress)} left"
    if budget is not None and info.iteration > 0:
        per_iteration = info.elapsed_s / info.iteration
        return f"≤ {duration(per_iteration * max(budget - info.iteration, 0))} left"
    return "time left unknown"


class RunScreen(StyledOnce, Screen[None]):
    """A tuning run in progress."""

    HELP = """\
The tuner is running. The cost J falls as the closed loop with the current best
weights comes closer to the recorded drive; the d and κ plots show the recording,
the planner with the start weights, and with the best weights so far.

**s** (or Escape) stops the run and keeps the best weights found so far; the
results follow at once. **l** switches the cost plot to a log scale. For a campaign
J is the sum over its training drives, and **n** shows the next drive's d and κ.
*Runs* counts the closed-loop runs of the planner along the whole drive. Time left
is an estimate once a few runs are timed: *≈* from the tuner's progress (for `de` and
`cmaes`, the share of their budget of runs spent), *≤* from the most iterations the run
may take (the iteration limit, else the tuner's budget of evaluations, `lm`'s
`max_nfev`) at the pace so far. After the last iteration the
status says what follows: explaining the result, scoring the validation drives.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("s,escape", "stop", "Stop", id="run.stop"),
        Binding("l", "log_scale", "Log cost", id="run.log"),
        Binding("n", "next_drive", "Next drive", id="run.drive"),
        Binding("escape", "back", "Back", id="run.back"),
    ]

    clock: Callable[[], float] = staticmethod(time.monotonic)

    def __init__(self, request: RunRequest, planner_ready: threading.Event | None = None) -> None:
        super().__init__()
        self.request = request
        self.planner_ready = planner_ready  # None: nothing to wait for
        self.stop_event = threading.Event()
        self.start_runs: tuple[ClosedLoopRun, ...] = ()  # one per segment, once known
        self.latest: IterationInfo | None = None
        self.history: list[tuple[int, float, float]] = []
        self.failed: str | None = None
        self.compute: dict[str, Any] | None = None  # where the closed loops run, once known
        self.shown = 0  # the training drive whose d and κ are plotted (campaigns)
        self.many = len({d.path for d in request.train}) > 1
        self.result: TuningResult | None = None
        self.sections: dict[str, Any] = {}
        self.shown_iteration = -1
        self._dirty = True
        self._drawn_cpu = self._drawn_at = 0.0  # UI CPU and time at the last redraw
        self._status_text = ""
        self._started = self.clock()
        self.stage: str | None = None  # what the run does after the last iteration
        self.compiling: str | None = None  # the component whose kernels are compiling
        self._kept = False  # the result went to the history
        self._handed_over = False  # the results screen replaced this one
        self.steer_column = steer_column(request.config.component)

    def compose(self) -> ComposeResult:
        yield Header()
        yield Static("", id="run-status")
        with Horizontal(id="run-top"):
            yield Plot(
                "cost J",
                x_unit="it.",
                id="plot-cost",
                placeholder="J of each iteration, after the closed loop with the start weights",
            )
            table = WeightsTable(id="run-weights")
            table.border_title = "Weights"
            yield table
        with Container(classes="plots"):
            yield Plot("d [m]", x_unit="s", id="plot-d")
            yield Plot("κ [1/m]", x_unit="s", id="plot-kappa")
            if self.steer_column is not None:
                yield Plot(steer_label(self.request.config.component), x_unit="s", id="plot-steer")
        yield Footer()

    def on_mount(self) -> None:
        config = self.request.config
        train = self.request.train
        head = f"Tuning · {config.tuner} · "
        width = self.app.size.width
        log = plural(len(train), "drive") if self.many else titled_path(train[0].path, width, head)
        self.sub_title = head + log
        self.set_interval(REDRAW_S, self._tick)
        self.flush()
        self.tune_in_background()

    def on_unmount(self) -> None:
        self.stop_event.set()

    @work(thread=True, exit_on_error=False, group="tune")
    def tune_in_background(self) -> None:
        """Runs off the UI thread; everything it learns goes out as a message."""
        request = self.request
        config = request.config
        ready = self.planner_ready
        while ready is not None and not ready.wait(0.05):
            if self.stop_event.is_set():
                self.post_message(TuningCancelled())
                return
        if ready is None and config.backend == config.spec.default_backend:
            self.warm_up(config.component)
        try:
            evaluator = make_run_evaluator(config.dask)
        except LattuneError as exc:  # the cluster cannot be reached or started
            self.post_message(TuningFailed(str(exc)))
            return
        try:
            self.post_message(ComputeReady(evaluator.describe()))
            campaign = run_campaign(
                request.train,
                request.validation,
                request.problem(),
                config.tuner,
                config.options_for(config.tuner),
                evaluator,
                stop=self.stop_event,
                max_iter=config.max_iter,
                folds=request.folds,
                progress=lambda info: self.post_message(TuningProgress(info)),
                stage=lambda text: self.post_message(TuningStage(text)),
                on_start=lambda runs: self.post_message(StartRunReady(tuple(runs))),
                best_runs=True,  # the plots show the best weights' runs as they improve
            )
            self.post_message(TuningFinished(campaign.result, campaign.sections))
        except LattuneError as exc:  # the cluster lost every worker outside the tuner
            self.post_message(TuningFailed(str(exc)))
        finally:
            evaluator.close()

    def warm_up(self, component: str) -> None:
        """The component's kernels before its first closed loop (numba compiles them once
        after installing: Autoware's took 10 s in which the screen said nothing), said in
        the status; a failure is left to the run, which says why."""
        if not needs_warming(component):
            return
        self.post_message(KernelsCompiling(component))
        with contextlib.suppress(Exception):
            warm_component(component)
        self.post_message(KernelsCompiling(None))

    @property
    def running(self) -> bool:
        return self.failed is None and self.result is None and not self.stop_event.is_set()

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "stop":
            return self.running
        if action == "back":
            return self.failed is not None
        if action == "next_drive":
            return self.many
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

    def action_next_drive(self) -> None:
        self.shown = (self.shown + 1) % len(self.request.train)
        self._dirty = True
        self.flush()

    def on_resize(self) -> None:
        self._dirty = True  # the weights table fits itself to the new height

    def on_kernels_compiling(self, message: KernelsCompiling) -> None:
        self.compiling = message.component

    def on_compute_ready(self, message: ComputeReady) -> None:
        self.compute = message.compute
        self._status_text = ""  # the status names where the run goes on

    def on_tuning_failed(self, message: TuningFailed) -> None:
        self.failed = message.error
        self.notify(self.failed, title="Tuning failed", severity="error")
        self._dirty = True
        self.refresh_bindings()
        self.flush()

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

    def on_tuning_stage(self, message: TuningStage) -> None:
        self.stage = message.doing

    def on_tuning_finished(self, message: TuningFinished) -> None:
        # The next tick shows the results: the screen is mounted by then, even for a run
        # that ended at once, and its last iterations have been drawn.
        self.result = message.result
        self.sections = message.sections
        self._dirty = True

    def on_tuning_cancelled(self) -> None:
        self.notify("the run did not start, so there is no result", title="Run stopped")
        self.dismiss()

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        if event.state == WorkerState.ERROR:
            error = event.worker.error
            self.failed = str(error) or repr(error)
            self.notify(self.failed, title="Tuning failed", severity="error")
            self._dirty = True
            self.refresh_bindings()
            self.flush()

    def _tick(self) -> None:
        """The timer's tick: :meth:`flush`, unless the UI thread has spent more than
        :data:`REDRAW_SHARE` of the time since the last redraw (drawing it, mostly) and
        the run goes on; the first data (the start run, the first iteration) and the run's
        end are never held back."""
        spent = time.thread_time() - self._drawn_cpu
        since = time.monotonic() - self._drawn_at
        going = self.result is None and self.shown_iteration > 0
        if self._dirty and going and spent > REDRAW_SHARE * since:
            return
        self.flush()

    def flush(self) -> None:
        """Redraw what changed; once the tuner has returned, show the results."""
        if self._dirty:
            self.redraw()
        if self.result is not None and not self._kept:
            self._kept = True
            self.post_message(RunEnded(self.request, self.result, self.sections))
        # A dialog over the screen (Ctrl+Q's question, help) stays until answered: the
        # results wait for it, so no key meant for the dialog lands on them.
        if self.result is not None and self.app.screen is self and not self._handed_over:
            self._handed_over = True
            self.post_message(ResultsReady(self.request, self.result, self.sections))
            return
        status = self._status()
        if status != self._status_text:
            self._status_text = status
            self.query_one("#run-status", Static).update(status)

    def redraw(self) -> None:
        """Plots and weights from the latest iteration (and the start run, once known)."""
        self._dirty = False
        self._drawn_cpu, self._drawn_at = time.thread_time(), time.monotonic()
        request, info = self.request, self.latest
        if self.history:
            self.query_one("#plot-cost", Plot).set_series(cost_series(self.history))
        best = info.best_runs if info is not None else ()
        drives, start = request.drives, self.start_runs
        plot_d = self.query_one("#plot-d", Plot)
        if self.many:  # one drive of the campaign at a time
            i = self.shown
            drives, start, best = drives[i : i + 1], start[i : i + 1], best[i : i + 1]
            train = request.train
            plot_d.title = f"d [m] · {i + 1}/{len(train)} {drive_name(train[i])}"
        d, kappa = drive_series(drives, start, best)
        plot_d.set_series(d)
        self.query_one("#plot-kappa", Plot).set_series(kappa)
        if self.steer_column is not None:
            steer = steer_series(drives, self.steer_column, start, best)
            self.query_one("#plot-steer", Plot).set_series(steer)
        bounds = request.config.parameter_bounds()
        table = self.query_one(WeightsTable)
        room = self.query_one("#run-top").content_size.height - 2  # the table's border
        table.show(
            {
                "start": bounds.p0,
                "best": None if info is None else info.best_weights,
                "last": None if info is None else info.weights,
            },
            held=request.config.held,
            names=bounds.names,
            max_lines=room if room > 0 else None,
        )
        self.shown_iteration = 0 if info is None else info.iteration

    def _status(self) -> str:
        config, info = self.request.config, self.latest
        seconds = int(self.clock() - self._started)
        running = f"running {seconds // 60}:{seconds % 60:02d}"
        head = f"[b]{config.tuner}[/b] on {config.backend}"
        if self.compute is not None and on_dask(self.compute):  # this machine goes unsaid
            head += f" · {escape(compute_text(self.compute))}"
        if self.failed is not None:
            failed = escape(self.failed)
            return f"{head} · [b $error]failed[/]: {failed}\nEscape goes back to the set-up."
        waiting = self.planner_ready is not None and not self.planner_ready.is_set()
        if self.stage is not None:
            state = f"[b]{self.stage}[/b]"
        elif self.stop_event.is_set():
            state = "[b]stopping…[/b] the best weights so far are kept"
        elif waiting:
            state = "compiling the fast planner (once after installing, about 30 s)…"
        elif self.compiling is not None:
            state = f"compiling {self.compiling}'s kernels (once after installing)…"
        elif self.compute is None and config.dask is not None:
            state = f"connecting to Dask at {escape(config.dask)} (start and warm-up take seconds)…"
        elif info is None:
            state = (
                "closed loop with the start weights…"
                if not self.start_runs
                else "waiting for the first iteration…"
            )
        else:
            state = time_left(info, self.request.iteration_budget())
        start_cost = total_cost(self.start_runs) if self.start_runs else float("nan")
        if info is None:
            start = f" · start J {number(start_cost)}" if self.start_runs else ""
            return f"{head} · {running}{start}\n{state}"
        limit = self.request.iteration_limit()
        of = f"/{limit}" if limit is not None else ""
        over = f" over {plural(len(self.request.train), 'drive')}" if self.many else ""
        done = f"{head} · {running} · iteration {info.iteration}{of} · "
        if self.stage is not None:  # its own line: at 80 columns it would be cut
            return f"{done}{plural(info.evaluations, 'run')}\n{state}"
        return (
            f"{done}{plural(info.evaluations, 'run')} · {state}\n"
            f"best J{over} {number(info.best_cost)} (start {number(start_cost)}, "
            f"{change(start_cost, info.best_cost)}) · last J {number(info.cost)}"
            f"{self._drive_cost(info)}"
        )

    def _drive_cost(self, info: IterationInfo) -> str:
        """The shown drive's own J at the start and best weights (campaigns only)."""
        i = self.shown
        if not self.many or len(info.best_runs) <= i or len(self.start_runs) <= i:
            return ""
        start, best = self.start_runs[i].cost, info.best_runs[i].cost
        return f" · drive {i + 1}: {number(start)} → {number(best)}"

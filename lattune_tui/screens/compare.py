"""Two kept runs side by side: their weights, Table II, what was set up differently (bounds,
tuner, plant, limits, settings), d and κ of both over the recording, and their KPIs.

A run is stored without its closed-loop trajectories; they are recomputed here
on a worker thread from the run's own planner settings and weights (a run is a
pure function of drive, settings and weights), so the curves are those the run
found, on the drive that is open (the same file: the history is kept per SHA-256).
The replays check a stop event between samples: leaving the screen (Escape), or **s**,
ends them at once, so a long drive replayed on the reference backend does not keep
the machine busy after the user has moved on. The KPIs of both runs are computed from the
same replays once both are done (:mod:`lattune_core.explain.kpis`).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Mapping
from typing import Any, ClassVar

import numpy as np
from rich.table import Table
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Container, Horizontal, VerticalScroll
from textual.screen import Screen
from textual.widgets import Header, Static, TabbedContent, TabPane
from textual.worker import Worker, WorkerState

from lattune_core import ClosedLoopRun, closed_loop
from lattune_core.closed_loop import Stopped
from lattune_core.explain.kpis import kpi_report

from ..format import change, duration, number, titled_path
from ..history import RunRecord
from ..kpi_table import kpi_table
from ..messages import RunsReplayed, StartFrom
from ..series import Curves, curves
from ..session import Session
from ..widgets.footer import Footer
from ..widgets.plot import Plot, Series
from ..widgets.weights_table import WeightsTable
from .styled_once import StyledOnce

DEVIATIONS = (("d", "Σ Δd²"), ("theta", "Σ Δθ²"), ("kappa", "Σ Δκ²"))
STYLES = (("warning", "·"), ("success", "+"))  # run a, run b: colour and NO_COLOR marker


def label(record: RunRecord) -> str:
    return f"#{record.number} {record.tuner}"


def comparison_table(a: RunRecord, b: RunRecord) -> Table:
    """Table II for both runs (start is a's), then what each run cost."""
    table = Table(box=None, padding=(0, 0, 0, 1), show_edge=False)
    table.add_column("", no_wrap=True)
    for title in ("start", label(a), label(b), "b vs a"):
        table.add_column(title, justify="right", no_wrap=True)
    rows = [
        (name, a.deviations_initial[key], a.deviations_final[key], b.deviations_final[key])
        for key, name in DEVIATIONS
    ]
    rows.append(("cost J", a.cost_initial, a.cost_final, b.cost_final))
    for name, start, first, second in rows:
        table.add_row(name, number(start), number(first), number(second), change(first, second))
    table.add_section()
    table.add_row("iterations", "", str(a.iterations), str(b.iterations), "")
    table.add_row("closed-loop runs", "", str(a.evaluations), str(b.evaluations), "")
    table.add_row("time", "", duration(a.wall_s), duration(b.wall_s), "")
    if a.cost_initial != b.cost_initial:
        table.caption = f"{label(b)} started at J {number(b.cost_initial)}"
        table.caption_justify = "left"
    return table


def _flat(value: Any, key: str = "") -> Iterator[tuple[str, Any]]:
    """A config's settings as (dotted key, value) pairs, tables walked into."""
    if isinstance(value, Mapping):
        for name, inner in value.items():
            yield from _flat(inner, f"{key}.{name}" if key else str(name))
    else:
        yield key, value


def _setting(key: str) -> str | None:
    """A config key as the comparison names it; None for what the weights table shows."""
    parts = key.split(".")
    if parts[0] == "weights" and len(parts) == 3:
        return None if parts[1] == "start" else f"{parts[2]} {parts[1]} bound"
    if parts[0] == "schedule" and parts[1:2] == ["start"]:
        return None  # the per-knot starts: the weights table's start columns
    if parts[0] == "tuners" and len(parts) == 3:
        return f"{parts[1]} option {parts[2]}"
    if parts[0] == "limits" and len(parts) == 2:
        return f"limit on {parts[1]}"
    return " ".join(parts)


def _value(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool) or not isinstance(value, int | float | list):
        return str(value)
    if isinstance(value, list):
        return ", ".join(_value(v) for v in value) or "none"
    return number(float(value))


def differences(a: RunRecord, b: RunRecord) -> list[str]:
    """What the two runs were set up with differently, one line each, a's then b's: bounds,
    held weights, tuner and the options of the tuners they used, plant, limits, the
    component's settings, schedule, cost and objective; ``none`` where one has no such key.

    Runs of two components compare only the keys both have (plant, tuner, limits): each
    one's own settings, parameters' bounds, held parameters and cost channels are one
    line, not each key of one against ``none`` of the other.
    """
    used = {a.tuner, b.tuner}
    first, second = (dict(_flat(dict(r.config))) for r in (a, b))
    others = a.component != b.component
    lines, own = [], False
    for key in dict.fromkeys([*first, *second]):
        name = _setting(key)
        if name is None or first.get(key) == second.get(key):
            continue
        if key.startswith("tuners.") and key.split(".")[1] not in used:
            continue  # another tuner's options: not what either run tuned with
        # the car's plant, the KPI limits and the tuners' options, whichever component
        shared = key.split(".")[0] in ("plant", "limits", "tuners")
        if others and not shared and (key not in first or key not in second or key == "held"):
            own = True
            continue
        lines.append(f"{name}: {_value(first.get(key))} → {_value(second.get(key))}")
    if own:
        lines.append(
            f"parameters, held, bounds and settings: {a.component}'s → {b.component}'s "
            "own (the weights table gives the parameters)"
        )
    return lines


class CompareScreen(StyledOnce, Screen[None]):
    """Run a against run b, a being the older."""

    HELP = """\
Two runs of this log side by side. **1 Tables**: the start weights and both runs'
tuned weights (Table I), the squared deviations and the cost of both (Table II),
what each run took, and first, if any, every setting the two runs differed in (a → b:
bounds, held weights, tuner and its options, plant, limits, the component's settings). **2 d, κ**:
the recording and the planner with each run's weights over the whole drive (recomputed
from the stored settings). **3 Cost**: the
best cost per iteration of both runs. **4 KPIs**: both runs' KPIs side by side with
the recording's, b's change against a marked better or worse. **a** or **b** starts
the set-up from that run: its tuned weights, bounds, held weights and tuner. **s** stops
the recomputation of the curves (while it runs); Escape goes back to the history,
stopping it too.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("a", "start_from(0)", "Start from a", id="compare.start_a"),
        Binding("b", "start_from(1)", "Start from b", id="compare.start_b"),
        Binding("s", "stop_replay", "Stop replay", id="compare.stop"),
        Binding("escape", "app.pop_screen", "Back", id="compare.back"),
        Binding("1", "pane('tables')", "Tables", show=False, id="compare.tables"),
        Binding("2", "pane('plots')", "d, κ", show=False, id="compare.plots"),
        Binding("3", "pane('cost')", "Cost", show=False, id="compare.cost"),
        Binding("4", "pane('kpis')", "KPIs", show=False, id="compare.kpis"),
    ]

    def __init__(self, session: Session, a: RunRecord, b: RunRecord) -> None:
        super().__init__()
        self.drives = session.drives
        self.log_path = session.log
        self.records = (a, b)
        self.replayed: list[tuple[ClosedLoopRun, ...] | None] = [None, None]
        self.stop_event = threading.Event()  # set: the replays end at their next sample

    def compose(self) -> ComposeResult:
        a, b = self.records
        yield Header()
        yield Static(
            f"[b]a[/b] = {label(a)} ({a.started[:16].replace('T', ' ')})   "
            f"[b]b[/b] = {label(b)} ({b.started[:16].replace('T', ' ')})",
            id="compare-summary",
        )
        with TabbedContent(id="compare-panes"):
            with TabPane("1 Tables", id="tables"), VerticalScroll():
                changed = differences(a, b)
                if changed:  # first: what makes the two not a like-for-like comparison
                    box = Static("\n".join(changed), id="compare-differences", markup=False)
                    box.border_title = "Set up differently (a → b)"
                    yield box
                with Horizontal(id="compare-tables"):
                    weights = WeightsTable(id="compare-weights")
                    weights.border_title = "Weights (Table I)"
                    yield weights
                    deviations = Static(comparison_table(a, b), id="compare-deviations")
                    deviations.border_title = "Deviations (Table II)"
                    yield deviations
            with TabPane("2 d, κ", id="plots"), Container(classes="plots"):
                yield Plot("d [m]", x_unit="s", id="plot-d")
                yield Plot("κ [1/m]", x_unit="s", id="plot-kappa")
            with TabPane("3 Cost", id="cost"):
                yield Plot("best J", x_unit="it.", id="plot-cost")
            with TabPane("4 KPIs", id="kpis"), VerticalScroll():
                yield Static(
                    "[i]The KPIs follow once both runs are recomputed (pane 2).[/i]",
                    id="compare-kpis",
                )
        yield Footer()

    def on_mount(self) -> None:
        a, b = self.records
        head = "Compare · "
        self.sub_title = head + titled_path(self.log_path or "", self.app.size.width, head)
        held = tuple(a.config.get("held", ()))
        columns = {"start": a.initial_weights, label(a): a.weights, label(b): b.weights}
        if b.initial_weights != a.initial_weights:
            columns = {
                "start a": a.initial_weights,
                label(a): a.weights,
                "start b": b.initial_weights,
                label(b): b.weights,
            }
        names = max((r.names for r in self.records), key=len)
        self.query_one(WeightsTable).show(
            {name: np.array(w) for name, w in columns.items()}, held=held, names=names
        )
        series = []
        for record, (color, marker) in zip(self.records, STYLES, strict=True):
            its = np.array([0.0, *(h[0] for h in record.history)])
            best = np.array([record.cost_initial, *(h[2] for h in record.history)])
            series.append(Series(label(record), its, best, color, marker))
        self.query_one("#plot-cost", Plot).set_series(series)
        self._show_curves()
        for index, record in enumerate(self.records):
            self.replay(index, record)

    def on_unmount(self) -> None:
        self.stop_event.set()

    @property
    def replaying(self) -> bool:
        return None in self.replayed and not self.stop_event.is_set()

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "stop_replay":
            return self.replaying
        return True

    def action_stop_replay(self) -> None:
        self.stop_event.set()
        self.refresh_bindings()
        self.notify("the curves not recomputed yet are left out", title="Replay stopped")

    @work(thread=True, exit_on_error=False, group="replay")
    def replay(self, index: int, record: RunRecord) -> None:
        """The closed loop with the run's weights and settings (planner, plant, schedule)
        on every segment, until the stop event is set."""
        config = record.tuning_config()
        try:
            runs = tuple(
                closed_loop(
                    drive,
                    config.simulation(),
                    record.weights_array,
                    backend=config.backend,
                    should_stop=self.stop_event.is_set,
                )
                for drive in self.drives
            )
        except Stopped:
            return
        self.post_message(RunsReplayed(index, runs))

    def on_runs_replayed(self, message: RunsReplayed) -> None:
        self.replayed[message.index] = message.runs
        self.refresh_bindings()
        self._show_curves()
        first, second = self.replayed
        if first is not None and second is not None:
            config = self.records[0].tuning_config()
            report = kpi_report(
                self.drives, first, second, config.component, settings=config.planner
            ).to_dict()
            a, b = (label(record) for record in self.records)
            table = kpi_table(report, title=None, marks=True, heads=(a, b, "recorded", "b vs a"))
            self.query_one("#compare-kpis", Static).update(table)

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        if event.state == WorkerState.ERROR:
            self.notify(f"cannot recompute the run: {event.worker.error}", severity="error")

    def _show_curves(self) -> None:
        named = [
            Curves(label(record), runs, color, marker)
            for record, runs, (color, marker) in zip(
                self.records, self.replayed, STYLES, strict=True
            )
            if runs is not None
        ]
        d, kappa = curves(self.drives, named)
        self.query_one("#plot-d", Plot).set_series(d)
        self.query_one("#plot-kappa", Plot).set_series(kappa)

    def action_pane(self, pane: str) -> None:
        self.query_one(TabbedContent).active = pane

    def action_start_from(self, index: int) -> None:
        self.post_message(StartFrom(self.records[index]))

"""The outcome of a run, laid out like the paper's Tables I and II, with the final d and κ.

Start against tuned weights, the squared deviations from the recording and the
cost, what the tuner said when it stopped, and every note the engine left (for
example softened state bounds), so the engineer can judge the weights before
exporting them for the car. A log tuned in segments shows the engine's totals over
all of them, and its plots cover every segment.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

from rich.table import Table
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Container, Horizontal, VerticalScroll
from textual.markup import escape
from textual.screen import Screen
from textual.widgets import Footer, Header, Static

from lattune_core import DriveLog, TuningResult
from lattune_core.config import TuningConfig

from ..format import change, display_path, duration, number, plural
from ..series import drive_series
from ..widgets.plot import Plot
from ..widgets.weights_table import WeightsTable
from .drive import drive_notes
from .export import ExportScreen

DEVIATIONS = (("d", "Σ Δd²"), ("theta", "Σ Δθ²"), ("kappa", "Σ Δκ²"))


def deviations_table(result: TuningResult, segments: int = 1) -> Table:
    """Table II: squared deviations from the recording and the cost, start against tuned.

    The engine sums them over the drive's segments; the caption says so when there are several.
    """
    table = Table(box=None, padding=(0, 0, 0, 1), show_edge=False)
    table.add_column("", no_wrap=True)
    for title in ("start", "tuned", "change"):
        table.add_column(title, justify="right", no_wrap=True)
    rows = [
        (label, result.deviations_initial[key], result.deviations_final[key])
        for key, label in DEVIATIONS
    ]
    rows.append(("cost J", result.cost_initial, result.cost_final))
    for label, before, after in rows:
        table.add_row(label, number(before), number(after), change(before, after))
    if segments > 1:
        table.caption = f"sums over the {segments} segments"
        table.caption_justify = "left"
    return table


def detail_lines(extra: Mapping[str, Any], prefix: str = "") -> list[str]:
    """The tuner's extra findings that read as one line each; matrices stay in the JSON."""
    lines = []
    for key, value in extra.items():
        name = f"{prefix}{key}"
        if isinstance(value, bool | str):
            lines.append(f"{name}: {value}")
        elif isinstance(value, int | float):
            if value != 0:  # "0 failed evaluations" and the like say nothing
                lines.append(f"{name}: {number(value) if isinstance(value, float) else value}")
        elif isinstance(value, Mapping):
            if value and all(isinstance(v, int | float) for v in value.values()):
                parts = ", ".join(f"{k} {number(float(v), 3)}" for k, v in value.items())
                lines.append(f"{name}: {parts}")
            else:
                lines += detail_lines(value, prefix=f"{name}.")
    return lines


def result_notes(result: TuningResult, drives: Sequence[DriveLog]) -> list[str]:
    """The notes of the drive and of the final runs, then the tuner's details, each once.

    A run's samples and times are its segment's own, so with several segments its notes
    say which one they are about.
    """
    notes = drive_notes(drives)
    for runs in (result.runs_final, result.runs_initial):
        for i, run in enumerate(runs, 1):
            where = f"segment {i}: " if len(drives) > 1 else ""
            notes += [where + n for n in run.notes if where + n not in notes]
    return notes + detail_lines(result.extra)


class ResultsScreen(Screen[None]):
    """What the run found, and the way out to a weight file."""

    HELP = """\
**Weights** compares the start weights with the tuned ones (the paper's Table I);
**Deviations** the sums of squared deviations from the recording and the cost J
(Table II). The plots show the recording, the planner with the start weights and
with the tuned weights. An *interrupted* run keeps the best weights found before it
was stopped.

**e** exports the result (JSON with provenance, as `lattune --batch` writes it, or a
ROS 2 parameter file), **t** goes back to the set-up to tune again, **o** opens
another log.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("e", "export", "Export", id="results.export"),
        Binding("t", "app.pop_screen", "Tune again", id="results.again"),
        Binding("o", "app.browse", "Open log", id="results.open"),
    ]

    def __init__(
        self, result: TuningResult, drives: Sequence[DriveLog], config: TuningConfig
    ) -> None:
        super().__init__()
        self.result = result
        self.drives = tuple(drives)
        self.config = config
        self.exported: Path | None = None

    def compose(self) -> ComposeResult:
        yield Header()
        yield Static("", id="results-summary")
        with Horizontal(id="results-tables"):
            weights = WeightsTable(id="results-weights")
            weights.border_title = "Weights (Table I)"
            yield weights
            table = deviations_table(self.result, len(self.drives))
            deviations = Static(table, id="results-deviations")
            deviations.border_title = "Deviations (Table II)"
            yield deviations
        with VerticalScroll(id="results-notes"):
            yield Static("", id="results-notes-text", markup=False)
        with Container(classes="plots"):
            yield Plot("d [m]", x_unit="s", id="plot-d")
            yield Plot("κ [1/m]", x_unit="s", id="plot-kappa")
        yield Footer()

    def on_mount(self) -> None:
        result = self.result
        log = display_path(self.drives[0].source or "")
        self.sub_title = f"Results · {result.method} · {log}"
        self.query_one(WeightsTable).show(
            {"start": result.initial_weights, "tuned": result.weights}, held=self.config.held
        )
        notes = result_notes(result, self.drives)
        self.query_one("#results-notes-text", Static).update("\n".join(f"• {n}" for n in notes))
        self.query_one("#results-notes").display = bool(notes)
        d, kappa = drive_series(self.drives, result.runs_initial, result.runs_final, "tuned")
        self.query_one("#plot-d", Plot).set_series(d)
        self.query_one("#plot-kappa", Plot).set_series(kappa)
        self._show_summary()

    def _show_summary(self) -> None:
        result = self.result
        state = "[b $warning]interrupted[/]" if result.interrupted else "[b $success]finished[/]"
        lines = [
            f"{state} · [b]{result.method}[/b] on {self.config.backend} · "
            f"{plural(result.iterations, 'iteration')} · "
            f"{plural(result.evaluations, 'closed-loop run')} · "
            f"{duration(result.wall_s)}",
            f"J {number(result.cost_initial)} → [b]{number(result.cost_final)}[/b] "
            f"({change(result.cost_initial, result.cost_final)}) · {escape(result.message)}",
        ]
        if self.exported is not None:
            lines.append(f"exported to [b]{escape(display_path(self.exported))}[/b]")
        self.query_one("#results-summary", Static).update("\n".join(lines))

    def action_export(self) -> None:
        def done(path: Path | None) -> None:
            if path is not None:
                self.exported = path
                self._show_summary()

        self.app.push_screen(ExportScreen(self.result, self.drives, self.config), done)

"""The outcome of a run, laid out like the paper's Tables I and II, with the final d and κ.

Start against tuned weights, the squared deviations from the recording and the
cost, what the tuner said when it stopped, and every note the engine left (for
example softened state bounds), so the engineer can judge the weights before
exporting them for the car. A log tuned in segments shows the engine's totals over
all of them, and its plots cover every segment. The engine's diagnosis (weights on
a bound, weights the drive does not determine, a gain within the noise) is shown
in words. Tables, explanations, d/κ and the cost per iteration are panes of their
own, so each gets the whole screen at 80×24.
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
from textual.widgets import Footer, Header, Static, TabbedContent, TabPane

from lattune_core import DriveLog, TuningResult
from lattune_core.config import TuningConfig

from ..format import change, display_path, duration, number, plural
from ..messages import Exported
from ..series import cost_series, drive_series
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


# The Explained pane says what these mean in words; their numbers stay in the JSON.
IN_WORDS = ("identifiability", "explain_s")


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
    said = {k: v for k, v in result.extra.items() if k not in IN_WORDS}
    return notes + detail_lines(said)


def diagnosis_text(warnings: Sequence[str], explanations: Sequence[str]) -> str:
    """The diagnosis as markup: the warnings first, each marked, then the explanations."""
    lines = [f"[b $text-warning]⚠ {escape(w)}[/]" for w in warnings]
    lines += [f"• {escape(e)}" for e in explanations]
    return "\n".join(lines) or "[i]The engine gave no diagnosis for this result.[/i]"


def diagnosis_of(result: TuningResult) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The result's warnings and explanations (none when the diagnosis could not be made)."""
    diagnosis = result.diagnosis
    return (diagnosis.warnings, diagnosis.explanations) if diagnosis is not None else ((), ())


class ResultsScreen(Screen[None]):
    """What the run found, and the way out to a weight file."""

    HELP = """\
**Weights** compares the start weights with the tuned ones (the paper's Table I);
**Deviations** the sums of squared deviations from the recording and the cost J
(Table II), with the engine's notes. **Explained** says in words what the result
means: weights that ended on or near a bound, weights this drive does not
determine (and the range that fits as well), which weight matters most, and a gain
too small to tell from noise. **d, κ** shows the recording, the planner with the
start weights and with the tuned weights; **Cost** the cost per iteration (**l**:
log scale). **1**–**4** switch between them. An *interrupted* run keeps the best
weights found before it was stopped. Every run is kept in the history (**h**).

**e** exports the result (JSON with provenance, as `lattune-tui --batch` writes it,
or a ROS 2 parameter file), **t** (or Escape) goes back to the set-up to tune again, **o** opens
another log.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("e", "export", "Export", id="results.export"),
        Binding("t", "app.setup", "Tune again", id="results.again"),
        Binding("escape", "app.setup", "Back", show=False, id="results.back"),
        Binding("h", "app.history", "History", id="results.history"),
        Binding("o", "app.browse", "Open log", id="results.open"),
        Binding("l", "log_scale", "Log cost", show=False, id="results.log"),
        Binding("1", "pane('tables')", "Tables", show=False, id="results.tables"),
        Binding("2", "pane('explained')", "Explained", show=False, id="results.explained"),
        Binding("3", "pane('plots')", "d, κ", show=False, id="results.plots"),
        Binding("4", "pane('cost')", "Cost", show=False, id="results.cost"),
    ]

    def __init__(
        self,
        result: TuningResult,
        drives: Sequence[DriveLog],
        config: TuningConfig,
        export_dir: Path | None = None,
    ) -> None:
        super().__init__()
        self.result = result
        self.drives = tuple(drives)
        self.config = config
        self.export_dir = export_dir
        self.exported: Path | None = None
        self.warnings, self.explanations = diagnosis_of(result)

    def compose(self) -> ComposeResult:
        yield Header()
        yield Static("", id="results-summary")
        if self.warnings:
            yield Static(
                f"[b]⚠ {plural(len(self.warnings), 'warning')} (pane 2)[/b]: "
                f"{escape(self.warnings[0])}",
                id="results-warning",
            )
        with TabbedContent(id="results-panes"):
            with TabPane("1 Tables", id="tables"), VerticalScroll():
                with Horizontal(id="results-tables"):
                    weights = WeightsTable(id="results-weights")
                    weights.border_title = "Weights (Table I)"
                    yield weights
                    table = deviations_table(self.result, len(self.drives))
                    deviations = Static(table, id="results-deviations")
                    deviations.border_title = "Deviations (Table II)"
                    yield deviations
                yield Static("", id="results-notes-text", markup=False)
            with TabPane("2 Explained", id="explained"), VerticalScroll():
                text = diagnosis_text(self.warnings, self.explanations)
                yield Static(text, id="results-diagnosis")
            with TabPane("3 d, κ", id="plots"), Container(classes="plots"):
                yield Plot("d [m]", x_unit="s", id="plot-d")
                yield Plot("κ [1/m]", x_unit="s", id="plot-kappa")
            with TabPane("4 Cost", id="cost"):
                yield Plot("cost J", x_unit="it.", id="plot-cost")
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
        self.query_one("#results-notes-text").display = bool(notes)
        d, kappa = drive_series(self.drives, result.runs_initial, result.runs_final, "tuned")
        self.query_one("#plot-d", Plot).set_series(d)
        self.query_one("#plot-kappa", Plot).set_series(kappa)
        history = [(0, result.cost_initial, result.cost_initial), *result.history]
        self.query_one("#plot-cost", Plot).set_series(cost_series(history))
        self._show_summary()

    def action_pane(self, pane: str) -> None:
        self.query_one(TabbedContent).active = pane

    def action_log_scale(self) -> None:
        plot = self.query_one("#plot-cost", Plot)
        plot.log_y = not plot.log_y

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
                self.exported, self.export_dir = path, path.absolute().parent
                self.post_message(Exported(path))
                self._show_summary()

        screen = ExportScreen(self.result, self.drives, self.config, self.export_dir)
        self.app.push_screen(screen, done)

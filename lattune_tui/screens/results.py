"""The outcome of a run, laid out like the paper's Tables I and II, with the final d and κ.

Start against tuned weights, the squared deviations from the recording and the
cost, what the tuner said when it stopped, and every note the engine left (for
example softened state bounds), so the engineer can judge the weights before
exporting them for the car. A log tuned in segments shows the engine's totals over
all of them, and its plots cover every segment. The engine's diagnosis (weights on
a bound, weights the drive does not determine, a gain within the noise) is shown
in words. Tables, explanations, d/κ and the cost per iteration are panes of their
own, so each gets the whole screen at 80×24. A campaign adds a pane with J per
drive, training and validation, and the generalisation gap.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

from rich.console import Group
from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Container, Horizontal, VerticalScroll
from textual.markup import escape
from textual.screen import Screen
from textual.widgets import Header, Static, TabbedContent, TabPane

from lattune_core import DriveLog, TuningResult
from lattune_core.campaign import cost_channels
from lattune_core.components import get_component

from ..format import change, display_path, duration, number, plural, sized, titled_path
from ..kpi_table import LIMIT_STYLES, kpi_table, limit_line, limit_state
from ..messages import Exported, RunRequest
from ..schedule_table import schedule_tables
from ..series import (
    cost_series,
    drive_series,
    lateral_acceleration_series,
    steer_column,
    steer_label,
    steer_name,
    steer_series,
)
from ..widgets.footer import Footer
from ..widgets.plot import Plot
from ..widgets.weights_table import WeightsTable
from .drive import drive_name, drive_notes
from .export import ExportScreen, export_format
from .run import compute_text, on_dask
from .styled_once import StyledOnce

DEVIATIONS = (("d", "Σ Δd²"), ("theta", "Σ Δθ²"), ("kappa", "Σ Δκ²"))


def deviations_table(result: TuningResult, segments: int = 1, parts: str = "segments") -> Table:
    """Table II: squared deviations from the recording and the cost, start against tuned.

    The engine sums them over the drive's segments (a campaign's training drives:
    ``parts``); the caption says so when there are several.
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
        table.add_row(label, sized(before), sized(after), change(before, after))
    if segments > 1:
        table.caption = f"sums over the {segments} {parts}"
        table.caption_justify = "left"
    return table


def drives_table(entries: Sequence[Mapping[str, Any]]) -> Table:
    """J per drive at the start and tuned weights, and J per sample (training drives first)."""
    table = Table(box=None, padding=(0, 0, 0, 1), show_edge=False)
    table.add_column("drive", no_wrap=True)
    table.add_column("role", no_wrap=True)
    for title in ("J start", "J tuned", "change", "J/sample"):
        table.add_column(title, justify="right", no_wrap=True)
    for e in entries:
        name = Path(e["path"]).name + (f" #{e['segment'] + 1}" if e["segment"] else "")
        worse = e["role"] == "validation" and not e["cost_final"] <= e["cost_initial"]
        table.add_row(
            name,
            e["role"],
            number(e["cost_initial"]),
            number(e["cost_final"]),
            # a drive the tuner never saw that got worse: the warning's sign, in bold
            Text(f"⚠ {change(e['cost_initial'], e['cost_final'])}", style="bold")
            if worse
            else change(e["cost_initial"], e["cost_final"]),
            number(e["cost_per_sample"], 3),
        )
    return table


def gap_text(sections: Mapping[str, Any]) -> str:
    """The validation's sums and the generalisation gap, in words."""
    validation = sections.get("validation")
    if validation is None:
        return (
            "No validation drives: give a drive the role validation (a manifest's role column) "
            "to see how the weights do on drives they were not tuned on."
        )
    gap = validation["gap"]
    warning = validation.get("warning")
    return (
        (f"[$text-warning]⚠ {escape(warning)}[/]\n" if warning else "")
        + f"validation J {number(validation['cost_initial'])} → "
        f"[b]{number(validation['cost_final'])}[/b] "
        f"({change(validation['cost_initial'], validation['cost_final'])}); "
        f"generalisation gap [b]{number(gap, 3)}[/b] "
        "(validation J per sample over training J per sample, at the tuned weights; "
        "near 1: the weights do as well on drives they never saw)"
    )


def folds_text(folds: Mapping[str, Any]) -> str:
    """The cross-validation in a few lines: each fold's validation J and gap, and how far
    the folds' tuned weights lie apart (the ``folds`` section, as ``--folds K`` prints it)."""
    lines = [f"[b]{folds['k']}-fold cross-validation[/b] (seed {folds['seed']}):"]
    for f in folds["folds"]:
        held = ", ".join(Path(p).name for p in f["validation"])
        lines.append(
            f"fold {f['fold']} (validated on {escape(held)}): validation J "
            f"{number(f['validation_cost_initial'])} → {number(f['validation_cost_final'])}"
            f" ({change(f['validation_cost_initial'], f['validation_cost_final'])}), "
            f"gap {number(f['gap'], 3)}"
        )
    spread = folds["spread"]["range_log10"]
    lines.append(
        "spread of the folds' tuned weights (decades): "
        + ", ".join(f"{name} {value:.2g}" for name, value in spread.items())
    )
    return "\n".join(lines)


# The Explained pane says what these mean in words; their numbers stay in the JSON
# (``std_weights``: the ml tuner's standard errors, ∞ for a weight the drive does not fix);
# the limits and the KPI objective are the summary's and the KPI pane's.
IN_WORDS = ("identifiability", "explain_s", "std_weights", "limits", "objective")
# SciPy's counts under the names they have beside the closed-loop runs of the summary
WORDS = {
    "nfev": "residual evaluations",
    "njev": "Jacobians",
    "normal_equations": "steps from the normal equations (JᵀJ, Jᵀr)",
}


def detail_lines(extra: Mapping[str, Any], prefix: str = "") -> list[str]:
    """The tuner's extra findings that read as one line each; matrices stay in the JSON."""
    lines = []
    for key, value in extra.items():
        if key in IN_WORDS:
            continue
        name = f"{prefix}{WORDS.get(key, key)}"
        if isinstance(value, bool):
            lines.append(f"{name}: {'yes' if value else 'no'}")
        elif isinstance(value, str):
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


def result_notes(
    result: TuningResult, drives: Sequence[DriveLog], names: Sequence[str] | None = None
) -> list[str]:
    """The notes of the drive and of the final runs, then the tuner's details, each once.

    A run's samples and times are its segment's own, so with several segments its notes
    say which one they are about.
    """
    notes = drive_notes(drives, named=names is not None)
    for runs in (result.runs_final, result.runs_initial):
        for i, run in enumerate(runs, 1):
            where = f"segment {i}: " if len(drives) > 1 else ""
            if names is not None:  # a campaign's drives go by their logs' names
                where = f"{names[i - 1]}: "
            notes += [where + n for n in run.notes if where + n not in notes]
    said = {k: v for k, v in result.extra.items() if k not in IN_WORDS}
    return notes + detail_lines(said)


def diagnosis_text(
    warnings: Sequence[str], explanations: Sequence[str], missing: str | None = None
) -> str:
    """The diagnosis as markup: the warnings first, each marked, then the explanations; the
    engine's reason (``missing``: TuningResult.no_diagnosis) when there is none."""
    lines = [f"[b $text-warning]⚠ {escape(w)}[/]" for w in warnings]
    lines += [f"• {escape(e)}" for e in explanations]
    reason = missing or "The diagnosis has no warnings and no explanations."
    return "\n".join(lines) or f"[i]{escape(reason)}[/i]"


def diagnosis_of(result: TuningResult) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The result's warnings and explanations (none when the diagnosis could not be made)."""
    diagnosis = result.diagnosis
    return (diagnosis.warnings, diagnosis.explanations) if diagnosis is not None else ((), ())


def shares_note(channels: Mapping[str, Any]) -> str:
    """Each cost channel's share of J at the start and tuned weights (on the training drives),
    so a J that is all Δd² (the paper's cost on most drives) is seen as such: the result
    document's ``cost_channels``, the engine's one computation that ``--batch`` prints too,
    named by the component's channels."""
    start, tuned = channels["share_initial"], channels["share_final"]
    parts = ", ".join(f"{n} {100 * start[n]:.3g} → {100 * tuned[n]:.3g} %" for n in start)
    return f"share of J (start → tuned): {parts}"


def kpi_pane(sections: Mapping[str, Any]) -> Group:
    """The KPI table with its better/worse marks, then each limit and the objective in
    one line (the result document's ``kpis``, ``limits`` and ``objective``)."""
    limits = dict(sections.get("limits", {}))
    parts: list[Any] = [kpi_table(dict(sections["kpis"]), title=None, marks=True, limits=limits)]
    parts += [
        Text(limit_line(name, entry), style=LIMIT_STYLES[limit_state(entry)])
        for name, entry in limits.items()
    ]
    if "objective" in sections:
        graded = sections["objective"]
        parts.append(
            Text(
                f"objective kpi: {number(graded['initial'])} → {number(graded['final'])} "
                f"(relative to the start's KPIs)"
            )
        )
    return Group(*parts)


# a limit's state in the summary, in the theme's words as the run's own state there
SUMMARY_STYLES = {
    "VIOLATED": "b $text-error",
    "active": "b $text-warning",
    "inactive": "$text-success",
}


def limits_summary(limits: Mapping[str, Mapping[str, Any]]) -> str:
    """Each limit's tuned value against it and its state, as markup on one line for the
    summary that every pane shows (the KPI pane has them in full)."""
    parts = []
    for name, entry in limits.items():
        state = limit_state(dict(entry))
        over = ">" if entry["value"] > entry["limit"] else "≤"
        text = f"{name} {entry['value']:.4g} {over} {entry['limit']:.4g} {entry['unit']} {state}"
        parts.append(f"[{SUMMARY_STYLES[state]}]{escape(text)}[/]")
    return f"[b]limits[/b]: {' · '.join(parts)} (pane 6)"


def violated(sections: Mapping[str, Any]) -> bool:
    """Whether the tuned weights break a limit: then the run is no success, whatever the
    tuner said."""
    return any(entry["violated"] for entry in sections.get("limits", {}).values())


class ResultsScreen(StyledOnce, Screen[None]):
    """What the run found, and the way out to a weight file."""

    HELP = """\
**Weights** compares the start weights with the tuned ones (the paper's Table I);
**Deviations** the sums of squared deviations from the recording and the cost J
(Table II), with the engine's notes. **Explained** says in words what the result
means: weights that ended on or near a bound, weights this drive does not
determine (and the range that fits as well), which weight matters most, and a gain
too small to tell from noise. **d, κ** shows the recording, the planner with the
start weights and with the tuned weights; **Cost** the cost per iteration (**l**:
log scale). **1**–**4** switch between them; **7** shows the steering angle δ (of a
component that steers by angle; one that commands curvature has its effort in κ) and the
lateral acceleration a_y = v²κ, recorded, start and tuned, the signals of the effort and
comfort KPIs. A campaign has **5 Drives**: J per drive
(training and validation) at the start and tuned weights, J per sample, and the
generalisation gap; its d, κ pane shows one training drive at a time (**n**: next).
**6 KPIs** shows what a controls engineer signs off: lateral and heading error,
steering rate and reversals, lateral acceleration and jerk, agreement with the
recording, for the start and tuned weights and the recording itself, each change
marked better or worse (~: within its sampling noise), and the limits the tuning
kept (docs/kpis.md); the summary names each limit and its state on every pane, and a
run whose tuned weights break one is *limit violated*, not finished. A component with
gain schedules (Apollo's LQR: its lateral and heading error schedulers) has
**8 Schedules**: each schedule's value at every knot speed, start against tuned. An
*interrupted* run keeps the best weights found before it was stopped. Every run is kept
in the history (**h**).

**e** exports the result (JSON with provenance, as `lattune-tui --batch` writes it,
or a ROS 2 parameter file), **t** (or Escape) goes back to the set-up to tune again, **o** opens
another log.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("e", "export", "Export", id="results.export"),
        Binding("t", "app.setup", "Tune", tooltip="tune again", id="results.again"),
        Binding("escape", "app.setup", "Back", show=False, id="results.back"),
        Binding("h", "app.history", "History", id="results.history"),
        Binding("o", "app.browse", "Open log", id="results.open"),
        Binding("l", "log_scale", "Log cost", show=False, id="results.log"),
        Binding("1", "pane('tables')", "Tables", show=False, id="results.tables"),
        Binding("2", "pane('explained')", "Explained", show=False, id="results.explained"),
        Binding("3", "pane('plots')", "d, κ", show=False, id="results.plots"),
        Binding("4", "pane('cost')", "Cost", show=False, id="results.cost"),
        Binding("5", "pane('drives')", "Drives", show=False, id="results.drives"),
        Binding("6", "pane('kpis')", "KPIs", show=False, id="results.kpis"),
        Binding("7", "pane('effort')", "δ, a_y", show=False, id="results.effort"),
        Binding("8", "pane('schedules')", "Schedules", show=False, id="results.schedules"),
        Binding("n", "next_drive", "Next drive", id="results.drive"),
    ]

    def __init__(
        self,
        result: TuningResult,
        request: RunRequest,
        sections: Mapping[str, Any],
        export_dir: Path | None = None,
        export_format: str = "json",
    ) -> None:
        super().__init__()
        self.result = result
        self.request = request
        self.sections = dict(sections)  # the result document's campaign keys
        self.drives: tuple[DriveLog, ...] = request.drives
        self.config = request.config
        self.many = len({d.path for d in request.campaign}) > 1
        self.shown = 0  # the training drive whose d and κ are plotted (campaigns)
        self.export_dir, self.export_format = export_dir, export_format  # the last export's
        self.exported: Path | None = None
        self.warnings, self.explanations = diagnosis_of(result)
        self.steer_column = steer_column(self.config.component)
        self.schedules = get_component(result.component).schedules_of(self.config.planner)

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
                    parts = "training drives" if self.many else "segments"
                    table = deviations_table(self.result, len(self.drives), parts)
                    deviations = Static(table, id="results-deviations")
                    deviations.border_title = "Deviations (Table II)"
                    yield deviations
                yield Static("", id="results-notes-text", markup=False)
            with TabPane("2 Explained", id="explained"), VerticalScroll():
                text = diagnosis_text(self.warnings, self.explanations, self.result.no_diagnosis)
                yield Static(text, id="results-diagnosis")
            with TabPane("3 d, κ", id="plots"), Container(classes="plots"):
                yield Plot("d [m]", x_unit="s", id="plot-d")
                yield Plot("κ [1/m]", x_unit="s", id="plot-kappa")
            with TabPane("4 Cost", id="cost"):
                yield Plot("cost J", x_unit="it.", id="plot-cost")
            if self.many:
                with TabPane("5 Drives", id="drives"), VerticalScroll():
                    table = Static(drives_table(self.sections["drives"]), id="results-drives-table")
                    table.border_title = "J per drive"
                    yield table
                    yield Static(gap_text(self.sections), id="results-gap")
                    if "folds" in self.sections:
                        yield Static(folds_text(self.sections["folds"]), id="results-folds")
            if "kpis" in self.sections:
                with TabPane("6 KPIs", id="kpis"), VerticalScroll():
                    yield Static(kpi_pane(self.sections), id="results-kpis")
            steer = steer_name(self.config.component)
            effort = "7 a_y" if self.steer_column is None else f"7 {steer}, a_y"
            with TabPane(effort, id="effort"), Container(classes="plots"):
                if self.steer_column is not None:
                    yield Plot(steer_label(self.config.component), x_unit="s", id="plot-steer")
                yield Plot("a_y = v²κ [m/s²]", x_unit="s", id="plot-lateral-acceleration")
            if self.schedules:
                with TabPane("8 Schedules", id="schedules"), VerticalScroll():
                    result = self.result
                    tables = schedule_tables(
                        self.schedules,
                        result.names,
                        result.initial_weights,
                        result.weights,
                        self.config.held,
                    )
                    yield Static(tables, id="results-schedules")
        yield Footer()

    def on_mount(self) -> None:
        result = self.result
        train = self.request.train
        head = f"Results · {result.method} · "
        width = self.app.size.width
        log = plural(len(train), "drive") if self.many else titled_path(train[0].path, width, head)
        self.sub_title = head + log
        self.query_one(WeightsTable).show(
            {"start": result.initial_weights, "tuned": result.weights},
            held=self.config.held,
            names=result.names,
        )
        names = [drive_name(d) for d in self.request.train] if self.many else None
        shares = self.sections.get("cost_channels") or cost_channels(
            result, self.drives, self.config.simulation().channels
        )  # a result not from run_campaign (a screen built by hand): the same computation
        notes = [
            shares_note(shares),
            *result_notes(result, self.drives, names),
        ]
        self.query_one("#results-notes-text", Static).update("\n".join(f"• {n}" for n in notes))
        self.query_one("#results-notes-text").display = bool(notes)
        self._show_curves()
        history = [(0, result.cost_initial, result.cost_initial), *result.history]
        self.query_one("#plot-cost", Plot).set_series(cost_series(history))
        self._show_summary()

    def _show_curves(self) -> None:
        """d, κ, δ and a_y recorded, start and tuned: every segment of a log, one drive of a
        campaign (its name over the first plot of each pane)."""
        result, drives = self.result, self.drives
        start, tuned = result.runs_initial, result.runs_final
        plot_d = self.query_one("#plot-d", Plot)
        first = self.query_one("#effort Plot", Plot)
        if self.many:
            i = self.shown
            drives, start, tuned = drives[i : i + 1], start[i : i + 1], tuned[i : i + 1]
            train = self.request.train
            which = f" · {i + 1}/{len(train)} {drive_name(train[i])}"
            plot_d.title = f"d [m]{which}"
            first.title = f"{first.title.partition(' · ')[0]}{which}"
        d, kappa = drive_series(drives, start, tuned, "tuned")
        plot_d.set_series(d)
        self.query_one("#plot-kappa", Plot).set_series(kappa)
        if self.steer_column is not None:
            steer = steer_series(drives, self.steer_column, start, tuned, "tuned")
            self.query_one("#plot-steer", Plot).set_series(steer)
        acceleration = lateral_acceleration_series(drives, start, tuned, "tuned")
        self.query_one("#plot-lateral-acceleration", Plot).set_series(acceleration)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "next_drive":
            return self.many
        if action == "pane" and parameters == ("drives",):
            return self.many
        if action == "pane" and parameters == ("kpis",):
            return "kpis" in self.sections
        if action == "pane" and parameters == ("schedules",):
            return bool(self.schedules)
        return True

    def action_next_drive(self) -> None:
        self.shown = (self.shown + 1) % len(self.drives)
        self._show_curves()
        if self.query_one(TabbedContent).active != "effort":  # δ and a_y stay in view
            self.action_pane("plots")

    def action_pane(self, pane: str) -> None:
        self.query_one(TabbedContent).active = pane

    def action_log_scale(self) -> None:
        plot = self.query_one("#plot-cost", Plot)
        plot.log_y = not plot.log_y

    def _show_summary(self) -> None:
        result = self.result
        state = "[b $warning]interrupted[/]" if result.interrupted else "[b $success]finished[/]"
        if violated(self.sections):
            state = "[b $error]limit violated[/]"
        lines = [
            f"{state} · [b]{result.method}[/b] on {self.config.backend} · "
            f"{plural(result.iterations, 'iteration')} · "
            f"{plural(result.evaluations, 'closed-loop run')} · "
            f"{duration(result.wall_s)}",
            f"J {number(result.cost_initial)} → [b]{number(result.cost_final)}[/b] "
            f"({change(result.cost_initial, result.cost_final)}) · {escape(result.message)}",
        ]
        if on_dask(dict(result.compute)):  # on this machine's threads goes unsaid
            lines.append(f"ran on {escape(compute_text(dict(result.compute)))}")
        if self.exported is not None:
            lines.append(f"exported to [b]{escape(display_path(self.exported))}[/b]")
        if self.sections.get("limits"):
            lines.append(limits_summary(self.sections["limits"]))
        self.query_one("#results-summary", Static).update("\n".join(lines))

    def action_export(self) -> None:
        def done(path: Path | None) -> None:
            if path is not None:
                self.exported, self.export_dir = path, path.absolute().parent
                self.export_format = export_format(path, self.result.component)
                self.post_message(Exported(path, self.result))
                self._show_summary()

        screen = ExportScreen(
            self.result,
            self.drives,
            self.config,
            self.export_dir,
            self.sections,
            fmt=self.export_format,
        )
        self.app.push_screen(screen, done)

"""The runs of the open log, newest first: pick two to compare, or start again from one.

Runs are kept by the app in the state directory (see :mod:`..history`), so the
list includes the runs of earlier sessions on the same file.
"""

from __future__ import annotations

from typing import ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.markup import escape
from textual.screen import Screen
from textual.widgets import DataTable, Header, Static

from ..format import duration, number, titled_path
from ..history import RunRecord
from ..messages import StartFrom
from ..session import Session
from ..widgets.footer import Footer
from .compare import CompareScreen
from .styled_once import StyledOnce

MARK = "●"


def when(record: RunRecord) -> str:
    """The run's start as ``2026-12-15 11:27`` (UTC, as stored)."""
    return record.started[:16].replace("T", " ")


def numbered(record: RunRecord, marked: list[int]) -> str:
    """The run's number, marked (``●``) for a comparison: one column for both."""
    return f"{MARK if record.number in marked else ' '}{record.number}"


def percent(change: float) -> str:
    return "-" if change != change else f"{100 * change:+.1f}%"


class HistoryScreen(StyledOnce, Screen[None]):
    """Every kept run of this log."""

    HELP = """\
Every run of this log that finished or was stopped, in this session and earlier
ones (the log is recognised by its SHA-256, wherever it lies), newest first.

**Space** marks a run (two at most), **c** (or Enter) compares the two marked runs
side by side, or the marked one with the highlighted one: weights, Table II and d/κ
over the recording. **w** starts the set-up from the highlighted run and goes there:
its tuned weights as the start, its bounds, held weights and tuner. Escape goes back.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("space", "mark", "Mark", id="history.mark"),
        Binding("c,enter", "compare", "Compare", id="history.compare"),
        Binding(
            "w",
            "start_from",
            "Start from",
            tooltip="start the set-up from this run: its weights, bounds and tuner",
            id="history.start",
        ),
        Binding("escape", "app.pop_screen", "Back", id="history.back"),
    ]

    def __init__(self, session: Session) -> None:
        super().__init__()
        self.session = session
        self.records = list(reversed(session.runs))
        self.marked: list[int] = []  # run numbers, in the order marked

    def compose(self) -> ComposeResult:
        yield Header()
        table: DataTable[str | Text] = DataTable(id="history-table", cursor_type="row")
        table.border_title = "Runs"
        yield table
        yield Static("", id="history-details")
        yield Footer()

    def on_mount(self) -> None:
        head = "History · "
        log = self.session.log or ""
        self.sub_title = head + titled_path(log, self.app.size.width, head)
        table = self.query_one(DataTable)
        # runs of several components (a day's): which one each tuned, the date's year
        # left to the details line so that the table keeps to 80 columns
        mixed = len({record.component for record in self.records}) > 1
        stopped = any(record.interrupted for record in self.records)
        for label in (
            "#",  # and the mark, before the number
            "UTC" if mixed else "started (UTC)",
            *(("component",) if mixed else ()),
            "tuner",
            "J start → tuned",
            "change",
            "it.",
            "time",
            *(("",) if stopped else ()),
        ):
            table.add_column(label)
        for record in self.records:
            table.add_row(
                numbered(record, self.marked),
                when(record)[5:] if mixed else when(record),
                *((record.component,) if mixed else ()),
                record.tuner,
                f"{number(record.cost_initial)} → {number(record.cost_final)}",
                percent(record.change),
                str(record.iterations),
                duration(record.wall_s),
                *(("stopped" if record.interrupted else "",) if stopped else ()),
                key=str(record.number),
            )
        if not self.records:
            self.query_one("#history-details", Static).update(
                "No runs of this log yet: Ctrl+R on the set-up starts one."
            )
        table.focus()
        self._show_details()

    def _highlighted(self) -> RunRecord | None:
        table = self.query_one(DataTable)
        if not self.records:
            return None
        return self.records[min(table.cursor_row, len(self.records) - 1)]

    def _by_number(self, n: int) -> RunRecord:
        return next(r for r in self.records if r.number == n)

    def on_data_table_row_highlighted(self) -> None:
        self._show_details()

    def _show_details(self) -> None:
        record = self._highlighted()
        if record is None:
            return
        weights = " ".join(
            f"{name} {number(w)}" for name, w in zip(record.names, record.weights, strict=True)
        )
        lines = [
            f"[b]#{record.number} {record.component} · {record.tuner}[/b] · {when(record)} · "
            f"{escape(record.message)}",
            f"tuned: {weights}",
            *(f"[$text-warning]⚠ {escape(w)}[/]" for w in record.warnings),
        ]
        if len(self.marked) == 1:
            lines.append(f"marked: #{self.marked[0]}; c compares it with the highlighted run")
        self.query_one("#history-details", Static).update("\n".join(lines))

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in ("mark", "start_from"):
            return bool(self.records)
        if action == "compare":
            return len(self.records) >= 2
        return True

    def action_mark(self) -> None:
        record = self._highlighted()
        if record is None:
            return
        if record.number in self.marked:
            self.marked.remove(record.number)
        else:
            self.marked = [*self.marked, record.number][-2:]
        table = self.query_one(DataTable)
        for other in self.records:
            cell = numbered(other, self.marked)
            table.update_cell(str(other.number), table.ordered_columns[0].key, cell)
        self._show_details()

    def pair(self) -> tuple[RunRecord, RunRecord] | None:
        """The two marked runs, or the marked one and the highlighted one (older first)."""
        numbers = list(self.marked)
        highlighted = self._highlighted()
        if len(numbers) < 2 and highlighted is not None and highlighted.number not in numbers:
            numbers.append(highlighted.number)
        if len(numbers) < 2:
            return None
        a, b = sorted(numbers)
        return self._by_number(a), self._by_number(b)

    def action_compare(self) -> None:
        pair = self.pair()
        if pair is None:
            self.notify(
                "mark a run with Space, then highlight another (or mark two)", title="Compare"
            )
            return
        self.app.push_screen(CompareScreen(self.session, *pair))

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        event.stop()
        self.action_compare()

    def action_start_from(self) -> None:
        record = self._highlighted()
        if record is not None:
            self.post_message(StartFrom(record))

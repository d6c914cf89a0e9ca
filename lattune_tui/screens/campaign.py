"""The marked logs before they open as a campaign: each log's role and group, as a manifest
would give them (``role`` = train / validation, ``group``), chosen in the app.

A validation log is scored after the run and never tuned on; a group keeps logs together
in cross-validation's folds (by default each log is its own group). Enter opens the
campaign with these; a campaign needs a training log.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import Screen
from textual.widgets import DataTable, Header, Static

from lattune_core.campaign import LogEntry

from ..format import display_path, plural
from ..messages import CampaignChosen
from ..roles import OTHER_ROLE
from ..widgets.footer import Footer
from ..widgets.group_field import GroupField, asking
from .styled_once import StyledOnce

OPENS = "Enter opens the campaign; v: train or validation, g: the group of the log."


@dataclass(frozen=True)
class Row:
    """One marked log with its role and group ("": its own)."""

    path: Path
    role: str = "train"
    group: str = ""

    def entry(self) -> LogEntry:
        return LogEntry(self.path, self.group or None, self.role)  # type: ignore[arg-type]


class CampaignScreen(StyledOnce, Screen[None]):
    """Roles and groups of the marked logs, then open them as one campaign."""

    HELP = """\
The logs you marked, to be opened as one campaign. **v** makes the highlighted log a
*validation* log (scored after the run with the tuned weights, never tuned on) or a
training log again. **g** names its *group* (type it, Enter): logs of one group stay
together when the set-up's folds cross-validate; blank, a log is its own group.
**Enter** on the list opens the campaign (it needs a training log); Escape goes back to
the tree with the marks kept. A manifest (`.toml` with `[[drive]]` tables) says the same
in a file.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("v", "toggle_role", "Train/validate", id="campaign.role"),
        Binding("g", "edit_group", "Group", id="campaign.group"),
        Binding("escape", "back", "Back", id="campaign.back"),
    ]

    def __init__(self, paths: tuple[Path, ...]) -> None:
        super().__init__()
        self.rows = [Row(path) for path in paths]

    def compose(self) -> ComposeResult:
        yield Header()
        with Vertical(id="campaign-form") as form:
            form.border_title = f"Campaign of {plural(len(self.rows), 'log')}"
            yield DataTable(id="campaign-table", cursor_type="row", zebra_stripes=True)
            yield GroupField("campaign-group")
            yield Static("", id="campaign-status", markup=False)
        yield Footer()

    def on_mount(self) -> None:
        self.sub_title = "Campaign · roles and groups"
        table = self.query_one(DataTable)
        table.add_columns("log", "role", "group")
        self._fill()
        table.focus()
        self._status(OPENS)

    def _fill(self) -> None:
        table = self.query_one(DataTable)
        cursor = table.cursor_row
        table.clear()
        for row in self.rows:
            table.add_row(display_path(row.path), row.role, row.group or "its own")
        table.move_cursor(row=cursor)

    def _status(self, text: str, *, error: bool = False) -> None:
        status = self.query_one("#campaign-status", Static)
        status.update(text)
        status.set_class(error, "-error")

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in ("toggle_role", "edit_group"):  # the table's keys, not the group field's
            return not self.query_one(GroupField).is_open
        return True

    def action_toggle_role(self) -> None:
        index = self.query_one(DataTable).cursor_row
        row = self.rows[index]
        self.rows[index] = replace(row, role=OTHER_ROLE[row.role])
        self._fill()

    def action_edit_group(self) -> None:
        row = self.rows[self.query_one(DataTable).cursor_row]
        self.query_one(GroupField).ask(row.group)
        self.refresh_bindings()
        self._status(asking(row.path.name))

    @on(GroupField.Given)
    def _group_given(self, event: GroupField.Given) -> None:
        event.stop()
        table = self.query_one(DataTable)
        index = table.cursor_row
        self.rows[index] = replace(self.rows[index], group=event.group)
        self._fill()
        table.focus()
        self.refresh_bindings()
        self._status(OPENS)

    @on(DataTable.RowSelected)
    def _open(self, event: DataTable.RowSelected) -> None:
        event.stop()
        if not any(row.role == "train" for row in self.rows):
            self._status("a campaign needs a training log: v makes one train again", error=True)
            return
        entries = tuple(row.entry() for row in self.rows)
        self.app.post_message(CampaignChosen(tuple(r.path for r in self.rows), entries))
        self.dismiss()

    def action_back(self) -> None:
        """Back to the tree: the group being typed is dropped, the marks are kept."""
        if self.query_one(GroupField).is_open:
            self.query_one(GroupField).close()
            self.query_one(DataTable).focus()
            self.refresh_bindings()
            self._status(OPENS)
            return
        self.dismiss()

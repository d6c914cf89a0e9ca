"""The group of one log of a campaign, typed under its table.

Logs of one group stay together in cross-validation's folds; blank, a log is its own
group. The marked logs' roles screen and the opened campaign's drive summary both ask
for it the same way: ``g`` shows the field with the log's group, Enter gives it, Escape
keeps the old one; the table's keys wait while it is open.
"""

from __future__ import annotations

from dataclasses import dataclass

from textual import on
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.message import Message
from textual.widgets import Input, Label

from .field import Field


def asking(log: str) -> str:
    """What the screen says while the field is open for ``log``."""
    return f"Enter: the group of {log} (blank: its own); Escape: keep it"


class GroupField(Horizontal):
    """A one-line form for a log's group, hidden until :meth:`ask`."""

    DEFAULT_CSS = """
    GroupField { height: auto; padding: 0 1; }
    """

    @dataclass
    class Given(Message):
        """The group typed (stripped; "" for the log's own) for the log asked about."""

        group: str

    def __init__(self, field_id: str, *, id: str | None = None) -> None:
        super().__init__(classes="form-row", id=id)
        self.field_id = field_id

    def compose(self) -> ComposeResult:
        yield Label("group", classes="form-label")
        yield Field("", compact=True, placeholder="its own", id=self.field_id)

    def on_mount(self) -> None:
        self.display = False

    @property
    def is_open(self) -> bool:
        return bool(self.display)

    def ask(self, group: str) -> None:
        """Show the field with the log's present group ("" for its own), focused."""
        field = self.query_one(Field)
        field.value = group
        self.display = True
        field.focus()

    def close(self) -> None:
        self.display = False

    @on(Input.Submitted)
    def _given(self, event: Input.Submitted) -> None:
        event.stop()
        self.close()
        self.post_message(self.Given(event.value.strip()))

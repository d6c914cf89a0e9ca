"""A yes/no question in a modal, for the few actions that cannot be undone (overwriting a file)."""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Static

from ..widgets.footer import Footer
from .styled_once import StyledOnce


class ConfirmScreen(StyledOnce, ModalScreen[bool]):
    """Dismissed with True for y, False for n or Escape; the default answer is no."""

    HELP = "Press **y** to go ahead, **n** or Escape to keep things as they are."

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "answer(True)", "Yes", id="confirm.yes"),
        Binding("n,escape", "answer(False)", "No", id="confirm.no"),
    ]

    def __init__(self, title: str, question: str) -> None:
        super().__init__()
        self.title_text = title
        self.question = question

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog") as dialog:
            dialog.border_title = self.title_text
            yield Static(self.question, id="question", markup=False)
            yield Static("[b]y[/b] yes   [b]n[/b] no", id="answers")
        yield Footer()

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)

"""Ask for a file path in a modal: where to load a config from or save it to."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Input, Static

from ..widgets.field import Field
from ..widgets.footer import Footer
from .styled_once import StyledOnce


class PathPrompt(StyledOnce, ModalScreen[Path | None]):
    """Dismissed with the typed path (``~`` expanded) on Enter, None on Escape."""

    HELP = "Type a path (relative to the working directory, or absolute) and press Enter."

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape", "cancel", "Cancel", id="path.cancel")
    ]

    def __init__(self, title: str, value: str, hint: str) -> None:
        super().__init__()
        self.title_text = title
        self.value = value
        self.hint = hint

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog") as dialog:
            dialog.border_title = self.title_text
            yield Field(self.value, id="prompt-path", select_on_focus=False)
            yield Static(self.hint, id="prompt-hint", markup=False)
        yield Footer()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        text = event.value.strip()
        if text:
            self.dismiss(Path(text).expanduser())

    def action_cancel(self) -> None:
        self.dismiss(None)

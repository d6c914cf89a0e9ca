"""Help for the screen underneath: what it is for, and every key that works there."""

from __future__ import annotations

from typing import ClassVar

from rich.table import Table
from textual.app import App, ComposeResult
from textual.binding import ActiveBinding, Binding, BindingType
from textual.containers import VerticalScroll
from textual.screen import ModalScreen, Screen
from textual.widgets import Markdown, Static

from ..widgets.footer import Footer
from .styled_once import StyledOnce


def user_bindings(screen: Screen[object]) -> list[ActiveBinding]:
    """The bindings a user looks for: those the footer shows, and the app's own (Quit).

    Leaves out the inputs' editing keys and the system bindings.
    """
    return [
        active
        for active in screen.active_bindings.values()
        if not active.binding.system
        and active.binding.description
        and (active.binding.show or isinstance(active.node, App))
    ]


def key_rows(screen: Screen[object]) -> list[tuple[str, str]]:
    """The user's bindings of ``screen`` as (keys, description), one row per action."""
    rows: dict[tuple[str, str], list[str]] = {}
    for active in user_bindings(screen):
        binding = active.binding
        key = screen.app.get_key_display(binding)
        keys = rows.setdefault((binding.description, binding.action), [])
        if key not in keys:
            keys.append(key)
    return [
        (", ".join(keys), description)
        for (description, _), keys in sorted(rows.items(), key=lambda item: item[0][0].lower())
    ]


class HelpScreen(StyledOnce, ModalScreen[None]):
    """Opened by ? or F1 from any screen."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape,q,question_mark,f1", "dismiss", "Close help", id="help.close")
    ]

    def __init__(self, screen: Screen[object]) -> None:
        super().__init__()
        topic = getattr(screen, "help_topic", None)  # a screen whose help depends on its state
        self.topic = topic() if callable(topic) else getattr(screen, "HELP", None) or ""
        self.rows = key_rows(screen)
        self.screen_name = screen.sub_title or screen.app.title

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="dialog") as dialog:
            dialog.border_title = f"Help · {self.screen_name}"
            yield Markdown(self.topic, id="help-topic")
            yield Static("[b]Keys[/b]", id="help-keys-title")
            keys = Table.grid(padding=(0, 2))
            keys.add_column(style="bold", no_wrap=True)
            keys.add_column()
            for row in self.rows:
                keys.add_row(*row)
            yield Static(keys, id="help-keys")
            yield Static(
                "Tab and Shift+Tab move between fields and panels. "
                "Ctrl+P lists every action in the command palette. Ctrl+Q quits.",
                id="help-footnote",
            )
        yield Footer()

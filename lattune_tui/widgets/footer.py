"""Textual's footer, without restyling each of its keys twice whenever it is rebuilt.

The footer is rebuilt at every focus change (the keys that apply change with the
focus). Textual's ``FooterKey`` starts compact and is then bound to the footer's
own ``compact`` (not compact here), so each new key but the palette's gained the ``-compact`` class
and lost it again, and both changes restyled it: a fifth of the set-up screen's
style work went into that. Here each key starts as the footer is, so neither
change happens; what is shown is the same.
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.widgets import Footer as TextualFooter
from textual.widgets._footer import FooterKey


class Footer(TextualFooter):
    """The key bindings of the screen, as Textual's footer shows them."""

    def compose(self) -> ComposeResult:
        for widget in super().compose():
            # Textual binds every key but the palette's to the footer's compact
            if isinstance(widget, FooterKey) and not widget.has_class("-command-palette"):
                widget.set_reactive(FooterKey.compact, self.compact)
            yield widget

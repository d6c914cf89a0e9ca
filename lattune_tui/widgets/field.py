"""The app's text input: an Input that leaves ``?`` to the help key.

Textual lets a focused Input take every printable key, even one an app binds
with priority, so ``?`` was typed into the field instead of opening help. No
number, path or name the app asks for needs a ``?``.
"""

from __future__ import annotations

from textual.widgets import Input

HELP_CHARACTER = "?"


class Field(Input):
    """An Input for the app's forms and paths; ``?`` opens help instead of being typed."""

    def check_consume_key(self, key: str, character: str | None) -> bool:
        return character != HELP_CHARACTER and super().check_consume_key(key, character)

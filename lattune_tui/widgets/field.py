"""The app's text input: an Input that leaves ``?`` to the help key and keeps keys in order.

Textual lets a focused Input take every printable key, even one an app binds
with priority, so ``?`` was typed into the field instead of opening help. No
number, path or name the app asks for needs a ``?``.

An Input's own bindings (Backspace, Ctrl+U, the arrows) ran where Textual runs
every non-priority binding: at the App, after the key had bubbled up through
each of the field's containers, while a typed character is inserted by the field
at once. Keys that came in a burst (fast typing, a held Backspace) were then
applied out of order: Backspaces sent before ``/tmp/x/out/tt.yaml`` deleted its
last characters instead of the old text. A field runs every binding of its keys
itself, as they arrive: its own, and those of its screen and the app (F3 then
Enter, queued together, must open the tuner list, not submit the field F3 left).

A key typed before the field's screen was shown (a screen that keeps when, as
``ready_at``: the set-up takes seconds to build) is not typed: it was meant for
the screen before, and ``0.7`` landed in the first start value.
"""

from __future__ import annotations

from textual import events
from textual.widgets import Input

HELP_CHARACTER = "?"


class Field(Input):
    """An Input for the app's forms and paths; ``?`` opens help instead of being typed."""

    def check_consume_key(self, key: str, character: str | None) -> bool:
        return character != HELP_CHARACTER and super().check_consume_key(key, character)

    async def _on_key(self, event: events.Key) -> None:
        """A bound key acts here, in turn with the characters around it: the field's own
        (Backspace, Ctrl+U, Enter) and the screen's or the app's (F3, Tab) alike, so a key
        that moves the focus takes effect before the keys queued behind it reach the field.

        Textual then calls Input's own handler, which types a printable key.
        """
        ready_at = getattr(self.screen, "ready_at", 0.0)
        if ready_at is None or event.time < ready_at:
            event.stop()
            event.prevent_default()
            return
        if event.is_printable:
            return
        active = self.screen.active_bindings.get(event.key)
        if active is not None and active.enabled:
            event.stop()
            event.prevent_default()
            await self.app.run_action(active.binding.action, active.node)

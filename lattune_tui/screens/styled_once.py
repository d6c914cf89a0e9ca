"""Screens styled once when they open, not three times.

Textual styles a new screen's widgets as they mount. It then styles the whole screen
again on its first Resize, which gives it the ``-narrow`` or ``-wide`` class of the
app's ``HORIZONTAL_BREAKPOINTS``, and a third time on its first ``ScreenResume``.
Each pass is a tenth to a third of a second of the UI thread on the set-up screen
(180 widgets), so opening a screen stalled the app (and a slow SSH link) twice for
nothing: the mount's styling is already the right one when the width class is there
from the start.
"""

from __future__ import annotations

from typing import Any

from textual import events
from textual.screen import Screen


def width_class(screen: Screen[Any], width: int) -> str | None:
    """The class Textual's breakpoints give ``screen`` at ``width`` columns."""
    breakpoints = screen.HORIZONTAL_BREAKPOINTS
    if breakpoints is None:
        breakpoints = screen.app.HORIZONTAL_BREAKPOINTS
    for least, name in sorted(breakpoints or [], reverse=True):
        if width >= least:
            return name
    return None


class StyledOnce:
    """Mixed into a screen (before ``Screen``): its width class when made, and no restyle
    when it is first shown. Later resumes (coming back to it) restyle as Textual does."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        assert isinstance(self, Screen)
        self._shown = False
        name = width_class(self, self.app.size.width)
        if name is not None:
            self.add_class(name, update=False)

    def on_screen_resume(self, event: events.ScreenResume) -> None:
        # called before Screen's own handler, which restyles when it is told to
        if not self._shown:
            self._shown = True
            event.refresh_styles = False

"""Check boxes and radio buttons whose state reads as text: ``[x]``/``[ ]``, ``(•)``/``( )``.

Textual's own show their state by colour alone, which is lost under ``NO_COLOR``
and on monochrome terminals; these also fit a one-line form row.
"""

from __future__ import annotations

from textual.content import Content
from textual.geometry import Size
from textual.style import Style
from textual.widgets import Checkbox, RadioButton


def _toggle(marks: str, value: bool, style: Style, label: Content) -> Content:
    """``marks`` is left, on, off, right: ``[x] label`` or ``[ ] label``."""
    left, on, off, right = marks
    button = Content.assemble(left, (on if value else off, style), right)
    return Content.assemble(button, " ", label) if label else button


def _width(label: Content) -> int:
    return 3 + (1 + label.cell_length if label else 0)


class TickBox(Checkbox):
    """A check box that reads ``[x]`` when on and ``[ ]`` when off."""

    def render(self) -> Content:
        return _toggle("[x ]", self.value, self.get_visual_style("toggle--button"), self.label)

    def get_content_width(self, container: Size, viewport: Size) -> int:
        return _width(self.label)


class TickRadio(RadioButton):
    """A radio button that reads ``(•)`` when chosen and ``( )`` when not."""

    def render(self) -> Content:
        return _toggle("(• )", self.value, self.get_visual_style("toggle--button"), self.label)

    def get_content_width(self, container: Size, viewport: Size) -> int:
        return _width(self.label)

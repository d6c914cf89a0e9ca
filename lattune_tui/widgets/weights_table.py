"""A read-only table of parameter vectors side by side (start, best, current, tuned).

Autoware's MPC has 18 weights named up to 40 characters long
(``low_curvature_steering_input_squared_vel``): at 80 columns a table that keeps every
name on one line leaves its numbers a few cells, cut to ``63…``. So the table is laid
out at the width it is drawn at: each value in :data:`VALUE_WIDTH` characters
(:func:`~..format.sized`), the names wrapped at their underscores into what is left,
and, given a height it must fit, the held parameters (their values never change)
summed up in the caption instead of listed, then as many free ones as fit, the caption
saying how many more the results list.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from rich.console import Console, ConsoleOptions, RenderResult
from rich.measure import Measurement
from rich.table import Table
from textual.widgets import Static

from ..format import plural, sized, wrap_name

VALUE_WIDTH = 7  # 8.93e-3, 0.02514, 70.5839
HELD_NOTE = "* held at the start value"


@dataclass(frozen=True)
class WeightsGrid:
    """The table as a renderable that knows its width only when drawn (Rich asks it)."""

    columns: Mapping[str, np.ndarray | None]
    held: tuple[str, ...]
    names: tuple[str, ...]
    max_lines: int | None = None  # the height to fit (None: list every parameter)

    def is_held(self, name: str) -> bool:
        return name in self.held or name.split("@")[0] in self.held

    def cells(self, i: int) -> list[str]:
        return [
            "-" if w is None or i >= len(w) else sized(float(w[i]), VALUE_WIDTH)
            for w in self.columns.values()
        ]

    def values_width(self) -> int:
        """Every column but the names': a space of padding, then the value or its title."""
        return sum(1 + max(VALUE_WIDTH, len(title)) for title in self.columns)

    def __rich_measure__(self, console: Console, options: ConsoleOptions) -> Measurement:
        """As wide as the longest name on one line needs, as narrow as 8 cells of name."""
        label = max((len(n) + self.is_held(n) for n in self.names), default=6)
        widest = 1 + max(label, len("weight")) + self.values_width()
        return Measurement(min(9 + self.values_width(), widest), widest)

    def table(self, width: int, rows: Sequence[int], caption: str) -> Table:
        name_width = max(width - self.values_width() - 1, 8)  # less the names' padding
        table = Table(box=None, padding=(0, 0, 0, 1), show_edge=False)
        table.add_column("weight", no_wrap=True)
        for title in self.columns:
            table.add_column(title, justify="right", no_wrap=True, min_width=VALUE_WIDTH)
        for i in rows:
            name = self.names[i]
            mark = "*" if self.is_held(name) else ""
            table.add_row(wrap_name(name + mark, name_width), *self.cells(i))
        if caption:
            table.caption = caption
            table.caption_justify = "left"
        return table

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        width, limit = options.max_width, self.max_lines
        every = list(range(len(self.names)))
        held = [i for i in every if self.is_held(self.names[i])]
        table = self.table(width, every, HELD_NOTE if held else "")
        if limit is None or self.height(console, options, table) <= limit:
            yield table
            return
        # the held ones (constant) go into the caption, then the last free ones
        free = [i for i in every if i not in held]
        shown = free
        while True:
            left = len(free) - len(shown)
            parts = [f"{left} more"] if left else []
            parts += [f"{len(held)} held"] if held else []
            caption = f"+ {', '.join(parts)} (results list all)" if left else ""
            if held and not left:
                caption = f"+ {plural(len(held), 'held weight')} at the start values"
            table = self.table(width, shown, caption)
            if len(shown) <= 1 or self.height(console, options, table) <= limit:
                yield table
                return
            shown = shown[:-1]

    @staticmethod
    def height(console: Console, options: ConsoleOptions, table: Table) -> int:
        return len(console.render_lines(table, options.update(height=None), pad=False))


class WeightsTable(Static):
    """One row per parameter (θ: the weights, per knot when scheduled, then tuned plant
    parameters), one column per named vector; ``-`` where not known yet."""

    def show(
        self,
        columns: Mapping[str, np.ndarray | None],
        held: tuple[str, ...],
        names: tuple[str, ...],
        max_lines: int | None = None,
    ) -> None:
        """Held parameters are marked ``*`` (a weight's name holds it at every knot); with
        ``max_lines``, they are left out when listing them would not fit."""
        self.update(WeightsGrid(dict(columns), tuple(held), tuple(names), max_lines))

"""A read-only table of weight vectors side by side (start, best, current, tuned)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from rich.table import Table
from textual.widgets import Static

from lattune_core import WEIGHT_NAMES

from ..format import number


class WeightsTable(Static):
    """One row per weight, one column per named weight vector; ``-`` where not known yet."""

    def show(self, columns: Mapping[str, np.ndarray | None], held: tuple[str, ...] = ()) -> None:
        """Held weights are marked ``*``; they keep their start value."""
        table = Table(box=None, padding=(0, 0, 0, 1), show_edge=False)
        table.add_column("weight", no_wrap=True)
        for title in columns:
            table.add_column(title, justify="right", no_wrap=True)
        for i, name in enumerate(WEIGHT_NAMES):
            cells = ["-" if w is None else number(float(w[i])) for w in columns.values()]
            table.add_row(name + ("*" if name in held else ""), *cells)
        if held:
            table.caption = "* held at the start value"
            table.caption_justify = "left"
        self.update(table)

"""A read-only table of parameter vectors side by side (start, best, current, tuned)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from rich.table import Table
from textual.widgets import Static

from ..format import number


class WeightsTable(Static):
    """One row per parameter (θ: the weights, per knot when scheduled, then tuned plant
    parameters), one column per named vector; ``-`` where not known yet."""

    def show(
        self,
        columns: Mapping[str, np.ndarray | None],
        held: tuple[str, ...],
        names: tuple[str, ...],
    ) -> None:
        """Held parameters are marked ``*`` (a weight's name holds it at every knot)."""
        table = Table(box=None, padding=(0, 0, 0, 1), show_edge=False)
        table.add_column("weight", no_wrap=True)
        for title in columns:
            table.add_column(title, justify="right", no_wrap=True)
        for i, name in enumerate(names):
            cells = [
                "-" if w is None or i >= len(w) else number(float(w[i])) for w in columns.values()
            ]
            is_held = name in held or name.split("@")[0] in held
            table.add_row(name + ("*" if is_held else ""), *cells)
        if held:
            table.caption = "* held at the start value"
            table.caption_justify = "left"
        self.update(table)

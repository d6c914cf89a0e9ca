"""A component's gain schedules (Apollo's schedulers: a ratio per knot speed) as tables of
speed against the start and tuned values, one table per schedule, from the contract's
``gain_schedules``: any component that declares schedules gets them."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from rich.columns import Columns
from rich.console import Group
from rich.table import Table
from rich.text import Text

from lattune_core.components import GainSchedule

from .format import change, number

HELD_NOTE = "* held at the start value"


def schedule_table(
    schedule: GainSchedule,
    names: Sequence[str],
    start: np.ndarray,
    tuned: np.ndarray,
    held: Sequence[str],
) -> Table:
    """One row per knot: its speed, the value it started from and was tuned to (θ's
    entries by ``names``), and the change; a held knot is marked ``*``."""
    table = Table(title=schedule.label, box=None, padding=(0, 0, 0, 1), show_edge=False)
    table.add_column(Text("v [m/s]"), justify="right", no_wrap=True)
    for title in ("start", "tuned", "change"):
        table.add_column(title, justify="right", no_wrap=True)
    for speed, name in zip(schedule.speeds, schedule.parameters, strict=True):
        i = list(names).index(name)
        before, after = float(start[i]), float(tuned[i])
        mark = "*" if name in held else ""
        table.add_row(f"{speed:g}", number(before) + mark, number(after), change(before, after))
    return table


def schedule_tables(
    schedules: Sequence[GainSchedule],
    names: Sequence[str],
    start: np.ndarray,
    tuned: np.ndarray,
    held: Sequence[str],
) -> Group:
    """Each schedule's table, side by side where the width allows, and what ``*`` means
    where a knot is held."""
    tables = [schedule_table(s, names, start, tuned, held) for s in schedules]
    marked = any(name in held for s in schedules for name in s.parameters)
    return Group(Columns(tables, padding=(0, 4)), *([Text(HELD_NOTE)] if marked else []))

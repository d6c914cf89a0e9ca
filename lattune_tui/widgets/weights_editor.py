"""The editable table of the component's weights: start value (one per speed knot when the weights
are scheduled), lower and upper bound, held or free.

Every edit is checked at once, cell by cell (a positive number) and row by row
(lower < start < upper, at every knot), and the reasons are listed under the
table, so the engine never sees bounds it would refuse. With a speed schedule the
rows stay the weights and the start values get a column per knot (``@5``, ``@15``):
the config's ``[schedule.start]``. The rows are the bounds' names (the paper planner's
five weights, or another component's); a weight searched linearly (an Autoware weight
whose default is 0) may be 0 and start on a bound, as :class:`WeightBounds` allows.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from textual.app import ComposeResult
from textual.containers import Grid
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Checkbox, Input, Label, Static

from lattune_core import WeightBounds

from ..format import editable
from .field import Field
from .toggles import TickBox

COLUMNS = ("start", "lower", "upper")


def parse_weight(text: str, positive: bool = True) -> float:
    """A weight or bound: a positive (else non-negative) finite number, or ValueError."""
    try:
        value = float(text.strip())
    except ValueError:
        raise ValueError("not a number") from None
    if not math.isfinite(value):
        raise ValueError("not a finite number")
    if positive and value <= 0:
        raise ValueError("must be positive")
    if value < 0:
        raise ValueError("must not be negative")
    return value


def row_problems(
    name: str,
    texts: Mapping[str, str],
    exact_values: Mapping[str, float] | None = None,
    log: bool = True,
) -> tuple[list[str], set[str]]:
    """What is wrong with one weight's row, and which of its cells to mark; ``texts`` has
    ``lower``, ``upper`` and one or more start columns (``start``, or ``@v`` per knot).

    ``exact_values`` are the values behind cells whose shortened text is unedited; a
    weight not searched in ``log`` space may be 0 and start on a bound.
    """
    values: dict[str, float] = dict(exact_values or {})
    problems: list[str] = []
    bad: set[str] = set()
    for column, text in texts.items():
        if column in values:
            continue
        try:
            values[column] = parse_weight(text, positive=log)
        except ValueError as exc:
            problems.append(f"{name} {column}: {exc}")
            bad.add(column)
    if bad:
        return problems, bad
    lower, upper = values["lower"], values["upper"]
    if not lower < upper:
        problems.append(f"{name}: lower ({lower:g}) must be below upper ({upper:g})")
        return problems, {"lower", "upper"}
    for column, start in values.items():
        if column in ("lower", "upper"):
            continue
        at = "" if column == "start" else f" {column}"
        if not log and lower <= start <= upper:
            continue
        if not lower < start:
            problems.append(f"{name}: start{at} ({start:g}) must be above lower ({lower:g})")
            bad |= {"lower", column}
        elif not start < upper:
            problems.append(f"{name}: start{at} ({start:g}) must be below upper ({upper:g})")
            bad |= {column, "upper"}
    return problems, bad


class WeightsEditor(Widget):
    """Start (per knot), lower and upper value per weight, and whether it is held."""

    @dataclass
    class Changed(Message):
        """A cell was edited; ``editor.problems`` lists what is wrong, if anything."""

        editor: WeightsEditor

        @property
        def control(self) -> WeightsEditor:
            return self.editor

    def __init__(
        self,
        bounds: WeightBounds,
        held: tuple[str, ...],
        *,
        speeds: tuple[float, ...] = (),
        starts: Mapping[str, tuple[float, ...]] | None = None,
        id: str | None = None,
    ):
        super().__init__(id=id)
        self._bounds = bounds
        self._held = held
        self._speeds = tuple(speeds)
        self._starts = dict(starts or {})
        self.problems: list[str] = []
        # per cell id, the text shown and the exact value behind it, kept while unedited
        self._shown: dict[str, tuple[str, float]] = self._shown_texts()

    @property
    def speeds(self) -> tuple[float, ...]:
        return self._speeds

    @property
    def names(self) -> tuple[str, ...]:
        """The rows: the component's weights."""
        return self._bounds.names

    def _log(self, name: str) -> bool:
        return self._bounds.log[self.names.index(name)]

    def _start_columns(self) -> tuple[str, ...]:
        """``start``, or ``@v`` per knot (their field ids end in -start, -start0, -start1…)."""
        return tuple(f"@{v:g}" for v in self._speeds) or ("start",)

    def _start_ids(self) -> tuple[str, ...]:
        return tuple(f"start{j}" for j in range(len(self._speeds))) or ("start",)

    def _cells(self) -> tuple[tuple[str, str], ...]:
        """(column title, field id suffix) of every editable cell in a row, in order."""
        return (*zip(self._start_columns(), self._start_ids(), strict=True),
                ("lower", "lower"), ("upper", "upper"))  # fmt: skip

    def _start_values(self, i: int, name: str) -> tuple[float, ...]:
        if not self._speeds:
            return (float(self._bounds.p0[i]),)
        return self._starts.get(name, (float(self._bounds.p0[i]),) * len(self._speeds))

    def _row_values(self, i: int, name: str) -> tuple[float, ...]:
        """A row's values in the order of :meth:`_cells`: starts, lower, upper."""
        b = self._bounds
        return (*self._start_values(i, name), float(b.p_min[i]), float(b.p_max[i]))

    def _shown_texts(self) -> dict[str, tuple[str, float]]:
        return {
            f"{name}-{key}": (editable(float(value)), float(value))
            for i, name in enumerate(self.names)
            for (_, key), value in zip(self._cells(), self._row_values(i, name), strict=True)
        }

    def compose(self) -> ComposeResult:
        cells = self._cells()
        with Grid(id="weights-grid") as grid:
            grid.styles.grid_size_columns = len(cells) + 2
            width = max(14, *(len(n) + 1 for n in self.names))
            grid.styles.grid_columns = f"{width} {' '.join(['1fr'] * len(cells))} 6"
            for heading in ("weight", *(title for title, _ in cells), "hold"):
                yield Label(heading, classes="weights-heading")
            for name in self.names:
                yield Label(name, classes="weights-name")
                for _, key in cells:
                    yield Field(
                        self._shown[f"{name}-{key}"][0],
                        compact=True,
                        select_on_focus=False,
                        id=f"{name}-{key}",
                    )
                yield TickBox(
                    value=name in self._held,
                    compact=True,
                    id=f"{name}-hold",
                    tooltip="hold this weight at its start value (at every knot)",
                )
        yield Static("", id="weights-status")

    def on_mount(self) -> None:
        self._check()

    async def set_values(
        self,
        bounds: WeightBounds,
        held: tuple[str, ...],
        speeds: tuple[float, ...] = (),
        starts: Mapping[str, tuple[float, ...]] | None = None,
    ) -> None:
        """Show other values (and knots or weights: the table is rebuilt when they change)."""
        rebuild = tuple(speeds) != self._speeds or bounds.names != self.names
        self._bounds, self._held, self._starts = bounds, held, dict(starts or {})
        self._speeds = tuple(speeds)
        self._shown = self._shown_texts()
        if rebuild:
            await self.recompose()
        else:
            for cell, (text, _) in self._shown.items():
                self.query_one(f"#{cell}", Input).value = text
            for name in self.names:
                self.query_one(f"#{name}-hold", Checkbox).value = name in held
        self._check()

    async def set_speeds(self, speeds: tuple[float, ...]) -> None:
        """New knots: each weight starts at its first start value at every knot (the start
        values and bounds typed so far are kept where they still parse)."""
        if tuple(speeds) == self._speeds:
            return
        first: dict[str, float] = {}
        for i, name in enumerate(self.names):
            try:
                first[name] = self._cell_values(name)[self._start_columns()[0]]
            except ValueError:
                first[name] = float(self._bounds.p0[i])
        with contextlib.suppress(ValueError):  # else the last valid bounds stay
            self._bounds = self.bounds()
        self._held = self.held()
        self._speeds = tuple(speeds)
        self._starts = {n: (v,) * len(self._speeds) for n, v in first.items()}
        self._bounds = WeightBounds(
            p0=np.array([first[n] for n in self.names]),
            p_min=self._bounds.p_min,
            p_max=self._bounds.p_max,
            names=self.names,
            log=self._bounds.log,
        )
        self._shown = self._shown_texts()
        await self.recompose()
        self._check()
        self.post_message(self.Changed(self))

    def _texts(self, name: str) -> dict[str, str]:
        return {
            title: self.query_one(f"#{name}-{key}", Input).value for title, key in self._cells()
        }

    def _exact_values(self, name: str, texts: Mapping[str, str]) -> dict[str, float]:
        """The exact values behind the row's cells that still show their shortened text."""
        shown = {title: self._shown.get(f"{name}-{key}") for title, key in self._cells()}
        return {c: s[1] for c, s in shown.items() if s and texts[c].strip() == s[0]}

    def _cell_values(self, name: str) -> dict[str, float]:
        """A row's values by column title: exact where unedited; ValueError if one is bad."""
        texts = self._texts(name)
        exact_values = self._exact_values(name, texts)
        positive = self._log(name)
        return {
            c: exact_values[c] if c in exact_values else parse_weight(texts[c], positive)
            for c in texts
        }

    def _check(self) -> None:
        problems: list[str] = []
        for name in self.names:
            texts = self._texts(name)
            exact = self._exact_values(name, texts)
            row, bad = row_problems(name, texts, exact, log=self._log(name))
            problems += row
            for title, key in self._cells():
                self.query_one(f"#{name}-{key}", Input).set_class(title in bad, "-error")
        self.problems = problems
        status = self.query_one("#weights-status", Static)
        status.update("\n".join(f"✗ {p}" for p in problems) or "✓ lower < start < upper for all")
        status.set_class(bool(problems), "-error")

    def bounds(self) -> WeightBounds:
        """The bounds as the engine takes them (start: the first knot's); ValueError if any
        cell is invalid."""
        if self.problems:
            raise ValueError(self.problems[0])
        first = self._start_columns()[0]
        rows = {n: self._cell_values(n) for n in self.names}
        columns = {c: np.array([rows[n][c] for n in self.names]) for c in (first, "lower", "upper")}
        return WeightBounds(
            p0=columns[first],
            p_min=columns["lower"],
            p_max=columns["upper"],
            names=self.names,
            log=self._bounds.log,
        )

    def schedule_start(self) -> dict[str, tuple[float, ...]]:
        """Each weight's start value per knot (empty for constant weights)."""
        if not self._speeds:
            return {}
        columns = self._start_columns()
        return {n: tuple(self._cell_values(n)[c] for c in columns) for n in self.names}

    def held(self) -> tuple[str, ...]:
        return tuple(n for n in self.names if self.query_one(f"#{n}-hold", Checkbox).value)

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        self._check()
        self.post_message(self.Changed(self))

    def on_checkbox_changed(self, event: Checkbox.Changed) -> None:
        event.stop()
        self.post_message(self.Changed(self))

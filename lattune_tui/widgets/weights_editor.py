"""The editable table of the five weights: start value, lower and upper bound, held or free.

Every edit is checked at once, cell by cell (a positive number) and row by row
(lower < start < upper), and the reasons are listed under the table, so the
engine never sees bounds it would refuse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from textual.app import ComposeResult
from textual.containers import Grid
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Checkbox, Input, Label, Static

from lattune_core import WEIGHT_NAMES, WeightBounds

from ..format import exact
from .toggles import TickBox

COLUMNS = ("start", "lower", "upper")


def parse_weight(text: str) -> float:
    """A weight or bound: a positive finite number, or ValueError saying why not."""
    try:
        value = float(text.strip())
    except ValueError:
        raise ValueError("not a number") from None
    if not math.isfinite(value):
        raise ValueError("not a finite number")
    if value <= 0:
        raise ValueError("must be positive")
    return value


def row_problems(name: str, texts: dict[str, str]) -> tuple[list[str], set[str]]:
    """What is wrong with one weight's row, and which of its cells to mark."""
    values: dict[str, float] = {}
    problems: list[str] = []
    bad: set[str] = set()
    for column in COLUMNS:
        try:
            values[column] = parse_weight(texts[column])
        except ValueError as exc:
            problems.append(f"{name} {column}: {exc}")
            bad.add(column)
    if bad:
        return problems, bad
    lower, start, upper = values["lower"], values["start"], values["upper"]
    if not lower < upper:
        problems.append(f"{name}: lower ({lower:g}) must be below upper ({upper:g})")
        bad |= {"lower", "upper"}
    elif not lower < start:
        problems.append(f"{name}: start ({start:g}) must be above lower ({lower:g})")
        bad |= {"lower", "start"}
    elif not start < upper:
        problems.append(f"{name}: start ({start:g}) must be below upper ({upper:g})")
        bad |= {"start", "upper"}
    return problems, bad


class WeightsEditor(Widget):
    """Start, lower and upper value per weight, and whether it is held at its start."""

    @dataclass
    class Changed(Message):
        """A cell was edited; ``editor.problems`` lists what is wrong, if anything."""

        editor: WeightsEditor

        @property
        def control(self) -> WeightsEditor:
            return self.editor

    def __init__(self, bounds: WeightBounds, held: tuple[str, ...], *, id: str | None = None):
        super().__init__(id=id)
        self._bounds = bounds
        self._held = held
        self.problems: list[str] = []

    def compose(self) -> ComposeResult:
        with Grid(id="weights-grid"):
            for heading in ("weight", *COLUMNS, "hold"):
                yield Label(heading, classes="weights-heading")
            for i, name in enumerate(WEIGHT_NAMES):
                yield Label(name, classes="weights-name")
                for column, values in zip(COLUMNS, self._arrays(self._bounds), strict=True):
                    yield Input(
                        exact(float(values[i])),
                        compact=True,
                        select_on_focus=False,
                        id=f"{name}-{column}",
                    )
                yield TickBox(
                    value=name in self._held,
                    compact=True,
                    id=f"{name}-hold",
                    tooltip="hold this weight at its start value",
                )
        yield Static("", id="weights-status")

    @staticmethod
    def _arrays(bounds: WeightBounds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return bounds.p0, bounds.p_min, bounds.p_max

    def on_mount(self) -> None:
        self._check()

    def set_values(self, bounds: WeightBounds, held: tuple[str, ...]) -> None:
        for i, name in enumerate(WEIGHT_NAMES):
            for column, values in zip(COLUMNS, self._arrays(bounds), strict=True):
                self.query_one(f"#{name}-{column}", Input).value = exact(float(values[i]))
            self.query_one(f"#{name}-hold", Checkbox).value = name in held
        self._check()

    def _texts(self, name: str) -> dict[str, str]:
        return {c: self.query_one(f"#{name}-{c}", Input).value for c in COLUMNS}

    def _check(self) -> None:
        problems: list[str] = []
        for name in WEIGHT_NAMES:
            row, bad = row_problems(name, self._texts(name))
            problems += row
            for column in COLUMNS:
                self.query_one(f"#{name}-{column}", Input).set_class(column in bad, "-error")
        self.problems = problems
        status = self.query_one("#weights-status", Static)
        status.update("\n".join(f"✗ {p}" for p in problems) or "✓ lower < start < upper for all")
        status.set_class(bool(problems), "-error")

    def bounds(self) -> WeightBounds:
        """The bounds as the engine takes them; ValueError if any cell is invalid."""
        if self.problems:
            raise ValueError(self.problems[0])
        columns = {
            column: np.array([parse_weight(self._texts(n)[column]) for n in WEIGHT_NAMES])
            for column in COLUMNS
        }
        return WeightBounds(p0=columns["start"], p_min=columns["lower"], p_max=columns["upper"])

    def held(self) -> tuple[str, ...]:
        return tuple(n for n in WEIGHT_NAMES if self.query_one(f"#{n}-hold", Checkbox).value)

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        self._check()
        self.post_message(self.Changed(self))

    def on_checkbox_changed(self, event: Checkbox.Changed) -> None:
        event.stop()
        self.post_message(self.Changed(self))

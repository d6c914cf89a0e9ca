"""The editable table of the five weights: start value, lower and upper bound, held or free.

Every edit is checked at once, cell by cell (a positive number) and row by row
(lower < start < upper), and the reasons are listed under the table, so the
engine never sees bounds it would refuse.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from textual.app import ComposeResult
from textual.containers import Grid
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Checkbox, Input, Label, Static

from lattune_core import WEIGHT_NAMES, WeightBounds

from ..format import editable
from .field import Field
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


def row_problems(
    name: str, texts: Mapping[str, str], exact_values: Mapping[str, float] | None = None
) -> tuple[list[str], set[str]]:
    """What is wrong with one weight's row, and which of its cells to mark.

    ``exact_values`` are the values behind cells whose shortened text is unedited.
    """
    values: dict[str, float] = dict(exact_values or {})
    problems: list[str] = []
    bad: set[str] = set()
    for column in COLUMNS:
        if column in values:
            continue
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
        self._held = held
        self.problems: list[str] = []
        # per cell id, the text shown and the exact value behind it, kept while unedited
        self._shown: dict[str, tuple[str, float]] = self._shown_texts(bounds)

    def compose(self) -> ComposeResult:
        with Grid(id="weights-grid"):
            for heading in ("weight", *COLUMNS, "hold"):
                yield Label(heading, classes="weights-heading")
            for name in WEIGHT_NAMES:
                yield Label(name, classes="weights-name")
                for column in COLUMNS:
                    yield Field(
                        self._shown[f"{name}-{column}"][0],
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

    @classmethod
    def _shown_texts(cls, bounds: WeightBounds) -> dict[str, tuple[str, float]]:
        return {
            f"{name}-{column}": (editable(float(values[i])), float(values[i]))
            for i, name in enumerate(WEIGHT_NAMES)
            for column, values in zip(COLUMNS, cls._arrays(bounds), strict=True)
        }

    def on_mount(self) -> None:
        self._check()

    def set_values(self, bounds: WeightBounds, held: tuple[str, ...]) -> None:
        self._shown = self._shown_texts(bounds)
        for cell, (text, _) in self._shown.items():
            self.query_one(f"#{cell}", Input).value = text
        for name in WEIGHT_NAMES:
            self.query_one(f"#{name}-hold", Checkbox).value = name in held
        self._check()

    def _texts(self, name: str) -> dict[str, str]:
        return {c: self.query_one(f"#{name}-{c}", Input).value for c in COLUMNS}

    def _exact_values(self, name: str, texts: Mapping[str, str]) -> dict[str, float]:
        """The exact values behind the row's cells that still show their shortened text."""
        shown = {c: self._shown.get(f"{name}-{c}") for c in COLUMNS}
        return {c: s[1] for c, s in shown.items() if s and texts[c].strip() == s[0]}

    def _check(self) -> None:
        problems: list[str] = []
        for name in WEIGHT_NAMES:
            texts = self._texts(name)
            row, bad = row_problems(name, texts, self._exact_values(name, texts))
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
        rows = {}
        for name in WEIGHT_NAMES:
            texts = self._texts(name)
            exact_values = self._exact_values(name, texts)
            rows[name] = {
                c: exact_values[c] if c in exact_values else parse_weight(texts[c]) for c in COLUMNS
            }
        columns = {c: np.array([rows[n][c] for n in WEIGHT_NAMES]) for c in COLUMNS}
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

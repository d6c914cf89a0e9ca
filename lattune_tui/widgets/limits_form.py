"""The run's upper limits on KPIs, row by row: a KPI chosen by name and its upper limit.

The same settings as the config's ``[limits]`` and ``--limit NAME=VALUE``: each row is checked
as typed by the engine's own parser (:func:`~lattune_core.limits.limits_from`), so a refusal
reads as ``--batch`` would word it for the config file. The KPIs are those of
:mod:`lattune_core.explain.kpis`; one that counts events (it has no gradient) is marked ✗ and
refused with the engine's reason, as the tuner list marks a tuner that cannot run. The unit
beside a limit is the KPI's for the chosen component (a component that commands curvature
has its steering KPIs in 1/m).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Grid
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Input, Label, Select, Static

from lattune_core.components import get_component
from lattune_core.errors import ConfigError
from lattune_core.explain.kpis import KPIS, NAMES
from lattune_core.limits import COUNTED, Limit, limits_from

from ..format import exact
from .field import Field

NONE_TEXT = "no limits: the tuner minimises the cost alone; Ctrl+N adds one"


def kpi_choices() -> list[tuple[str, str]]:
    """Every KPI by name, one that cannot be limited marked ✗."""
    return [(f"{name} ✗" if name in COUNTED else name, name) for name in NAMES]


def units_for(component: str) -> dict[str, str]:
    """Each KPI's unit for ``component``: a component without a steering-angle channel
    commands curvature, and its effort KPIs are in 1/m (as the result's ``limits`` says)."""
    curvature = "steer" not in get_component(component).channel_names
    return {kpi.name: kpi.unit_for(curvature) for kpi in KPIS}


def parse_value(text: str) -> float | str:
    """The number typed, or the text itself for the engine's parser to refuse by name."""
    try:
        return float(text.strip())
    except ValueError:
        return text.strip()


def parse_limits(rows: Sequence[tuple[str, str]]) -> tuple[tuple[Limit, ...], list[str | None]]:
    """The limits of (KPI name, typed upper limit) rows and, per row, what is wrong with it
    (None: nothing), in the config's own words (``limits.NAME must be a number``, …)."""
    limits: list[Limit] = []
    problems: list[str | None] = []
    seen: set[str] = set()
    for name, text in rows:
        problem = None
        if name in seen:
            problem = f"limits: {name} is limited twice; remove one of its rows"
        else:
            try:
                limits += limits_from({name: parse_value(text)})
            except ConfigError as exc:
                problem = str(exc)
        seen.add(name)
        problems.append(problem)
    return tuple(limits), problems


class LimitsForm(Widget):
    """Rows of KPI ≤ upper limit; Ctrl+N adds a row, Ctrl+O removes the focused one."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+n", "add", "Add limit", id="limits.add"),
        Binding("ctrl+o", "remove", "Remove", tooltip="remove this limit", id="limits.remove"),
    ]

    @dataclass
    class Changed(Message):
        """A row was added, removed or edited; ``form.problems`` lists what is wrong."""

        form: LimitsForm

        @property
        def control(self) -> LimitsForm:
            return self.form

    def __init__(self, limits: Sequence[Limit], component: str, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self._rows: list[tuple[str, str]] = [(x.name, exact(x.value)) for x in limits]
        self._units = units_for(component)
        self._serial = 0  # row ids are never reused: a removed row's may still be queued
        self._ids: list[int] = []
        self.problems: list[str] = []
        self._limits: tuple[Limit, ...] = ()

    def compose(self) -> ComposeResult:
        with Grid(id="limits-grid"):
            for name, text in self._rows:
                yield from self._row(name, text)
        yield Static("", id="limits-status")

    def _row(self, name: str, text: str) -> ComposeResult:
        """One row's KPI list, upper limit and unit."""
        self._serial += 1
        self._ids.append(self._serial)
        row = self._serial
        yield Select(
            kpi_choices(),
            value=name,
            allow_blank=False,
            compact=True,
            id=f"limit-{row}-name",
            classes=f"limit-{row}",
        )
        yield Field(
            text,
            placeholder="upper limit",
            compact=True,
            select_on_focus=False,
            id=f"limit-{row}-value",
            classes=f"limit-{row}",
        )
        yield Label(self._units[name], id=f"limit-{row}-unit", classes=f"limit-{row} limit-unit")

    def on_mount(self) -> None:
        self._check()

    def _texts(self) -> list[tuple[str, str]]:
        """(KPI name, typed limit) of every row, in order."""
        return [
            (
                str(self.query_one(f"#limit-{row}-name", Select).value),
                self.query_one(f"#limit-{row}-value", Input).value,
            )
            for row in self._ids
        ]

    def _check(self) -> None:
        rows = self._texts()
        self._limits, each = parse_limits(rows)
        self.problems = [p for p in each if p is not None]
        for row, (name, _), problem in zip(self._ids, rows, each, strict=True):
            self.query_one(f"#limit-{row}-unit", Label).update(self._units[name])
            self.query_one(f"#limit-{row}-value", Input).set_class(problem is not None, "-error")
        # with no row there is no field to hold the focus, and Ctrl+N must still reach here
        self.can_focus = not rows
        self.query_one("#limits-grid").display = bool(rows)
        status = self.query_one("#limits-status", Static)
        if self.problems:
            status.update("\n".join(f"✗ {p}" for p in self.problems))
        elif rows:
            status.update("✓ every drive's tuned run must keep each KPI at or below its limit")
        else:
            status.update(NONE_TEXT)
        status.set_class(bool(self.problems), "-error")

    def limits(self) -> tuple[Limit, ...]:
        """The limits as the engine takes them; ValueError if a row is invalid."""
        if self.problems:
            raise ValueError(self.problems[0])
        return self._limits

    async def set_values(self, limits: Sequence[Limit], component: str) -> None:
        """Show other limits (and their units for ``component``)."""
        self._rows = [(x.name, exact(x.value)) for x in limits]
        self._units = units_for(component)
        self._ids = []
        await self.recompose()
        self._check()

    def set_component(self, component: str) -> None:
        """Units for another component."""
        self._units = units_for(component)
        self._check()

    async def action_add(self) -> None:
        """A new row, for the first KPI not limited yet; its value field takes the focus."""
        taken = {name for name, _ in self._texts()}
        name = next((n for n in NAMES if n not in taken and n not in COUNTED), NAMES[0])
        widgets = list(self._row(name, ""))
        await self.query_one("#limits-grid", Grid).mount_all(widgets)
        self.screen.set_focus(widgets[1])
        self._changed()

    async def action_remove(self) -> None:
        """Remove the row holding the focus (the last row if none does)."""
        if not self._ids:
            return
        focused = self.screen.focused
        row = next(
            (r for r in self._ids if focused is not None and focused.has_class(f"limit-{r}")),
            self._ids[-1],
        )
        at = self._ids.index(row)
        self._ids.remove(row)
        await self.query(f".limit-{row}").remove()
        self._changed()
        if self._ids:  # the focus goes to the row that took its place, or the one above
            next_row = self._ids[min(at, len(self._ids) - 1)]
            self.screen.set_focus(self.query_one(f"#limit-{next_row}-name", Select))
        else:
            self.screen.set_focus(self)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "remove":
            return bool(self._ids)
        return True

    def _changed(self) -> None:
        self._check()
        self.refresh_bindings()
        self.post_message(self.Changed(self))

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        self._changed()

    def on_select_changed(self, event: Select.Changed) -> None:
        event.stop()
        self._changed()

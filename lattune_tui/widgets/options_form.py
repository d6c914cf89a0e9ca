"""A form for any options dataclass, built from the engine's description of its fields.

A tuner registered with the engine brings its options as a dataclass whose
fields say what they are (:func:`lattune_core.options.option_specs`): a
``Literal`` choice becomes a select listing its values, a bool a check box,
numbers and tuples an input, and each field's one-line help is shown beside it.
So a new tuner gets its settings form, and its help, without any change to the
app. The planner settings use the same form. Values are checked as you type:
first each field's syntax here, then the dataclass's own ``__post_init__``
rules, whose message is shown as is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from textual.app import ComposeResult
from textual.containers import Grid
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Checkbox, Input, Label, Select, Static

from lattune_core.errors import LattuneError
from lattune_core.options import OptionSpec, option_specs

from ..format import exact
from .field import Field
from .toggles import TickBox


def option_help(options_type: type, labels: Mapping[str, str] | None = None) -> str:
    """The options of ``options_type`` as a Markdown list: name, allowed values, help."""
    lines = []
    for spec in option_specs(options_type):
        name = (labels or {}).get(spec.name, spec.name)
        values = f" ({' / '.join(map(str, spec.choices))})" if spec.choices else ""
        lines.append(f"- **{name}**{values}: {spec.help or 'no description'}")
    return "\n".join(lines)


def parse_scalar(kind: type, text: str) -> Any:
    """``text`` as an int, a finite float or a string, or a ValueError saying why not."""
    text = text.strip()
    if not text:
        raise ValueError("needs a value")
    if kind is int:
        try:
            return int(text)
        except ValueError:
            raise ValueError(f"{text!r} is not a whole number") from None
    if kind is float:
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise ValueError(f"{text!r} is not a finite number")
        return value
    return text


def parse_field(field: OptionSpec, text: str) -> Any:
    """An input's text as the field's value; tuples are comma- or space-separated."""
    if field.kind is tuple:
        parts = [p for p in text.replace(",", " ").split() if p]
        if not parts:
            raise ValueError("needs comma-separated values")
        return tuple(parse_scalar(field.item or float, p) for p in parts)
    return parse_scalar(field.kind, text)


def show_value(value: Any) -> str:
    """A field's value as input text that parses back to the same value."""
    if isinstance(value, tuple):
        return ", ".join(exact(v) for v in value)
    return exact(value)


class OptionsForm(Widget):
    """Labelled inputs for the fields of ``options_type``, starting from ``values``."""

    @dataclass
    class Changed(Message):
        """A field was edited; ``form.problem`` says whether the form is valid."""

        form: OptionsForm

        @property
        def control(self) -> OptionsForm:
            return self.form

    def __init__(
        self,
        options_type: type,
        values: Any,
        *,
        labels: Mapping[str, str] | None = None,
        id: str | None = None,
    ) -> None:
        super().__init__(id=id)
        self.options_type = options_type
        self.fields = option_specs(options_type)
        self._initial = values
        self._labels = dict(labels or {})
        self.problem: str | None = None

    def _input_id(self, name: str) -> str:
        return f"{self.id}--{name}"

    def compose(self) -> ComposeResult:
        with Grid(classes="options-grid"):
            for field in self.fields:
                value = getattr(self._initial, field.name)
                yield Label(self._labels.get(field.name, field.name), classes="form-label")
                if field.choices is not None:
                    yield Select(
                        [(str(choice), choice) for choice in field.choices],
                        value=value,
                        allow_blank=False,
                        compact=True,
                        id=self._input_id(field.name),
                    )
                elif field.kind is bool:
                    yield TickBox(value=bool(value), compact=True, id=self._input_id(field.name))
                else:
                    yield Field(
                        show_value(value),
                        compact=True,
                        select_on_focus=False,
                        id=self._input_id(field.name),
                    )
                yield Static(field.help, classes="option-help", markup=False)
        yield Static("", classes="form-status")

    def on_mount(self) -> None:
        self._check()

    def set_values(self, values: Any) -> None:
        """Show the fields of ``values`` (an instance of the options type)."""
        for field in self.fields:
            value = getattr(values, field.name)
            widget = self.query_one(f"#{self._input_id(field.name)}")
            if isinstance(widget, Checkbox):
                widget.value = bool(value)
            elif isinstance(widget, Select):
                widget.value = value
            elif isinstance(widget, Input):
                widget.value = show_value(value)
        self._check()

    def values(self) -> dict[str, Any]:
        """The parsed field values; ValueError names the first bad field."""
        out: dict[str, Any] = {}
        for field in self.fields:
            widget = self.query_one(f"#{self._input_id(field.name)}")
            if isinstance(widget, Checkbox | Select):
                out[field.name] = widget.value
            elif isinstance(widget, Input):
                try:
                    out[field.name] = parse_field(field, widget.value)
                except ValueError as exc:
                    raise ValueError(f"{field.name}: {exc}") from None
        return out

    def build(self) -> Any:
        """An instance of the options type, or ValueError with the reason it is refused."""
        values = self.values()
        try:
            return self.options_type(**values)
        except (TypeError, ValueError, LattuneError) as exc:
            raise ValueError(str(exc)) from None

    def _check(self) -> None:
        problem = None
        for field in self.fields:
            widget = self.query_one(f"#{self._input_id(field.name)}")
            if isinstance(widget, Input):
                try:
                    parse_field(field, widget.value)
                    widget.remove_class("-error")
                except ValueError as exc:
                    widget.add_class("-error")
                    problem = problem or f"{field.name}: {exc}"
        if problem is None:
            try:
                self.build()
            except ValueError as exc:
                problem = str(exc)
        self.problem = problem
        status = self.query_one(".form-status", Static)
        status.update(f"✗ {problem}" if problem else "")
        status.display = problem is not None

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        self._check()
        self.post_message(self.Changed(self))

    def on_checkbox_changed(self, event: Checkbox.Changed) -> None:
        event.stop()
        self._check()
        self.post_message(self.Changed(self))

    def on_select_changed(self, event: Select.Changed) -> None:
        event.stop()
        self._check()
        self.post_message(self.Changed(self))

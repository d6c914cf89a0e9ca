"""What is simulated besides the drive: the component, its parameter file, the plant it
drives, the speed knots.

The same settings as the config's ``component``, ``params``, ``[plant]`` and ``[schedule] speeds``,
checked as typed by the engine's own types (:class:`Plant`, :class:`Schedule`), so
a refusal reads as ``--batch`` would word it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Grid
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Checkbox, Input, Label, Select, Static

from lattune_core.components import for_file, get_component, names
from lattune_core.errors import LattuneError
from lattune_core.parameters import Schedule
from lattune_core.plants import PLANTS, Plant

from .field import Field
from .toggles import TickBox

HELP = {
    "component": "what is tuned (lattune-tui --list-components)",
    "params": "blank: the component's defaults",
    "plant": "ideal: its own model; delay_lag: an actuator",
    "delay": "the actuator's dead time T_d",
    "tau": "the actuator's first-order lag",
    "rate": "the rate limit, max |κ̇|; blank: none",
    "steer rate": "the rate limit, max |δ̇| of the steering; blank: none",
    "tune": "tune dead time and lag too",
    "speeds": "e.g. 5, 15, 27; blank: constant",
}
KAPPA_RATE_UNIT, STEER_RATE_UNIT = "1/(m·s)", "rad/s"


def parse_speeds(text: str) -> tuple[float, ...]:
    """Speed knots from ``5, 15, 27`` (blank: none), or ValueError saying why not."""
    parts = [p for p in text.replace(",", " ").split() if p]
    try:
        speeds = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"speeds: {text.strip()!r} is not a list of numbers") from None
    Schedule(speeds)  # the engine's checks: at least 2, increasing, finite
    return speeds


def _seconds(text: str, what: str) -> float:
    try:
        return float(text.strip() or "0")
    except ValueError:
        raise ValueError(f"{what}: {text.strip()!r} is not a number of seconds") from None


class ModelForm(Widget):
    """Component, plant (model, dead time, lag, rate limit, which are tuned) and speed knots."""

    @dataclass
    class Changed(Message):
        """A field was edited; ``form.problem`` says what is wrong, if anything."""

        form: ModelForm

        @property
        def control(self) -> ModelForm:
            return self.form

    def __init__(
        self,
        component: str,
        plant: Plant,
        schedule: Schedule,
        params: str | None = None,
        *,
        id: str | None = None,
    ) -> None:
        super().__init__(id=id)
        self._component, self._plant, self._schedule = component, plant, schedule
        self._params = params
        self.problem: str | None = None
        # the car's steering latency (delay_s, tau_s), which an actuator chosen with no dead
        # time or lag typed starts from, as a config's [plant] does (the set-up keeps it)
        self.actuator: Mapping[str, float] = {}
        self._set_aside: dict[str, str] = {}  # params files by component, while another is chosen
        # steering rad/s per 1/(m·s) of κ̇ where the component steers by angle (the rate
        # limit is typed in rad/s), else None (typed as κ̇)
        self.rate_scale: float | None = get_component(component).steer_rate_scale()
        # the rate limit as last shown (6 digits) and the |κ̇| it stands for: untouched, the
        # field means that exact value (Autoware's 5 rad/s on its 2.79 m wheelbase is
        # 1.7921146953405018 1/(m·s) on the paper planner, which the field showed whole)
        self._rate_shown: tuple[str, float] = ("", math.inf)

    def compose(self) -> ComposeResult:
        plant = self._plant
        with Grid(classes="options-grid"):
            yield Label("component", classes="form-label")
            yield Select(
                [(c, c) for c in names()], value=self._component, allow_blank=False,
                compact=True, id="component",
            )  # fmt: skip
            yield Static(HELP["component"], classes="option-help")
            yield Label("params file", classes="form-label params")
            yield Field(
                self._params or "", placeholder="defaults", compact=True,
                select_on_focus=False, id="params", classes="wide-field params",
            )  # fmt: skip
            yield Label("", classes="form-label params")
            yield Static(HELP["params"], id="params-read", classes="option-help wide-field params")
            yield Label("plant", classes="form-label")
            yield Select(
                [(p, p) for p in PLANTS], value=plant.model, allow_blank=False, compact=True,
                id="plant",
            )  # fmt: skip
            yield Static(HELP["plant"], classes="option-help")
            for key, label, text in (
                ("delay", "dead time [s]", repr(plant.delay_s)),
                ("tau", "lag τ [s]", repr(plant.tau_s)),
                ("rate", self._rate_label(), self._rate_text(plant.rate_limit)),
            ):
                # not markup: "[s]" would be read as a style tag, and the unit vanished
                row = "actuator rate" if key == "rate" else "actuator"
                yield Label(
                    label, id=f"plant-{key}-label", classes=f"form-label {row}", markup=False
                )
                yield Field(
                    text, compact=True, select_on_focus=False, id=f"plant-{key}", classes=row
                )
                yield Static(HELP[key], id=f"plant-{key}-help", classes=f"option-help {row}")
            yield Label("tune actuator", classes="form-label actuator")
            yield TickBox(
                value=bool(plant.tuned), compact=True, id="plant-tuned", classes="actuator"
            )
            yield Static(HELP["tune"], classes="option-help actuator")
            yield Label("speed knots [m/s]", classes="form-label schedule", markup=False)
            speeds = ", ".join(f"{v:g}" for v in self._schedule.speeds)
            yield Field(
                speeds, placeholder="constant", compact=True, select_on_focus=False,
                id="speeds", classes="schedule",
            )  # fmt: skip
            yield Static(HELP["speeds"], classes="option-help schedule")
        yield Static("", id="model-status", classes="form-status")

    def on_mount(self) -> None:
        self._show_fields()
        self._check()

    def _rate_unit(self) -> str:
        return KAPPA_RATE_UNIT if self.rate_scale is None else STEER_RATE_UNIT

    def _rate_label(self) -> str:
        """``rate [1/(m·s)]``: within the labels' 18 columns, unit and all."""
        return f"rate [{self._rate_unit()}]"

    def _rate_text(self, kappa_rate: float) -> str:
        """The plant's |κ̇| limit as the field shows it, in 6 digits (blank: none)."""
        if math.isinf(kappa_rate):
            text = ""
        else:
            text = f"{kappa_rate if self.rate_scale is None else kappa_rate * self.rate_scale:.6g}"
        self._rate_shown = (text, kappa_rate)
        return text

    def _show_fields(self) -> None:
        """Only the fields that apply: the actuator's with an actuator, the knots where the
        component can be scheduled, the params file where it reads one, the rate limit in
        the unit it steers by."""
        actuator = str(self.query_one("#plant", Select).value) != "ideal"
        for widget in self.query(".actuator"):
            widget.display = actuator
        spec = get_component(self.component())
        for widget in self.query(".schedule"):
            widget.display = spec.schedules
        for widget in self.query(".params"):  # a component that reads no file has none
            widget.display = spec.parameter_file is not None
        for widget in self.query(".rate"):
            widget.display = actuator and spec.rate_limited
        self.query_one("#plant-rate-label", Label).update(self._rate_label())
        help_key = "rate" if self.rate_scale is None else "steer rate"
        self.query_one("#plant-rate-help", Static).update(HELP[help_key])

    def set_rate_scale(self, scale: float | None) -> None:
        """The component's steering-rate scale (another component, car or file): the typed
        limit is kept as the same |κ̇| and shown in the new unit."""
        if scale == self.rate_scale:
            return
        try:
            limit = self._rate_limit()
        except ValueError:
            limit = None  # what was typed is kept, and said to be wrong
        self.rate_scale = scale
        if limit is not None:
            self.query_one("#plant-rate", Input).value = self._rate_text(limit)
        self._show_fields()

    def set_read(self, text: str, error: bool = False) -> None:
        """The line under the params field: what was read from it, or why not."""
        line = self.query_one("#params-read", Static)
        line.update(Text(text))  # a message: a path or hint may hold [brackets]
        line.set_class(error, "-error")

    def _rate_limit(self) -> float:
        """The typed rate limit as the plant's |κ̇| (inf: blank); the exact value shown
        where the field is as it was shown."""
        text = self.query_one("#plant-rate", Input).value.strip()
        if text == self._rate_shown[0]:
            return self._rate_shown[1]
        try:
            value = float(text) if text else math.inf
        except ValueError:
            raise ValueError(f"rate limit: {text!r} is not a number") from None
        return value if self.rate_scale is None else value / self.rate_scale

    def component(self) -> str:
        return str(self.query_one("#component", Select).value)

    def params(self) -> str | None:
        """The component's parameter file typed (None: blank, or it reads none)."""
        if get_component(self.component()).parameter_file is None:
            return None
        return self.query_one("#params", Input).value.strip() or None

    def plant(self) -> Plant:
        """The plant as entered; ValueError or LattuneError saying why it is not one."""
        model = str(self.query_one("#plant", Select).value)
        delay = _seconds(self.query_one("#plant-delay", Input).value, "dead time")
        tau = _seconds(self.query_one("#plant-tau", Input).value, "lag")
        rate = self._rate_limit()
        if model == "ideal":  # the ideal plant has no actuator: its fields are not used
            return Plant()
        tuned = ("delay_s", "tau_s") if self.query_one("#plant-tuned", Checkbox).value else ()
        # the steering report's offset has no field: a config's [plant] steer_bias is kept
        return Plant(model, delay, tau, rate, tuned, self._plant.steer_bias)

    def speeds(self) -> tuple[float, ...]:
        return parse_speeds(self.query_one("#speeds", Input).value)

    def set_values(
        self, component: str, plant: Plant, schedule: Schedule, params: str | None = None
    ) -> None:
        self.query_one("#component", Select).value = component
        self.query_one("#params", Input).value = params or ""
        self.set_plant(plant)
        self.query_one("#speeds", Input).value = ", ".join(f"{v:g}" for v in schedule.speeds)
        self._check()

    def set_plant(self, plant: Plant) -> None:
        """Show ``plant`` (another component's default, a loaded config's)."""
        self._plant = plant
        self.query_one("#plant", Select).value = plant.model
        self.query_one("#plant-delay", Input).value = repr(plant.delay_s)
        self.query_one("#plant-tau", Input).value = repr(plant.tau_s)
        self.query_one("#plant-rate", Input).value = self._rate_text(plant.rate_limit)
        self.query_one("#plant-tuned", Checkbox).value = bool(plant.tuned)
        self._show_fields()
        self._check()

    def _check(self) -> None:
        try:
            self.plant()
            self.speeds()
            params = self.params()
            if params is not None and not get_component(self.component()).takes_file(params):
                owners = for_file(params)  # the component that reads such a file, if any
                raise ValueError(
                    f"params file: is {owners[0]}'s; choose that component"
                    if owners
                    else f"params file: {self.component()} reads no such file"
                )
            self.problem = None
        except (ValueError, LattuneError) as exc:
            self.problem = str(exc)
        status = self.query_one("#model-status", Static)
        status.update("" if self.problem is None else f"✗ {self.problem}")
        status.display = self.problem is not None

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        self._check()
        self.post_message(self.Changed(self))

    def on_select_changed(self, event: Select.Changed) -> None:
        event.stop()
        if event.select.id == "plant" and event.value == "delay_lag":
            self._offer_actuator()
        if event.select.id == "component":
            self._follow_component(str(event.value))
        self._show_fields()
        self._check()
        self.post_message(self.Changed(self))

    def _follow_component(self, component: str) -> None:
        """The params file put aside when the chosen component reads no such file (another
        component's file is not an error to fix by hand), and the new component's own file
        put back if one was set aside before: choosing a component and back loses nothing."""
        field = self.query_one("#params", Input)
        current = field.value.strip()
        if current and not get_component(component).takes_file(current):
            for owner in for_file(current):
                self._set_aside[owner] = current
            field.value = self._set_aside.get(component, "")
        elif not current and component in self._set_aside:
            field.value = self._set_aside[component]

    def _offer_actuator(self) -> None:
        """The car's dead time and lag in their fields where none is typed (both 0)."""
        fields = [self.query_one(f"#plant-{key}", Input) for key in ("delay", "tau")]
        try:
            typed = any(_seconds(f.value, "") for f in fields)
        except ValueError:
            return  # what was typed is kept, and said to be wrong
        if typed or not self.actuator:
            return
        for field, key in zip(fields, ("delay_s", "tau_s"), strict=True):
            field.value = repr(float(self.actuator.get(key, 0.0)))

    def on_checkbox_changed(self, event: Checkbox.Changed) -> None:
        event.stop()
        self._check()
        self.post_message(self.Changed(self))

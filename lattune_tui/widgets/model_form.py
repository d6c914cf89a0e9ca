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
    "params": "the component's own parameter file; blank: its defaults",
    "plant": "ideal: its own model; delay_lag: an actuator",
    "delay": "the actuator's dead time T_d",
    "tau": "the actuator's first-order lag",
    "rate": "max |κ̇| in 1/(m·s); blank: none",
    "tune": "tune dead time and lag too",
    "speeds": "m/s, e.g. 5, 15, 27; blank: constant",
}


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

    def compose(self) -> ComposeResult:
        plant = self._plant
        with Grid(classes="options-grid"):
            yield Label("component", classes="form-label")
            yield Select(
                [(c, c) for c in names()], value=self._component, allow_blank=False,
                compact=True, id="component",
            )  # fmt: skip
            yield Static(HELP["component"], classes="option-help")
            yield Label("params file", classes="form-label")
            yield Field(
                self._params or "", placeholder="defaults", compact=True,
                select_on_focus=False, id="params",
            )  # fmt: skip
            yield Static(HELP["params"], classes="option-help")
            yield Label("plant", classes="form-label")
            yield Select(
                [(p, p) for p in PLANTS], value=plant.model, allow_blank=False, compact=True,
                id="plant",
            )  # fmt: skip
            yield Static(HELP["plant"], classes="option-help")
            for key, label, value in (
                ("delay", "dead time [s]", plant.delay_s),
                ("tau", "lag τ [s]", plant.tau_s),
                ("rate", "rate limit", plant.rate_limit),
            ):
                yield Label(label, classes="form-label")
                text = "" if math.isinf(value) else repr(value)
                yield Field(text, compact=True, select_on_focus=False, id=f"plant-{key}")
                yield Static(HELP[key], classes="option-help")
            yield Label("tune actuator", classes="form-label")
            yield TickBox(value=bool(plant.tuned), compact=True, id="plant-tuned")
            yield Static(HELP["tune"], classes="option-help")
            yield Label("speed knots", classes="form-label")
            speeds = ", ".join(f"{v:g}" for v in self._schedule.speeds)
            yield Field(
                speeds, placeholder="constant", compact=True, select_on_focus=False,
                id="speeds",
            )  # fmt: skip
            yield Static(HELP["speeds"], classes="option-help")
        yield Static("", id="model-status", classes="form-status")

    def on_mount(self) -> None:
        self._check()

    def component(self) -> str:
        return str(self.query_one("#component", Select).value)

    def params(self) -> str | None:
        """The Autoware parameter file typed (None: blank)."""
        return self.query_one("#params", Input).value.strip() or None

    def plant(self) -> Plant:
        """The plant as entered; ValueError or LattuneError saying why it is not one."""
        model = str(self.query_one("#plant", Select).value)
        delay = _seconds(self.query_one("#plant-delay", Input).value, "dead time")
        tau = _seconds(self.query_one("#plant-tau", Input).value, "lag")
        rate_text = self.query_one("#plant-rate", Input).value.strip()
        try:
            rate = float(rate_text) if rate_text else math.inf
        except ValueError:
            raise ValueError(f"rate limit: {rate_text!r} is not a number") from None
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
        rate = "" if math.isinf(plant.rate_limit) else repr(plant.rate_limit)
        self.query_one("#plant-rate", Input).value = rate
        self.query_one("#plant-tuned", Checkbox).value = bool(plant.tuned)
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
        self._check()
        self.post_message(self.Changed(self))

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

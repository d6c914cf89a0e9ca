"""Set up a tuning run: weights and bounds, the tuner and its settings, the planner, the backend.

Everything here is the config file that ``lattune-tui --batch --config`` reads,
and can be loaded from and saved to it. The tuner list and each tuner's settings
come from the engine's registry, so a newly registered tuner shows up here
unchanged. The screen starts from the session's draft and posts every edit to
the app (:class:`~..messages.DraftEdited`), valid or not, so the draft never
depends on this screen being open.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from rich.text import Text
from textual import on
from textual._time import get_time  # the clock of a key's time
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Grid, Vertical, VerticalScroll
from textual.message import Message
from textual.screen import Screen
from textual.widget import Widget
from textual.widgets import ContentSwitcher, Header, Input, Label, Select, Static

from lattune_core import available_tuners
from lattune_core.campaign import CampaignDrive, fold_splits
from lattune_core.components import Component, get_component
from lattune_core.config import TuningConfig, load_config, save_config
from lattune_core.errors import ConfigError, LattuneError
from lattune_core.evaluate.compute import parse_dask
from lattune_core.parameters import Schedule
from lattune_core.tuners.registry import fit
from lattune_core.tuning import TunerSpec

from ..format import display_path, plural, titled_path
from ..messages import DraftEdited, DraftReset, ProposalUndone, RunRequest, RunRequested
from ..proposal import component_config, defaults, undo_part
from ..session import Session
from ..widgets.field import Field
from ..widgets.footer import Footer
from ..widgets.limits_form import LimitsForm
from ..widgets.model_form import ModelForm
from ..widgets.options_form import OptionsForm, option_help
from ..widgets.weights_editor import WeightsEditor
from .confirm import ConfirmScreen
from .path_prompt import PathPrompt
from .styled_once import StyledOnce

BACKEND_HELP = "the component's implementations, each said beside the choice"


def backend_help(component: str, backend: str) -> str:
    """What the chosen backend of the component is (the contract's ``backend_help``)."""
    return get_component(component).backend_help.get(backend, BACKEND_HELP)


def backend_choices(spec: Component) -> str:
    """The component's backends by name, each with what it is: the help's backend line."""
    return "; ".join(
        f"{name}: {spec.backend_help.get(name, BACKEND_HELP)}" for name in sorted(spec.backends)
    )


MAX_ITER_HELP = "caps any tuner's iterations; blank: the tuner's own stopping rule"
COMPUTE_HELP = "blank: here; local:N: N Dask workers here; tcp://host:port or a scheduler file"
FOLDS_HELP = "K: after the run, tune on K−1 folds of drive groups, validate on the one left out"


def parse_compute(text: str) -> str | None:
    """The run's ``dask`` setting: blank for this machine, else a checked ``--dask`` value."""
    text = text.strip()
    return None if not text else parse_dask(text, "compute").address


SECTIONS_KEYS = Binding.Group("Go to", compact=True)
LEFT_TO_OTHER_BOXES = ("reset", "load_config")  # off in the Limits box, whose keys need room
CONFIG_HINT = "A TOML config: the same file that `lattune-tui --batch --config FILE` reads."


def tuner_choices(
    tuners: dict[str, TunerSpec], component: Component, backend: str
) -> list[tuple[str, str]]:
    """The tuner list: a tuner that cannot run for the component's backend marked ✗ (its help
    line says why, and the set-up refuses it)."""
    return [
        (name if fit(spec, component, backend).reason is None else f"{name} ✗", name)
        for name, spec in tuners.items()
    ]


def tuner_help(spec: TunerSpec, component: Component, backend: str) -> str:
    """The tuner's summary, and why it cannot run for the component or how it runs there."""
    can = fit(spec, component, backend)
    if can.reason is not None:
        return f"{spec.summary}. ✗ It cannot run for {component.name}: {can.reason}."
    return spec.summary + (f"; {can.note}" if can.note else "")


def params_read(config: TuningConfig) -> str:
    """What ``config``'s parameter file gave: its parameters' start values and the settings
    (the line under the params field); blank: the component's defaults."""
    if config.params is None:
        return "blank: the component's defaults"
    fmt = config.spec.file_format()
    if fmt is None:
        return ""
    with warnings.catch_warnings():  # what it ignores was said when the config read it
        warnings.simplefilter("ignore")
        settings, values = fmt.read(Path(config.params))
    count = len(dataclasses.fields(settings)) if dataclasses.is_dataclass(settings) else 0
    return f"read: {plural(len(values), 'weight')}, {plural(count, 'setting')}"


def settings_shown(spec: Component) -> bool:
    """Whether the Settings box shows the component's settings: a component with a
    parameter file of its own takes them from that file (the params field) instead."""
    return spec.file_format() is None


def settings_values(config: TuningConfig) -> Any:
    """The component's settings as ``config`` has them (its defaults if of another type)."""
    default = config.spec.settings()
    return config.planner if isinstance(config.planner, type(default)) else default


def settings_form(config: TuningConfig) -> OptionsForm:
    """The Settings box's form: the chosen component's settings, as its type says."""
    values = settings_values(config)
    return OptionsForm(type(values), values, labels=config.spec.setting_labels, id="planner")


def parse_max_iter(text: str) -> int | None:
    """The run's iteration limit: blank for none, else a whole number ≥ 1."""
    text = text.strip()
    if not text:
        return None
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"max iterations: {text!r} is not a whole number") from None
    if value < 1:
        raise ValueError("max iterations: must be at least 1 (or blank for no limit)")
    return value


def parse_folds(text: str, train: Sequence[CampaignDrive]) -> int | None:
    """The run's cross-validation: blank for none, else K folds the training drives'
    groups can fill (as ``--folds K`` checks them)."""
    text = text.strip()
    if not text:
        return None
    try:
        k = int(text)
    except ValueError:
        raise ValueError(f"folds: {text!r} is not a whole number") from None
    try:
        fold_splits([d.group for d in train], [d.drive.n_samples for d in train], k, seed=0)
    except ConfigError as exc:
        raise ValueError(f"folds: {str(exc).removeprefix('--folds ')}") from None
    return k


def _text_row(
    label: str, value: str, placeholder: str, field_id: str, help_text: str
) -> ComposeResult:
    """A form row of the Tuner box: its label, a text field and the field's help."""
    yield Label(label, classes="form-label")
    yield Field(value, placeholder=placeholder, compact=True, select_on_focus=False, id=field_id)
    yield Static(help_text, classes="option-help")


class ProposalLine(Static, can_focus=True):
    """A line of what the drive proposed, in the Start box: a click on it, or Enter with
    the focus on it (Shift+Tab from the first weight), undoes it."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("enter", "undo", "Undo line", show=False, id="setup.undo_line"),
    ]

    @dataclass
    class Chosen(Message):
        part: str  # component, params or plant

    def __init__(self, part: str, line: str, *, undone: bool) -> None:
        super().__init__(line, markup=False, classes="proposal-line")
        self.part = part
        self.set_class(undone, "-undone")

    def on_click(self) -> None:
        self.action_undo()

    def action_undo(self) -> None:
        self.post_message(self.Chosen(self.part))


class SetupBody(Widget):
    """The set-up screen's boxes (:meth:`SetupScreen.body`), mounted once it is shown."""

    def __init__(self, screen: SetupScreen) -> None:
        super().__init__(id="setup-body")
        self.setup = screen

    def compose(self) -> ComposeResult:
        yield from self.setup.body()


class SetupScreen(StyledOnce, Screen[None]):
    """The editable settings of the next tuning run."""

    HELP = """\
Everything a tuning run needs besides the drive.

- **Start**: what the drive proposed (its component, the parameter file beside it, the
  plant the import identified), a line each, and what the draft carries from the last
  log. **Ctrl+Z** undoes the last proposed line still in force, a click on a line (or
  Enter on it, Shift+Tab from the first weight) that line; an undone line says what is
  in force instead (the component takes its file with it).
- **Weights**: start value and bounds of each weight; *hold* keeps a weight at its start
  (the planner ignores a common scale of all five, so holding one pins the scale).
- **Tuner**: the method and its own settings; **max iterations** caps any tuner;
  **compute** says where the closed loops run (this machine, or a Dask cluster:
  `local:N` starts one here, `tcp://host:8786` or a scheduler file reaches a running one);
  for a campaign of several groups, **folds** K cross-validates after the run (`--folds K`).
- **Model**: the component (`lattune-tui --list-components` lists them, plugins too; the
  weights table then lists its parameters; a component with a parameter file of its own,
  as Autoware's `.param.yaml`, takes its settings and start values from the **params
  file**, as `--params` reads it), the plant it drives (`ideal`, its own
  model, or `delay_lag`: dead time, first-order lag and rate limit, optionally tuned; left
  at 0, the car's steering latency where the component knows it, as Apollo's) and
  the speed knots of a schedule (blank: constant weights; with knots each weight gets a
  start value per knot, columns `@v` of the weights table, and `w_u` held holds it at
  every knot).
- **Limits**: upper limits on KPIs (docs/kpis.md) that every drive's tuned run must
  respect, as the config's `[limits]` and `--limit NAME=VALUE`: each row a KPI picked by
  name and its upper limit in the unit shown beside it; **Ctrl+N** adds a row, **Ctrl+O**
  removes the one holding the focus (there, Ctrl+L and F5 wait for another box: their
  room in the footer is these keys'). A KPI marked ✗ counts events and cannot be limited.
- **Settings**: the component's own settings (the paper planner's horizon N, step Ts,
  state and input bounds), shown for a component without a parameter file.

Tab / Shift+Tab move between fields, **F2**, **F3**, **F4**, **F6** and **F7** jump to the
weights, the tuner, the settings, the model and the limits; every field is checked as you
type and the reason for a refusal is shown under its section. **Ctrl+S** saves all of it as
the config file that `lattune-tui --batch --config` reads, **Ctrl+L** loads one, **F5** resets
everything to the defaults, **Ctrl+R** starts the run, **Ctrl+P** opens the palette.
Leaving keeps the edits for the next run and the next log (an invalid field is not
kept: you are told).
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+r", "run", "Run", id="setup.run"),
        Binding("ctrl+s", "save_config", "Save", tooltip="save the config file", id="setup.save"),
        Binding("ctrl+l", "load_config", "Load", tooltip="load a config file", id="setup.load"),
        # one footer entry for the three jumps, so that F5, Esc and help fit in 80 columns
        Binding("f2", "section('weights')", "Weights", group=SECTIONS_KEYS, id="setup.weights"),
        Binding("f3", "section('tuner')", "Tuner", group=SECTIONS_KEYS, id="setup.tuner"),
        Binding("f4", "section('planner')", "Settings", group=SECTIONS_KEYS, id="setup.planner"),
        Binding("f6", "section('model')", "Model", group=SECTIONS_KEYS, id="setup.model"),
        Binding("f7", "section('limits')", "Limits", group=SECTIONS_KEYS, id="setup.limits"),
        Binding("f5", "reset", "Defaults", id="setup.reset"),
        # said in the lines of what the drive proposed, where it applies
        Binding("ctrl+z", "undo_proposal", "Undo proposal", show=False, id="setup.undo"),
        Binding("escape", "back", "Back", id="setup.back"),
    ]

    # Nothing focused as the screen opens: a key typed while it was being built (seconds)
    # would land in the first field. The first start value is focused once the screen is
    # shown (:meth:`_ready`); Textual's default (the first focusable widget) would focus
    # the scrolling container, and restyling its 300 nodes on that focus and again on the
    # blur was a third of the screen's start.
    AUTO_FOCUS = ""
    FIRST_FIELD = "#weights-grid Input"

    SECTIONS: ClassVar[dict[str, str]] = {
        "weights": "#weights-grid Input",
        "tuner": "#tuner",
        "planner": "#planner Input",
        "model": "#component",
        "limits": "#limits Select",
    }

    def __init__(self, session: Session, config_path: Path | None = None) -> None:
        super().__init__()
        self.campaign = session.campaign
        self.opened = session.log  # the log, folder of logs or manifest that was opened
        self.drives = session.drives
        self.config = session.config
        # the component's own settings and defaults, as the Model box's component and params
        # file make them (None: the file cannot be read, ``model_problem`` says why)
        self.base: TuningConfig | None = session.config
        self.model_problem: str | None = None
        self.config_path = config_path
        self.config_default = session.config_file  # a save's first proposal: not in lattune's tree
        self.tuners = available_tuners()
        self.tuner_choices: list[tuple[str, str]] = []  # as the tuner list shows them
        self.folds = session.folds
        self.groups = len({d.group for d in self.campaign if d.role == "train"})
        # what the drive proposed, a (part, line) each, and what the last log left
        self.proposal, self.unproposed = session.proposal, session.unproposed
        self.proposed, self.undone = list(session.proposed), session.undone
        self.origin = session.origin()[len(self.proposed) :]
        self.ready_at: float | None = None  # when it was shown: keys typed before are dropped
        self.applying = False  # a config is being shown in the fields (:meth:`apply`)

    def compose(self) -> ComposeResult:
        """A line saying it is opening; the boxes are built once that line is shown
        (:meth:`_build`), as they take a second or more."""
        yield Header()
        yield Static("opening the set-up …", id="setup-loading")
        # this footer's keys fill 80 columns; Ctrl+P works here all the same (help says so)
        yield Footer(show_command_palette=False)

    def body(self) -> ComposeResult:
        """The set-up's boxes and its status line."""
        config = self.config
        backends = sorted(get_component(config.component).backends)
        if config.backend not in backends:
            backends.append(config.backend)
        with VerticalScroll(id="setup"):
            with Vertical(id="setup-main"):
                with Vertical(id="setup-origin") as origin:
                    origin.border_title = "Start"
                    origin.display = bool(self.proposed or self.origin)
                    yield from self._origin_lines()
                editor = WeightsEditor(
                    config.bounds,
                    config.held,
                    speeds=config.schedule.speeds,
                    starts=config.schedule_start,
                    id="weights",
                )
                editor.border_title = "Weights"
                yield editor
                with Vertical(id="tuner-box") as box:
                    box.border_title = "Tuner"
                    with Grid(classes="options-grid"):
                        yield Label("tuner", classes="form-label")
                        self.tuner_choices = tuner_choices(self.tuners, config.spec, config.backend)
                        yield Select(
                            self.tuner_choices,
                            value=config.tuner,
                            allow_blank=False,
                            compact=True,
                            id="tuner",
                        )
                        summary = tuner_help(self.tuners[config.tuner], config.spec, config.backend)
                        yield Static(summary, id="tuner-help", classes="option-help")
                        yield Label("backend", classes="form-label")
                        yield Select(
                            [(b, b) for b in backends],
                            value=config.backend,
                            allow_blank=False,
                            compact=True,
                            id="backend",
                        )
                        yield Static(
                            backend_help(config.component, config.backend),
                            id="backend-help",
                            classes="option-help",
                        )
                        max_iter = "" if config.max_iter is None else str(config.max_iter)
                        yield from _text_row("max iterations", max_iter, "none", "max-iter",
                                             MAX_ITER_HELP)  # fmt: skip
                        yield from _text_row("compute", config.dask or "", "this machine",
                                             "compute", COMPUTE_HELP)  # fmt: skip
                        if self.groups > 1:  # a campaign of several groups can be folded
                            folds = "" if self.folds is None else str(self.folds)
                            yield from _text_row("folds", folds, "none", "folds", FOLDS_HELP)
                    with ContentSwitcher(initial=f"tuner-{config.tuner}", id="tuner-options"):
                        yield self._tuner_form(config.tuner)
                with Vertical(id="limits-box") as limits:
                    limits.border_title = "Limits"
                    yield LimitsForm(config.limits, config.component, id="limits")
                with Vertical(id="model-box") as model:
                    model.border_title = "Model"
                    form = ModelForm(
                        config.component, config.plant, config.schedule, config.params, id="model"
                    )
                    form.actuator = config.spec.plant_defaults(config.planner)
                    form.rate_scale = config.spec.steer_rate_scale(config.planner)
                    yield form
            with Vertical(id="planner-box") as planner:
                planner.display = settings_shown(config.spec)
                planner.border_title = "Settings"
                yield settings_form(config)
        yield Static("", id="setup-status")

    def help_topic(self) -> str:
        """The screen's help, then every option of the chosen tuner and of the settings."""
        if self.ready_at is None:
            return self.HELP
        tuner = str(self.query_one("#tuner", Select).value)
        form = self.query_one("#planner", OptionsForm)
        spec = get_component(self.query_one(ModelForm).component())
        return (
            f"{self.HELP}\n**max iterations**: {MAX_ITER_HELP}; "
            f"**backend**: {backend_choices(spec)}; "
            f"**compute**: {COMPUTE_HELP}; **folds** (campaigns): {FOLDS_HELP}.\n\n"
            f"### {tuner}: {self.tuners[tuner].summary}\n\n"
            f"{option_help(self.tuners[tuner].options)}\n\n"
            f"### Settings of {spec.name}\n\n"
            f"{option_help(form.options_type, spec.setting_labels)}\n"
        )

    def _tuner_form(self, name: str) -> OptionsForm:
        """The settings form of tuner ``name``; forms are built when first shown."""
        spec = self.tuners[name]
        return OptionsForm(spec.options, self.config.options_for(name), id=f"tuner-{name}")

    def on_mount(self) -> None:
        head = "Set up · "
        self.sub_title = head + titled_path(self.opened or "", self.app.size.width, head)
        self.call_after_refresh(self._build)

    async def _build(self) -> None:
        """The boxes, after the opening line was painted."""
        await self.mount(SetupBody(self), before=self.query_one(Footer))
        await self.query_one("#setup-loading").remove()
        self._show_params_read()
        self._show_status()
        self.call_after_refresh(self._ready)

    def _ready(self) -> None:
        """Shown: the keys work, and the first field takes what is typed from now on (what
        was typed while the screen was built is not typed: see :class:`Field`)."""
        self.ready_at = get_time()
        if self.focused is None:
            self.set_focus(self.query(self.FIRST_FIELD).first())
        self.refresh_bindings()

    def _in_force(self) -> list[str]:
        """The parts of the drive's proposal not undone, in the Start box's order."""
        return [part for part, line in self.proposed if part not in self.undone]

    def _origin_lines(self) -> list[Static]:
        """Where the draft comes from, a line each (the drive's proposal first, a click on
        one undoes it), and the keys that take it back."""
        if not (self.proposed or self.origin):
            return []
        keys = []
        if self._in_force():
            keys.append("Ctrl+Z undoes the last line; a click or Enter on a line undoes it")
        keys.append(f"F5: {(self.base or self.config).component}'s defaults")
        lines: list[Static] = [
            ProposalLine(part, line, undone=part in self.undone) for part, line in self.proposed
        ]
        lines += [Static(line, markup=False) for line in self.origin]
        return [*lines, Static("; ".join(keys), markup=False, classes="origin-keys")]

    async def _show_origin(self) -> None:
        box = self.query_one("#setup-origin")
        await box.remove_children()
        await box.mount_all(self._origin_lines())
        box.display = bool(self.proposed or self.origin)

    def _forms(self) -> dict[str, OptionsForm]:
        """The settings form and the tuner forms built so far, by config section."""
        form = self.query_one("#planner", OptionsForm)
        section = (self.base or self.config).spec.settings_section
        forms = {section: form} if self.query_one("#planner-box").display else {}
        for form in self.query_one("#tuner-options").query_children(OptionsForm):
            forms[f"tuners.{(form.id or '').removeprefix('tuner-')}"] = form
        return forms

    def _tuner_options(self) -> dict[str, dict[str, object]]:
        """Each tuner's settings: from its form if it was shown, else as loaded."""
        forms = self._forms()
        return {
            name: forms[f"tuners.{name}"].values()
            if f"tuners.{name}" in forms
            else dict(self.config.tuner_options.get(name, {}))
            for name in self.tuners
        }

    def collect(self) -> tuple[RunRequest | None, list[str]]:
        """The run as entered, or the list of what is wrong with it."""
        editor = self.query_one(WeightsEditor)
        model = self.query_one(ModelForm)
        problems = list(editor.problems)
        base = self.base
        if model.problem is not None:
            problems.append(f"model: {model.problem}")
        elif self.model_problem is not None:
            problems.append(self.model_problem)
        elif base is None or (base.component, base.params) != (model.component(), model.params()):
            problems.append("model: the weights table is being rebuilt for the component")
        elif model.speeds() != editor.speeds:
            problems.append("model: the weights table is being rebuilt for the new knots")
        elif settings_shown(base.spec) and not self._settings_built(base):
            # a Select's change handled while the Settings box swaps its form (F5, Ctrl+Z)
            problems.append("model: the settings are being rebuilt for the component")
        problems += [f"{where}: {f.problem}" for where, f in self._forms().items() if f.problem]
        limits = self.query_one(LimitsForm)
        problems += limits.problems
        max_iter = None
        try:
            max_iter = parse_max_iter(self.query_one("#max-iter", Input).value)
        except ValueError as exc:
            problems.append(str(exc))
        folds = None
        if self.groups > 1:
            train = [d for d in self.campaign if d.role == "train"]
            try:
                folds = parse_folds(self.query_one("#folds", Input).value, train)
            except ValueError as exc:
                problems.append(str(exc))
        dask = None
        try:
            dask = parse_compute(self.query_one("#compute", Input).value)
        except LattuneError as exc:
            problems.append(str(exc))
        backend = str(self.query_one("#backend", Select).value)
        component = get_component(model.component())
        if backend not in component.backends:
            problems.append(
                f"backend {backend!r} is not available; choose {sorted(component.backends)}"
            )
        else:
            tuner = str(self.query_one("#tuner", Select).value)
            refused = fit(self.tuners[tuner], component, backend).reason
            if refused is not None:
                problems.append(f"tuner {tuner} cannot run for {component.name}: {refused}")
        if problems or base is None:
            return None, problems
        try:
            # Settings this screen does not show (how bags are imported, …) stay as they were.
            config = dataclasses.replace(
                self.config,
                planner=self.query_one("#planner", OptionsForm).build()
                if settings_shown(base.spec)
                else base.planner,
                bounds=editor.bounds(),
                tuner=str(self.query_one("#tuner", Select).value),
                backend=backend,
                held=editor.held(),
                component=model.component(),
                # the files of the component chosen, as read (another's car or hash: none)
                params=base.params,
                params_sha256=base.params_sha256,
                vehicle=base.vehicle,
                vehicle_sha256=base.vehicle_sha256,
                plant=model.plant(),
                schedule=Schedule(model.speeds()),
                schedule_start=editor.schedule_start(),
                max_iter=max_iter,
                dask=dask,
                tuner_options=self._tuner_options(),
                limits=limits.limits(),
            )
            request = RunRequest(self.campaign, config, folds)
            request.problem()  # the engine's own checks, e.g. not all weights held
        except (ValueError, LattuneError) as exc:
            return None, [str(exc)]
        return request, []

    def _show_status(self) -> None:
        """Show whether the fields make a run, and tell the app what they make."""
        if self.applying:
            return  # said once every box shows the config (:meth:`apply`)
        request, problems = self.collect()
        config, folds = (None, None) if request is None else (request.config, request.folds)
        self.post_message(DraftEdited(config, tuple(problems), folds))
        status = self.query_one("#setup-status", Static)
        status.set_class(bool(problems), "-error")
        if request is None:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            status.update(Text(f"✗ {problems[0]}{more}"))  # a message: [apollo] is text
        else:
            config = request.config
            free = int(request.problem().free_mask.sum())
            where = f" on Dask {config.dask}" if config.dask else ""
            folds = f", then {request.folds} folds" if request.folds else ""
            limits = f", {plural(len(config.limits), 'limit')}" if config.limits else ""
            status.update(
                f"✓ ready: {config.tuner} on {config.backend}{where}, {free} free parameters"
                f"{limits}{folds}; Ctrl+R runs"
            )

    @on(WeightsEditor.Changed)
    @on(OptionsForm.Changed)
    @on(LimitsForm.Changed)
    @on(Input.Changed, "#max-iter")
    @on(Input.Changed, "#compute")
    @on(Input.Changed, "#folds")
    def _changed(self) -> None:
        self._show_status()

    @on(Select.Changed, "#backend")
    def _backend_changed(self) -> None:
        self._show_backend_help()
        self._show_tuners()
        self._show_status()

    def _show_backend_help(self) -> None:
        """The chosen backend of the chosen component, in its own words."""
        component = self.query_one(ModelForm).component()
        backend = str(self.query_one("#backend", Select).value)
        self.query_one("#backend-help", Static).update(backend_help(component, backend))

    def _show_tuners(self) -> None:
        """Mark the tuners that cannot run for the chosen component and backend."""
        component = get_component(self.query_one(ModelForm).component())
        backend = str(self.query_one("#backend", Select).value)
        if backend not in component.backends:
            return  # the status line says so
        chosen = self.query_one("#tuner", Select)
        tuner = str(chosen.value)
        choices = tuner_choices(self.tuners, component, backend)
        if choices != self.tuner_choices:
            self.tuner_choices = choices
            with chosen.prevent(Select.Changed):
                chosen.set_options(choices)
                chosen.value = tuner
        help_text = tuner_help(self.tuners[tuner], component, backend)
        self.query_one("#tuner-help", Static).update(help_text)

    @on(ModelForm.Changed)
    async def _model_changed(self, event: ModelForm.Changed) -> None:
        """Another component or params file rebuilds the weights table with its parameters
        (names, start values, bounds, held set) and backends; new knots with a start column
        per knot."""
        form = event.form
        if self.applying:
            return  # the config applied sets the component, its table and knots itself
        if form.problem is None:
            await self._switch_model(form.component(), form.params())
            self.query_one(LimitsForm).set_component(form.component())
            self._show_params_read()
        if form.problem is None and form.speeds() != self.query_one(WeightsEditor).speeds:
            await self.query_one(WeightsEditor).set_speeds(form.speeds())
        self._show_status()

    async def _switch_model(self, component: str, params: str | None) -> None:
        """Read the component's defaults and the params file (the CLI's messages if not)."""
        base = self.base
        if base is not None and (base.component, base.params) == (component, params):
            return
        before = (self.base or self.config).spec
        try:
            base = component_config(self.base or self.config, component, params)
            base.spec.file_format()  # its files' reader: an optional package not installed
            base.spec.vehicle_format()
        except LattuneError as exc:
            self.base, self.model_problem = None, str(exc)
            return
        self.base, self.model_problem = base, None
        form = self.query_one(ModelForm)
        form.actuator = base.spec.plant_defaults(base.planner)
        form.set_rate_scale(base.spec.steer_rate_scale(base.planner))
        if component != before.name and form.plant() == before.default_plant:
            form.set_plant(base.spec.default_plant)  # the new component's default car
        await self.query_one(WeightsEditor).set_values(
            base.bounds, base.held, base.schedule.speeds, base.schedule_start
        )
        backend = self.query_one("#backend", Select)
        backend.set_options([(b, b) for b in sorted(get_component(component).backends)])
        backend.value = base.backend
        self._show_backend_help()
        self._show_tuners()
        await self._show_settings(base)

    def _show_params_read(self) -> None:
        """Under the params field: what its file gave, or why it cannot be read."""
        form = self.query_one(ModelForm)
        if self.model_problem is not None:
            form.set_read(f"✗ {self.model_problem}", error=True)
        elif self.base is not None:
            try:
                form.set_read(params_read(self.base))
            except (LattuneError, OSError) as exc:  # changed or gone since it was read
                form.set_read(f"✗ {exc}", error=True)

    def _settings_built(self, config: TuningConfig) -> bool:
        """Whether the Settings box holds one form, of ``config``'s component's settings."""
        forms = self.query("#planner").results(OptionsForm)
        return [f.options_type for f in forms] == [type(config.spec.settings())]

    async def _show_settings(self, config: TuningConfig) -> None:
        """The Settings box for ``config``'s component: its form (rebuilt for another
        settings type) with ``config``'s values, hidden where a parameter file holds them."""
        box = self.query_one("#planner-box")
        box.display = settings_shown(config.spec)
        form = self.query_one("#planner", OptionsForm)
        if form.options_type is type(config.spec.settings()):
            form.set_values(settings_values(config))
            return
        await form.remove()
        await box.mount(settings_form(config))

    @on(Select.Changed, "#tuner")
    async def _tuner_changed(self, event: Select.Changed) -> None:
        switcher = self.query_one("#tuner-options", ContentSwitcher)
        name = str(event.value)
        if not switcher.query_children(f"#tuner-{name}"):
            await switcher.mount(self._tuner_form(name))
        switcher.current = f"tuner-{name}"
        self._show_tuners()
        self._show_status()

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        """While it is being built only Esc works (the others are shown, dimmed). In the
        Limits box its own keys take the room of Load and Defaults in the footer's 80
        columns (both work from every other box)."""
        if self.ready_at is None:
            return True if action == "back" else None
        if action in LEFT_TO_OTHER_BOXES:
            focused = self.focused
            return not (
                focused is not None and self.query_one(LimitsForm) in focused.ancestors_with_self
            )
        return True

    def action_run(self) -> None:
        request, problems = self.collect()
        if request is None:
            self.notify("\n".join(problems), title="Cannot run yet", severity="error")
            return
        self.post_message(RunRequested())

    def action_back(self) -> None:
        if self.ready_at is None:  # left while being built: nothing was edited
            self.dismiss()
            return
        _, problems = self.collect()
        if problems:
            self.notify(
                f"{problems[0]}: not kept; the last valid settings stay.",
                title="Set-up",
                severity="warning",
            )
        self.dismiss()

    def action_section(self, name: str) -> None:
        """Focus the section's first field now: ``Widget.focus`` would only queue it, and a
        key typed right after (Enter to open the tuner list) would reach the old field."""
        found = self.query(self.SECTIONS[name])
        # no limit yet: the form itself holds the focus, for Ctrl+N to add one
        self.set_focus(found.first() if found else self.query_one(LimitsForm))

    def action_reset(self) -> None:
        """Back to the chosen component's defaults (its parameter file's, where one is read),
        keeping the tuner, backend and compute: said as it starts, and when done."""
        request, _ = self.collect()
        draft = self.config if request is None else request.config
        name = draft.component

        def reset(yes: bool | None) -> None:
            if not yes:
                return
            try:
                config = defaults(draft)
            except LattuneError as exc:
                self.notify(str(exc), title="Not reset", severity="error")
                return
            self.query_one("#setup-status", Static).update(f"resetting to {name}'s defaults …")
            self.call_after_refresh(self._reset_to, config)

        self.app.push_screen(
            ConfirmScreen(
                "Reset?",
                f"Put every weight, bound, limit and the plant back to {name}'s defaults?",
            ),
            reset,
        )

    async def _reset_to(self, config: TuningConfig) -> None:
        self.post_message(DraftReset(config))
        self.origin, self.proposed, self.proposal, self.unproposed = [], [], None, None
        await self.apply(config)
        await self._show_origin()
        self.notify(f"back at {config.component}'s defaults; tuner {config.tuner}", title="Set-up")

    def action_undo_proposal(self) -> None:
        """The last line of the drive's proposal still in force undone (said in the Start
        box); shown after the key's handling, as a loaded config is (the field that had the
        key may be rebuilt)."""
        left = self._in_force()
        if not left:
            self.notify("the drive proposed nothing left to undo", title="Set-up")
            return
        self.call_later(self._undo_proposal, left[-1])

    def on_proposal_line_chosen(self, message: ProposalLine.Chosen) -> None:
        if message.part in self.undone:
            self.notify("that line is undone already", title="Set-up")
            return
        self.call_later(self._undo_proposal, message.part)

    async def _undo_proposal(self, part: str) -> None:
        """The draft made again from the one before the proposal, ``part`` undone too, the
        edits made since kept (:func:`.proposal.undo_part`, as the session makes it)."""
        if self.proposal is None or self.unproposed is None:
            return
        self.undone = self.undone | {part}
        request, _ = self.collect()
        current = request.config if request is not None else None
        config, lines = undo_part(self.unproposed, self.proposal, self.undone, part, current)
        self.proposed = lines
        self.post_message(ProposalUndone(part))
        keyed = isinstance(self.focused, ProposalLine)  # Enter on it: the focus stays there
        await self.apply(config)
        await self._show_origin()
        if keyed:
            self.set_focus(next(w for w in self.query(ProposalLine) if w.part == part))
        said = dict(lines)[part]
        self.notify(said, title="Proposal undone")

    def action_save_config(self) -> None:
        request, problems = self.collect()
        if request is None:
            self.notify("\n".join(problems), title="Cannot save yet", severity="error")
            return
        config = request.config

        def write(path: Path | None, overwrite: bool = False) -> None:
            if path is None:
                return
            try:
                save_config(path, config, overwrite=overwrite)
            except FileExistsError:
                self.app.push_screen(
                    ConfirmScreen("Overwrite?", f"{display_path(path)} exists. Replace it?"),
                    lambda yes: write(path, overwrite=True) if yes else None,
                )
                return
            except OSError as exc:
                self.notify(f"{path}: {exc.strerror or exc}", title="Not saved", severity="error")
                return
            self.config_path = path
            self.notify(f"saved {display_path(path)}", title="Config saved")

        self.app.push_screen(
            PathPrompt(
                "Save config as", display_path(self.config_path or self.config_default), CONFIG_HINT
            ),
            write,
        )

    def action_load_config(self) -> None:
        def read(path: Path | None) -> None:
            if path is None:
                return
            try:
                config = load_config(path)
            except LattuneError as exc:
                self.notify(str(exc), title="Config not loaded", severity="error")
                return
            self.call_later(self.apply, config)
            self.config_path = path
            self.notify(f"loaded {display_path(path)}", title="Config loaded")

        self.app.push_screen(
            PathPrompt("Load config from", str(self.config_path or "lattune.toml"), CONFIG_HINT),
            read,
        )

    async def apply(self, config: TuningConfig) -> None:
        """Show ``config`` in every field; the fields' own change handlers wait meanwhile
        (the boxes are rebuilt in steps, and a half-built one is no draft)."""
        self.applying = True
        try:
            await self._apply(config)
        finally:
            self.applying = False
        self._show_params_read()
        self._show_status()

    async def _apply(self, config: TuningConfig) -> None:
        self.config = config
        self.base, self.model_problem = config, None
        form = self.query_one(ModelForm)
        form.actuator = config.spec.plant_defaults(config.planner)
        form.set_rate_scale(config.spec.steer_rate_scale(config.planner))
        form.set_values(config.component, config.plant, config.schedule, config.params)
        backend = self.query_one("#backend", Select)
        backend.set_options([(b, b) for b in sorted(get_component(config.component).backends)])
        await self._show_settings(config)
        await self.query_one(WeightsEditor).set_values(
            config.bounds, config.held, config.schedule.speeds, config.schedule_start
        )
        await self.query_one(LimitsForm).set_values(config.limits, config.component)
        for where, form in self._forms().items():
            if where.startswith("tuners."):
                form.set_values(config.options_for(where.removeprefix("tuners.")))
        self.query_one("#tuner", Select).value = config.tuner
        self.query_one("#max-iter", Input).value = str(config.max_iter or "")
        self.query_one("#compute", Input).value = config.dask or ""
        backend = self.query_one("#backend", Select)
        if config.backend in get_component(config.component).backends:
            backend.value = config.backend
        else:
            self.notify(f"backend {config.backend!r} is not available here", severity="warning")
        self._show_backend_help()
        self._show_tuners()

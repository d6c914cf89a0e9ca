"""Set up a tuning run: weights and bounds, the tuner and its settings, the planner, the backend.

Everything here is the config file that ``lattune --batch --config`` reads, and
can be loaded from and saved to it. The tuner list and each tuner's settings come
from the engine's registry, so a newly registered tuner shows up here unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import ClassVar

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Grid, Vertical, VerticalScroll
from textual.screen import Screen
from textual.widgets import ContentSwitcher, Footer, Header, Input, Label, Select, Static

from lattune_core import DriveLog, PlannerSettings, available_tuners
from lattune_core.closed_loop import BACKENDS
from lattune_core.config import TuningConfig, load_config, save_config
from lattune_core.errors import LattuneError

from ..format import display_path
from ..messages import RunRequest, RunRequested
from ..widgets.options_form import OptionsForm
from ..widgets.weights_editor import WeightsEditor
from .confirm import ConfirmScreen
from .path_prompt import PathPrompt

PLANNER_LABELS = {
    "horizon": "N (horizon)",
    "ts": "Ts [s]",
    "x_min": "x_min d,θ,κ,κ̇",
    "x_max": "x_max d,θ,κ,κ̇",
    "u_min": "u_min",
    "u_max": "u_max",
    "soft_penalty": "soft penalty",
}
CONFIG_HINT = "A TOML config: the same file that `lattune --batch --config FILE` reads."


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


class SetupScreen(Screen[None]):
    """The editable settings of the next tuning run."""

    HELP = """\
Everything a tuning run needs besides the drive.

- **Weights**: start value and bounds of each weight; *hold* keeps a weight at its start
  (the planner ignores a common scale of all five, so holding one pins the scale).
- **Tuner**: the method and its own settings; **max iterations** caps any tuner.
- **Planner**: horizon N, step Ts, state bounds (d, θ, κ, κ̇) and input bounds.

Tab / Shift+Tab move between fields; every field is checked as you type and the
reason for a refusal is shown under its section. **Ctrl+S** saves all of it as the
config file that `lattune --batch --config` reads, **Ctrl+L** loads one,
**Ctrl+R** starts the run.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+r", "run", "Run", id="setup.run"),
        Binding("ctrl+s", "save_config", "Save config", id="setup.save"),
        Binding("ctrl+l", "load_config", "Load config", id="setup.load"),
        Binding("escape", "app.pop_screen", "Back", id="setup.back"),
    ]

    def __init__(
        self,
        drives: Sequence[DriveLog],
        config: TuningConfig,
        max_iter: int | None,
        config_path: Path | None = None,
    ) -> None:
        super().__init__()
        self.drives = tuple(drives)
        self.config = config
        self.max_iter = max_iter
        self.config_path = config_path
        self.tuners = available_tuners()

    def compose(self) -> ComposeResult:
        config = self.config
        backends = sorted(BACKENDS)
        if config.backend not in backends:
            backends.append(config.backend)
        yield Header()
        with VerticalScroll(id="setup"):
            with Vertical(id="setup-main"):
                editor = WeightsEditor(config.bounds, config.held, id="weights")
                editor.border_title = "Weights"
                yield editor
                with Vertical(id="tuner-box") as box:
                    box.border_title = "Tuner"
                    with Grid(classes="form-grid"):
                        yield Label("tuner", classes="form-label")
                        yield Select(
                            [(f"{n}: {s.summary}", n) for n, s in self.tuners.items()],
                            value=config.tuner,
                            allow_blank=False,
                            compact=True,
                            id="tuner",
                        )
                        yield Label("backend", classes="form-label")
                        yield Select(
                            [(b, b) for b in backends],
                            value=config.backend,
                            allow_blank=False,
                            compact=True,
                            id="backend",
                        )
                        yield Label("max iterations", classes="form-label")
                        yield Input(
                            "" if self.max_iter is None else str(self.max_iter),
                            placeholder="none: the tuner's own stopping rule",
                            compact=True,
                            select_on_focus=False,
                            id="max-iter",
                        )
                    with ContentSwitcher(initial=f"tuner-{config.tuner}", id="tuner-options"):
                        yield self._tuner_form(config.tuner)
            with Vertical(id="planner-box") as planner:
                planner.border_title = "Planner"
                yield OptionsForm(
                    PlannerSettings, config.planner, labels=PLANNER_LABELS, id="planner"
                )
        yield Static("", id="setup-status")
        yield Footer()

    def _tuner_form(self, name: str) -> OptionsForm:
        """The settings form of tuner ``name``; forms are built when first shown."""
        spec = self.tuners[name]
        return OptionsForm(spec.options, self.config.options_for(name), id=f"tuner-{name}")

    def on_mount(self) -> None:
        self.sub_title = f"Set up · {display_path(self.drives[0].source or '')}"
        self.query_one("#weights-grid Input").focus()
        self._show_status()

    def _forms(self) -> dict[str, OptionsForm]:
        """The planner form and the tuner forms built so far, by config section."""
        forms = {"planner": self.query_one("#planner", OptionsForm)}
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
        problems = list(editor.problems)
        problems += [f"{where}: {f.problem}" for where, f in self._forms().items() if f.problem]
        max_iter = None
        try:
            max_iter = parse_max_iter(self.query_one("#max-iter", Input).value)
        except ValueError as exc:
            problems.append(str(exc))
        backend = str(self.query_one("#backend", Select).value)
        if backend not in BACKENDS:
            problems.append(f"backend {backend!r} is not available; choose {sorted(BACKENDS)}")
        if problems:
            return None, problems
        try:
            config = TuningConfig(
                planner=self.query_one("#planner", OptionsForm).build(),
                bounds=editor.bounds(),
                tuner=str(self.query_one("#tuner", Select).value),
                backend=backend,
                held=editor.held(),
                tuner_options=self._tuner_options(),
            )
            request = RunRequest(self.drives, config, max_iter)
            request.problem()  # the engine's own checks, e.g. not all weights held
        except (ValueError, LattuneError) as exc:
            return None, [str(exc)]
        return request, []

    def _show_status(self) -> None:
        request, problems = self.collect()
        status = self.query_one("#setup-status", Static)
        status.set_class(bool(problems), "-error")
        if request is None:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            status.update(f"✗ {problems[0]}{more}")
        else:
            config = request.config
            free = 5 - len(config.held)
            status.update(
                f"✓ ready: {config.tuner} on {config.backend}, {free} free weights; Ctrl+R runs"
            )

    @on(WeightsEditor.Changed)
    @on(OptionsForm.Changed)
    @on(Input.Changed, "#max-iter")
    @on(Select.Changed, "#backend")
    def _changed(self) -> None:
        self._show_status()

    @on(Select.Changed, "#tuner")
    async def _tuner_changed(self, event: Select.Changed) -> None:
        switcher = self.query_one("#tuner-options", ContentSwitcher)
        name = str(event.value)
        if not switcher.query_children(f"#tuner-{name}"):
            await switcher.mount(self._tuner_form(name))
        switcher.current = f"tuner-{name}"
        self._show_status()

    def action_run(self) -> None:
        request, problems = self.collect()
        if request is None:
            self.notify("\n".join(problems), title="Cannot run yet", severity="error")
            return
        self.post_message(RunRequested(request))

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
            PathPrompt("Save config as", str(self.config_path or "lattune.toml"), CONFIG_HINT),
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
            self.apply(config)
            self.config_path = path
            self.notify(f"loaded {display_path(path)}", title="Config loaded")

        self.app.push_screen(
            PathPrompt("Load config from", str(self.config_path or "lattune.toml"), CONFIG_HINT),
            read,
        )

    def apply(self, config: TuningConfig) -> None:
        """Show ``config`` in every field."""
        self.config = config
        self.query_one(WeightsEditor).set_values(config.bounds, config.held)
        self.query_one("#planner", OptionsForm).set_values(config.planner)
        for where, form in self._forms().items():
            if where.startswith("tuners."):
                form.set_values(config.options_for(where.removeprefix("tuners.")))
        self.query_one("#tuner", Select).value = config.tuner
        backend = self.query_one("#backend", Select)
        if config.backend in BACKENDS:
            backend.value = config.backend
        else:
            self.notify(f"backend {config.backend!r} is not available here", severity="warning")
        self._show_status()

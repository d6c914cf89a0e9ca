"""The lattune terminal app: open a drive log, set up a run, watch it tune, export the weights.

The app holds what outlives a screen (the loaded drive, the last config) and
moves between the screens; all tuning is the engine's, run from the run screen.
A log is opened as ``lattune --batch`` opens it: split into segments where it has
gaps or standstills, and, only when the user asks, without its damaged parts.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import ClassVar

from textual import work
from textual.app import App, SystemCommand
from textual.binding import Binding, BindingType
from textual.screen import Screen
from textual.worker import get_current_worker

from lattune_core import DriveLog, available_tuners
from lattune_core.config import TuningConfig
from lattune_core.errors import DamagedLogError, DriveLogError
from lattune_core.io import load

from .format import display_path
from .messages import DriveLoaded, DriveLoadFailed, LogChosen, RunRequested
from .recent import RecentFiles
from .screens.drive import DriveScreen
from .screens.help import HelpScreen, user_bindings
from .screens.open import OpenScreen
from .screens.run import RunScreen
from .screens.setup import SetupScreen

SETUP = "setup"


@dataclass
class Session:
    """What the user has chosen so far; kept across screens and runs."""

    config: TuningConfig = field(default_factory=TuningConfig)
    drives: tuple[DriveLog, ...] = ()
    max_iter: int | None = None


class LattuneApp(App[None]):
    """Open → drive summary → set up → run → results → export, all from the keyboard."""

    TITLE = "lattune"
    CSS_PATH = "app.tcss"
    HORIZONTAL_BREAKPOINTS: ClassVar[list[tuple[int, str]]] = [(0, "-narrow"), (110, "-wide")]
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("question_mark,f1", "help", "Help", key_display="?/F1", id="app.help"),
    ]

    def __init__(
        self,
        log: Path | None = None,
        config: TuningConfig | None = None,
        *,
        start_dir: Path | None = None,
        recent: RecentFiles | None = None,
    ) -> None:
        super().__init__()
        self.session = Session(config=config or TuningConfig())
        self.initial_log = log
        self.start_dir = start_dir or Path.cwd()
        self.recent = recent or RecentFiles()

    async def on_mount(self) -> None:
        await self.push_screen(OpenScreen(self.start_dir, self.recent.load()))
        self._import_tuners()
        if self.initial_log is not None:
            self.load(self.initial_log)

    @work(thread=True, exit_on_error=False, group="import")
    def _import_tuners(self) -> None:
        """Importing the tuners (SciPy, FilterPy) takes seconds: done before the set-up needs it."""
        available_tuners()

    # ------------------------------------------------------------------ opening a log

    def _open_screen(self) -> OpenScreen:
        """Back to the open screen at the bottom of the stack, closing everything above."""
        while not isinstance(self.screen, OpenScreen):
            self.pop_screen()
        return self.screen

    def load(self, path: Path, *, use_intact: bool = False) -> None:
        parts = " (its intact parts)" if use_intact else ""
        self._open_screen().show_status(f"loading {display_path(path)}{parts} …")
        self._load_in_background(path, use_intact)

    @work(thread=True, exit_on_error=False, exclusive=True, group="load")
    def _load_in_background(self, path: Path, use_intact: bool) -> None:
        """A big recording takes a while to scan; the UI stays live meanwhile."""
        try:
            settings = self.session.config.import_settings  # how a ROS 2 bag is imported
            drives = tuple(load(path, settings=settings, use_intact=use_intact))
            message: DriveLoaded | DriveLoadFailed = DriveLoaded(path, drives)
        except DamagedLogError as exc:  # the app offers its own key for the intact parts
            message = DriveLoadFailed(path, exc.damage, damaged=True)
        except DriveLogError as exc:
            message = DriveLoadFailed(path, str(exc))
        except Exception as exc:  # a bad file must never take the app down
            message = DriveLoadFailed(path, f"{path}: cannot load: {exc!r}")
        if not get_current_worker().is_cancelled:  # a newer choice replaced this one
            self.post_message(message)

    def on_log_chosen(self, message: LogChosen) -> None:
        self.load(message.path, use_intact=message.use_intact)

    def on_drive_loaded(self, message: DriveLoaded) -> None:
        session = self.session
        session.drives = message.drives
        screen = self._open_screen()
        screen.show_status("")
        screen.set_recent(self.recent.add(message.path))
        # One set-up screen per drive, kept while the drive is open, so that leaving it
        # (Escape, or a look at the summary) loses no edits; a new drive starts from them.
        if self.is_screen_installed(SETUP):
            previous = self.get_screen(SETUP)
            request, _ = previous.collect() if isinstance(previous, SetupScreen) else (None, [])
            if request is not None:
                session.config, session.max_iter = request.config, request.max_iter
            self.uninstall_screen(SETUP)
        self.install_screen(SetupScreen(message.drives, session.config, session.max_iter), SETUP)
        self.push_screen(DriveScreen(message.drives))

    def on_drive_load_failed(self, message: DriveLoadFailed) -> None:
        damaged = message.path if message.damaged else None
        self._open_screen().show_status(message.error, error=True, damaged=damaged)

    # ------------------------------------------------------------------ navigation

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "resume":
            return bool(self.session.drives)
        if action == "setup":
            return self.is_screen_installed(SETUP)
        return True

    def action_browse(self) -> None:
        """Open another log (the current one stays loaded until another one is)."""
        self._open_screen().query_one("#tree").focus()

    def action_resume(self) -> None:
        if self.session.drives:
            self.push_screen(DriveScreen(self.session.drives))

    def action_setup(self) -> None:
        if self.is_screen_installed(SETUP):
            self.push_screen(SETUP)

    def on_run_requested(self, message: RunRequested) -> None:
        self.session.config = message.request.config
        self.session.max_iter = message.request.max_iter
        self.push_screen(RunScreen(message.request))

    # ------------------------------------------------------------------ help and palette

    def action_help(self) -> None:
        if not isinstance(self.screen, HelpScreen):
            self.push_screen(HelpScreen(self.screen))

    def get_system_commands(self, screen: Screen[object]) -> Iterable[SystemCommand]:
        """Every action the keys can do on the screen, then Textual's own (theme, quit, …)."""
        seen: set[str] = set()
        for active in user_bindings(screen):
            binding = active.binding
            if binding.action in seen or not active.enabled or "command_palette" in binding.action:
                continue
            seen.add(binding.action)
            yield SystemCommand(
                binding.description,
                f"{binding.tooltip or binding.description} (key: {self.get_key_display(binding)})",
                partial(self.run_action, binding.action, active.node),
            )
        yield from super().get_system_commands(screen)


def run_app(log: Path | None = None, config: TuningConfig | None = None) -> int:
    """Run the app until the user quits; the exit status for the command line."""
    app = LattuneApp(log, config)
    app.run()
    return app.return_code or 0

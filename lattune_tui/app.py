"""The lattune terminal app: open a drive log, set up a run, watch it tune, export the weights.

The app owns the :class:`~.session.Session` (the open log, the draft config, the
runs) and is its only writer: screens render it and post messages, handled
here, to change it. The screen stack is always the open screen at the bottom,
then the drive summary, then whatever the user went on to (set-up, run,
results, history), so going to a place means popping back to its base and
pushing a fresh screen built from the session.
A log is opened as ``lattune-tui --batch`` opens it: split into segments where it
has gaps or standstills, and, only when the user asks, without its damaged parts.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterable
from datetime import UTC, datetime
from functools import partial
from pathlib import Path
from typing import ClassVar

from textual import work
from textual.app import App, SystemCommand
from textual.binding import Binding, BindingType
from textual.screen import Screen
from textual.worker import get_current_worker

from lattune_core import available_tuners
from lattune_core.campaign import (
    MANIFEST_SUFFIXES,
    CampaignDrive,
    LogEntry,
    expand_logs,
    load_campaign,
)
from lattune_core.components import DEFAULT_COMPONENT
from lattune_core.components.propose import propose
from lattune_core.config import TuningConfig
from lattune_core.errors import DamagedLogError, DriveLogError, LattuneError
from lattune_core.io import load
from lattune_core.io.load import sniff
from lattune_core.io.warmup import warm_import

from .format import display_path, plural
from .history import History, RunRecord
from .messages import (
    BagChosen,
    CampaignChosen,
    CampaignLoaded,
    CampaignRegrouped,
    DraftEdited,
    DraftReset,
    DriveLoaded,
    DriveLoadFailed,
    Exported,
    LogChosen,
    ProposalUndone,
    ResultsReady,
    RunEnded,
    StartFrom,
)
from .recent import RecentFiles
from .remembered import Remembered
from .screens.bag import BagScreen, ImportSettingsChosen
from .screens.confirm import ConfirmScreen
from .screens.drive import DriveScreen
from .screens.export import export_format
from .screens.help import HelpScreen, user_bindings
from .screens.history import HistoryScreen
from .screens.open import OpenScreen
from .screens.results import ResultsScreen
from .screens.run import RunScreen
from .screens.setup import SetupScreen
from .session import Session, campaign_key, single_log
from .terms import in_app_terms
from .warmup import warm_component


class LattuneApp(App[None]):
    """Open → drive summary → set up → run → results → export, all from the keyboard."""

    TITLE = "lattune"
    CSS_PATH = "app.tcss"
    HORIZONTAL_BREAKPOINTS: ClassVar[list[tuple[int, str]]] = [(0, "-narrow"), (110, "-wide")]
    BINDINGS: ClassVar[list[BindingType]] = [
        # Priority: checked before the focused input, which would type the "?" otherwise.
        Binding(
            "question_mark,f1", "help", "Help", key_display="?/F1", id="app.help", priority=True
        ),
        Binding("ctrl+q", "quit", "Quit", show=False, priority=True, id="app.quit"),
    ]

    def __init__(
        self,
        log: Path | None = None,
        config: TuningConfig | None = None,
        *,
        start_dir: Path | None = None,
        recent: RecentFiles | None = None,
        history: History | None = None,
    ) -> None:
        super().__init__()
        self.session = Session(config=config or TuningConfig())
        # a config chosen on the command line stands for the first log: nothing proposed
        self.chosen = config is not None
        self.initial_log = log
        self.start_dir = start_dir or Path.cwd()
        self.recent = recent or RecentFiles()
        self.history = history or History()
        # beside the recent list: a test's own state directory is the app's whole state
        self.remembered = Remembered(self.recent.path.parent)
        self.session.export_format = self.remembered.get("export_format", "json")
        self.planner_ready = threading.Event()  # the fast planner is compiled (or loaded)

    async def on_mount(self) -> None:
        await self.push_screen(OpenScreen(self.start_dir, self.recent.load()))
        # after the first frame: the threads' imports would hold the GIL while it is drawn
        self.call_after_refresh(self._warm_up)
        if self.initial_log is not None:
            self.open_path(self.initial_log)

    def _warm_up(self) -> None:
        """Import the tuners and compile the planner in the background."""
        self._import_tuners()
        self._compile_planner()

    @work(thread=True, exit_on_error=False, group="import")
    def _import_tuners(self) -> None:
        """Importing the tuners (SciPy, FilterPy) takes seconds: done before the set-up needs it."""
        available_tuners()

    @work(thread=True, exit_on_error=False, group="compile")
    def _compile_planner(self) -> None:
        """The import's kernels (2 s after installing), then the default component's (~30 s,
        under 1 s from numba's cache), done at start; another component compiles in its
        first run. The import's first: numba compiles one function at a time, and a bag
        opened behind the planner's compilation waited for all of it (57 s to its drive)."""
        try:
            with contextlib.suppress(Exception):  # a failure shows in the import that needs it
                warm_import()
            warm_component(DEFAULT_COMPONENT)
        finally:  # a failure shows up, with its reason, in the run that needs the planner
            self.planner_ready.set()

    # ------------------------------------------------------------------ the screen stack

    def _back_to(self, kind: type[Screen[object]]) -> bool:
        """Pop screens until one of ``kind`` is on top; False (nothing popped) if none is open."""
        if not any(isinstance(screen, kind) for screen in self.screen_stack):
            return False
        while not isinstance(self.screen, kind):
            self.pop_screen()
        return True

    def _open_screen(self) -> OpenScreen:
        """Back to the open screen at the bottom of the stack, closing everything above."""
        self._back_to(OpenScreen)
        assert isinstance(self.screen, OpenScreen)
        return self.screen

    def _to_drive(self) -> None:
        """The drive summary of the open log on top, and nothing above it."""
        if not self._back_to(DriveScreen):
            session = self.session
            self.push_screen(
                DriveScreen(
                    session.campaign,
                    len(session.runs),
                    session.config.planner,
                    session.config.component,
                )
            )

    def run_in_progress(self) -> bool:
        return any(isinstance(s, RunScreen) and s.running for s in self.screen_stack)

    # ------------------------------------------------------------------ opening a log

    def load(self, path: Path, *, use_intact: bool = False) -> None:
        parts = " (its intact parts)" if use_intact else ""
        self._open_screen().show_status(f"loading {display_path(path)}{parts} …")
        self._load_in_background(path, use_intact)

    @work(thread=True, exit_on_error=False, exclusive=True, group="load")
    def _load_in_background(self, path: Path, use_intact: bool) -> None:
        """A big recording takes a while to scan; the UI stays live meanwhile."""
        message: DriveLoaded | DriveLoadFailed | BagChosen
        try:
            if sniff(path) == "ros2":  # the user sees its topics and roles first
                message = BagChosen(path)
            else:
                settings = self.session.config.import_settings  # its size limits
                drives = tuple(load(path, settings=settings, use_intact=use_intact))
                message = DriveLoaded(path, drives)
        except DamagedLogError as exc:  # the app offers its own key for the intact parts
            message = DriveLoadFailed(path, exc.damage, damaged=True)
        except DriveLogError as exc:
            message = DriveLoadFailed(path, str(exc))
        except Exception as exc:  # a bad file must never take the app down
            message = DriveLoadFailed(path, f"{path}: cannot load: {exc!r}")
        if not get_current_worker().is_cancelled:  # a newer choice replaced this one
            self.post_message(message)

    def on_log_chosen(self, message: LogChosen) -> None:
        self.open_path(message.path, use_intact=message.use_intact)

    def open_path(self, path: Path, *, use_intact: bool = False) -> None:
        """A log, or a campaign from a directory of logs or a manifest."""
        if path.is_dir() or path.suffix.lower() in MANIFEST_SUFFIXES:
            self.load_campaign((path,))
        else:
            self.load(path, use_intact=use_intact)

    def on_campaign_chosen(self, message: CampaignChosen) -> None:
        self.load_campaign(message.paths, message.entries)

    def load_campaign(self, paths: tuple[Path, ...], entries: tuple[LogEntry, ...] = ()) -> None:
        """Several logs (files, a directory of logs, a manifest) read as one campaign;
        ``entries``: the logs with their roles and groups, as chosen in the app."""
        what = display_path(paths[0]) if len(paths) == 1 else plural(len(paths), "log")
        self._open_screen().show_status(f"loading {what} …")
        self._load_campaign_in_background(paths, entries)

    @work(thread=True, exit_on_error=False, exclusive=True, group="load")
    def _load_campaign_in_background(
        self, paths: tuple[Path, ...], chosen: tuple[LogEntry, ...]
    ) -> None:
        settings = self.session.config.import_settings
        source = paths[0] if len(paths) == 1 else paths[0].parent
        message: CampaignLoaded | DriveLoadFailed
        try:
            entries = list(chosen) or expand_logs(list(paths))
            drives = load_campaign(entries, load=lambda p: load(p, settings=settings))
            message = CampaignLoaded(source, tuple(drives))
        except LattuneError as exc:  # a bad log, a manifest naming a missing file, …
            message = DriveLoadFailed(source, str(exc))
        except Exception as exc:  # a bad file must never take the app down
            message = DriveLoadFailed(source, f"{source}: cannot load: {exc!r}")
        if not get_current_worker().is_cancelled:
            self.post_message(message)

    def on_drive_loaded(self, message: DriveLoaded) -> None:
        self._opened(message.path, single_log(message.path, message.drives))

    def on_campaign_loaded(self, message: CampaignLoaded) -> None:
        self._opened(message.source, message.drives)

    def _opened(self, path: Path, campaign: tuple[CampaignDrive, ...]) -> None:
        """A log or campaign is read: the session holds it, its summary is shown."""
        session = self.session
        sha256 = campaign_key(campaign)
        runs = self.history.load(sha256) if sha256 else []
        chosen, self.chosen = self.chosen and session.log is None, False
        drives = [d.drive for d in campaign]
        proposal = None if chosen else propose(drives, path, session.config.component)
        session.open(path, campaign, sha256, runs, proposal)
        screen = self._open_screen()
        screen.show_status("")
        screen.clear_marks()
        screen.set_recent(self.recent.add(path))
        config = self.session.config
        self.push_screen(DriveScreen(campaign, len(runs), config.planner, config.component))
        if session.problems:
            self.notify(
                f"The set-up's last edit is not valid ({session.problems[0]}); "
                "its last valid settings are used.",
                title="Set-up",
                severity="warning",
            )

    def on_campaign_regrouped(self, message: CampaignRegrouped) -> None:
        """Roles or groups changed on the drive summary: the session's campaign, the runs
        kept under its key, which the summary counts, and J at the draft's start weights."""
        sha256 = campaign_key(message.campaign)
        runs = self.history.load(sha256) if sha256 else []
        self.session.regroup(message.campaign, sha256, runs)
        if isinstance(self.screen, DriveScreen):
            self.screen.regrouped(len(runs), self.session.config)

    def on_bag_chosen(self, message: BagChosen) -> None:
        self._open_screen().show_status("")
        self.push_screen(BagScreen(message.path, self.session.config.import_settings))

    def on_import_settings_chosen(self, message: ImportSettingsChosen) -> None:
        """The bag screen's choice is part of the draft, saved with the config like the rest."""
        self.session.choose_import(message.settings)

    def on_drive_load_failed(self, message: DriveLoadFailed) -> None:
        damaged = message.path if message.damaged else None
        self._open_screen().show_status(in_app_terms(message.error), error=True, damaged=damaged)

    # ------------------------------------------------------------------ the session's changes

    def on_draft_edited(self, message: DraftEdited) -> None:
        self.session.edit(message.config, message.problems, message.folds)

    def on_proposal_undone(self, message: ProposalUndone) -> None:
        self.session.undo_proposal(message.part)

    def on_draft_reset(self, message: DraftReset) -> None:
        self.session.reset(message.config)

    def on_run_requested(self) -> None:
        try:
            request = self.session.request()
        except ValueError as exc:
            self.notify(str(exc), title="Cannot run yet", severity="error")
            return
        config = request.config  # the warm-up at start compiled the default component's default
        warmed = config.component == DEFAULT_COMPONENT
        warmed = warmed and config.backend == config.spec.default_backend
        ready = self.planner_ready if warmed else None
        self.push_screen(RunScreen(request, ready))

    def on_run_ended(self, message: RunEnded) -> None:
        session, result = self.session, message.result
        record = RunRecord.of(
            result,
            message.request,
            log=str(session.log),
            sha256=session.sha256 or "",
            number=session.next_number(),
            started=datetime.now(UTC),
        )
        session.add_run(record, result)
        note = (
            self.history.add(record)
            if session.sha256
            else "run not kept in the history: the log has no SHA-256"
        )
        if note is not None:
            self.notify(note, title="History", severity="warning")

    def on_results_ready(self, message: ResultsReady) -> None:
        self.switch_screen(
            ResultsScreen(
                message.result,
                message.request,
                message.sections,
                self.session.export_folder,
                self.session.export_format,
            )
        )

    def on_exported(self, message: Exported) -> None:
        fmt = export_format(message.path, message.result.component)
        self.session.exported(message.path, message.result, fmt)
        self.remembered.set("export_format", fmt)

    def on_start_from(self, message: StartFrom) -> None:
        taken, kept = self.session.start_from(message.record)
        note = f"; outside the bounds, so not taken: {', '.join(kept)}" if kept else ""
        self.notify(
            f"the set-up starts from run {message.record.number}: {', '.join(taken)}{note}",
            title="Start from a run",
        )
        self.action_setup()

    # ------------------------------------------------------------------ navigation

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in ("resume", "setup", "history"):
            return bool(self.session.drives)
        return True

    def action_browse(self) -> None:
        """Open another log (the current one stays loaded until another one is)."""
        self._open_screen().query_one("#tree").focus()

    def action_resume(self) -> None:
        if self.session.drives:
            self._to_drive()

    def action_setup(self) -> None:
        if self.session.drives:
            self._to_drive()
            self.push_screen(SetupScreen(self.session))

    def action_history(self) -> None:
        if self.session.drives and not isinstance(self.screen, HistoryScreen):
            self.push_screen(HistoryScreen(self.session))

    async def action_quit(self) -> None:
        """Ask first when quitting would lose a run in progress or a result not exported."""
        losing = []
        if self.run_in_progress():
            losing.append("a run is in progress")
        if self.session.unexported:
            n = self.session.unexported
            losing.append(f"{plural(n, 'result')} not exported (kept in the history)")
        if not losing:
            self.exit()
            return
        if isinstance(self.screen, ConfirmScreen):
            return
        self.push_screen(
            ConfirmScreen("Quit?", f"{'; '.join(losing).capitalize()}. Quit anyway?"),
            lambda yes: self.exit() if yes else None,
        )

    # ------------------------------------------------------------------ help and palette

    def action_help(self) -> None:
        if isinstance(self.screen, HelpScreen):
            self.screen.dismiss()
        else:
            self.push_screen(HelpScreen(self.screen))

    def get_system_commands(self, screen: Screen[object]) -> Iterable[SystemCommand]:
        """Every action the keys can do on the screen, then Textual's own (theme, …), once each."""
        seen: set[str] = set()
        for active in user_bindings(screen):
            binding = active.binding
            if binding.action in seen or not active.enabled or "command_palette" in binding.action:
                continue
            seen.add(binding.action)
            seen.add(binding.description)
            yield SystemCommand(
                binding.description,
                f"{binding.tooltip or binding.description} (key: {self.get_key_display(binding)})",
                partial(self.run_action, binding.action, active.node),
            )
        for command in super().get_system_commands(screen):
            if command.title not in seen:
                yield command


def run_app(log: Path | None = None, config: TuningConfig | None = None) -> int:
    """Run the app until the user quits; the exit status for the command line."""
    app = LattuneApp(log, config)
    app.run()
    return app.return_code or 0

"""A ROS 2 bag before it is imported: its topics, the roles detected, and the user's choice.

A bag holds many topics; which one is the ego pose and which the reference is
detected by message type, but the user sees the candidates (with their types
and message counts) and can change them, or name a reference CSV, before the
import runs. The import runs in a worker with a progress bar, so a long bag
never freezes the screen; a refusal is shown here, in place.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from rich.cells import cell_len
from rich.console import Console, ConsoleOptions, RenderResult
from rich.measure import Measurement
from rich.text import Text
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Grid, VerticalScroll
from textual.message import Message
from textual.screen import Screen
from textual.widgets import DataTable, Header, Input, Label, ProgressBar, Select, Static
from textual.worker import get_current_worker

from lattune_core import DriveLog
from lattune_core.errors import DriveLogError
from lattune_core.io import ImportSettings, LogInfo, inspect, load
from lattune_core.io.import_settings import ROLE_TYPES

from ..format import display_path, titled_path
from ..messages import DriveLoaded, DriveLoadFailed
from ..terms import in_app_terms
from ..widgets.field import Field
from ..widgets.footer import Footer
from .styled_once import StyledOnce

NONE = ""  # the Select value for "no topic" (detection then finds none)


@dataclass
class ImportSettingsChosen(Message):
    """The user chose how to import ``path``; the import starts with these settings."""

    path: Path
    settings: ImportSettings


CSV_LABEL = "reference CSV"
# the counts first: a long type name must not push them off an 80-column screen
TOPIC_COLUMNS = ("messages", "topic", "type")
# the import's refusals name the command line's options; this screen has a field for each
SCREEN_TERMS = {
    "with --reference FILE.csv": f"in the {CSV_LABEL!r} field above",
    "with --pose-topic T": "in the 'pose' list above",
    "with --reference-topic T": "in the 'reference' list above",
    "with [import] steering_topic T": "in the 'steering' list above",
}


def in_screen_terms(problem: str) -> str:
    """An import refusal as this screen would say it: its fields instead of CLI options."""
    for option, field in SCREEN_TERMS.items():
        problem = problem.replace(option, field)
    return in_app_terms(problem)


@dataclass(frozen=True)
class FittedLabel:
    """A label drawn whole where it fits, else in its short form (wrapped if even that
    is too wide)."""

    whole: str
    short: str

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        yield Text(self.whole if cell_len(self.whole) <= options.max_width else self.short)

    def __rich_measure__(self, console: Console, options: ConsoleOptions) -> Measurement:
        return Measurement(min(cell_len(self.short), options.max_width), cell_len(self.whole))


class TopicLabel(str):
    """A topic as a role's list shows it, sized to the room it is drawn in.

    ``/odom  (nav_msgs/msg/Odometry, 301)`` where that fits; else with the type's message
    name alone, ``(Trajectory, 151)``, which the topics table above gives whole; else that,
    wrapped under the topic. The whole label was cut at the list's right edge at 80
    columns (``/planning/scenario_planning/trajectory  (autoware_planning_msgs/msg/Traj``).
    A string (the whole label), so that the list's type-to-search finds it; Textual draws
    it through :meth:`visualize`.
    """

    topic: str
    kind: str
    count: int

    def __new__(cls, topic: str, kind: str, count: int) -> TopicLabel:
        label = super().__new__(cls, f"{topic}  ({kind}, {count})")
        label.topic, label.kind, label.count = topic, kind, count
        return label

    def visualize(self) -> FittedLabel:
        """The label fitted to its room (Textual's protocol for a prompt's drawing)."""
        name = self.kind.rpartition("/")[2]
        return FittedLabel(str(self), f"{self.topic}  ({name}, {self.count})")


def role_options(info: LogInfo, role: str) -> list[tuple[TopicLabel, str]]:
    """(label, topic) of the topics whose type suits ``role``, preferred types first."""
    ranks = ROLE_TYPES[role]
    fitting = sorted((t for t in info.topics if t.type in ranks), key=lambda t: ranks[t.type])
    return [(TopicLabel(t.topic, t.type, t.count), t.topic) for t in fitting]


class BagScreen(StyledOnce, Screen[None]):
    """The topics of a ROS 2 bag and the import's roles and rate, then the import."""

    @dataclass
    class Inspected(Message):
        """The bag's topics and detected roles (``info``), or why they cannot be read."""

        info: LogInfo | None
        error: str | None

    # a row per field (a topic's label is sized to fit: TopicLabel), so at 80×24 the
    # topics, every field and a refusal fit at once
    DEFAULT_CSS = """
    BagScreen #bag-topics { height: auto; max-height: 11; border: round $primary; }
    BagScreen #bag-roles {
        grid-size: 2; grid-columns: 15 1fr; grid-rows: auto; grid-gutter: 0 1;
        height: auto; margin: 1 1;
    }
    BagScreen #bag-roles .form-label { width: 15; }
    BagScreen #bag-status { height: auto; margin: 0 1; }
    """

    HELP = """\
A ROS 2 bag: its topics with their message types and counts, and the topics
chosen for each role of the import, detected by message type.

- **pose**: the ego's Odometry (or PoseStamped) topic;
- **reference**: the reference path (Path or Autoware Trajectory), or a **CSV**
  file of x,y map points instead;
- **steering**: a SteeringReport, used only for curvature from steering;
- **rate**: the planner's cycle in Hz the poses are resampled to.

Press **Ctrl+R** to import with these choices; a refusal is shown below. The
drive summary follows, with max |d|, so a wrong reference shows before tuning.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+r", "import", "Import", id="bag.import"),
        Binding("escape", "app.pop_screen", "Back", id="bag.back"),
    ]

    def __init__(self, path: Path, settings: ImportSettings | None = None) -> None:
        super().__init__()
        self.path = path
        self.settings = settings or ImportSettings()
        self.info: LogInfo | None = None

    def compose(self) -> ComposeResult:
        yield Header()
        with VerticalScroll(id="bag"):
            topics: DataTable[str | Text] = DataTable(id="bag-topics", cursor_type="row")
            topics.border_title = "Topics"
            yield topics
            with Grid(id="bag-roles", classes="form-grid"):
                for role in ROLE_TYPES:
                    yield Label(role, classes="form-label")
                    yield Select[str](
                        [], id=f"bag-{role}", prompt="(none)", allow_blank=True, compact=True
                    )
                yield Label(CSV_LABEL, classes="form-label")
                yield Field(
                    self.settings.reference_csv,
                    id="bag-csv",
                    placeholder="x,y file",
                    compact=True,
                )
                yield Label("rate [Hz]", classes="form-label", markup=False)
                yield Field(repr(self.settings.rate_hz), id="bag-rate", type="number", compact=True)
            yield Static(id="bag-status", markup=False)
            yield ProgressBar(id="bag-progress", total=1.0, show_eta=False)
        yield Footer()

    def on_mount(self) -> None:
        self.sub_title = titled_path(self.path, self.app.size.width)
        self.query_one("#bag-topics", DataTable).add_columns(*TOPIC_COLUMNS)
        self.query_one("#bag-progress").display = False
        self.show_status(f"reading the topics of {display_path(self.path)} …")
        self._inspect()

    @work(thread=True, exit_on_error=False, exclusive=True, group="bag-inspect")
    def _inspect(self) -> None:
        try:
            message = self.Inspected(inspect(self.path, self.settings), None)
        except DriveLogError as exc:
            message = self.Inspected(None, str(exc))
        self.post_message(message)

    def on_bag_screen_inspected(self, message: Inspected) -> None:
        if message.info is None:
            self.show_status(message.error or "", error=True)
            return
        self.info = info = message.info
        table = self.query_one("#bag-topics", DataTable)
        table.border_subtitle = (
            "counts from the file's summary" if info.counted == "summary" else "counted in the file"
        )
        rows = [(Text(str(t.count), justify="right"), t.topic, t.type) for t in info.topics]
        # Columns as wide as their cells from the start. DataTable widens auto-width
        # columns on its idle without redrawing its cached heading, so a screen drawn in
        # between kept the heading at its old widths over the widened rows (seen twice
        # in the suite's snapshots).
        table.clear(columns=True)
        widths = [
            max(cell_len(str(cell)) for cell in (label, *(r[index] for r in rows)))
            for index, label in enumerate(TOPIC_COLUMNS)
        ]
        # at 80 columns an Autoware trajectory's topic and type do not fit side by side
        # (the type was cut to autoware_planning_msgs/msg/): then each type goes under
        # its topic; each cell has a space either side, the table a border and a bar
        stacked = sum(widths) + 2 * len(widths) + 4 > self.size.width
        if stacked:
            labels, widths = ("messages", "topic / type"), [widths[0], max(widths[1:])]
            rows = [(count, Text(f"{topic}\n{kind}")) for count, topic, kind in rows]
        else:
            labels = TOPIC_COLUMNS
        for label, width in zip(labels, widths, strict=True):
            table.add_column(label, width=width)
        for row, topic in zip(rows, (t.topic for t in info.topics), strict=True):
            table.add_row(*row, key=topic, height=2 if stacked else 1)
        for role in ROLE_TYPES:
            select = self.query_one(f"#bag-{role}", Select)
            select.set_options(role_options(info, role))
            chosen = info.roles.get(role)
            if chosen:
                select.value = chosen
        self.show_status("\n".join(map(in_screen_terms, info.problems)), error=bool(info.problems))

    def show_status(self, text: str, *, error: bool = False) -> None:
        status = self.query_one("#bag-status", Static)
        status.update(Text(text))  # a message, not markup: a path or hint may hold [brackets]
        status.set_class(error, "-error")
        status.display = bool(text)

    def chosen_settings(self) -> ImportSettings:
        """The settings with the screen's choices: topics, CSV, rate (ValueError if invalid).

        A topic left as detected stays "detect" (``""``) in the settings, so the next
        bag, whose topics may have other names, is detected afresh; only a choice
        the user made (or the config named) is kept as a topic name.
        """
        values = {}
        detected = self.info.roles if self.info is not None else {}
        for role in ROLE_TYPES:
            value = self.query_one(f"#bag-{role}", Select).value
            topic = value if isinstance(value, str) else NONE
            if not getattr(self.settings, f"{role}_topic") and topic == detected.get(role):
                topic = NONE
            values[f"{role}_topic"] = topic
        csv = self.query_one("#bag-csv", Input).value.strip()
        if csv:
            values["reference_csv"], values["reference_topic"] = csv, NONE
        else:
            values["reference_csv"] = NONE
        rate = self.query_one("#bag-rate", Input).value.strip()
        try:
            values["rate_hz"] = float(rate)
        except ValueError:
            raise ValueError(f"rate: {rate!r} is not a number of Hz") from None
        return dataclasses.replace(self.settings, **values)

    def action_import(self) -> None:
        try:
            settings = self.chosen_settings()
        except ValueError as exc:
            self.show_status(str(exc), error=True)
            return
        self.settings = settings
        self.post_message(ImportSettingsChosen(self.path, settings))
        self.show_status(f"importing {display_path(self.path)} …")
        bar = self.query_one("#bag-progress", ProgressBar)
        bar.update(progress=0.0)
        bar.display = True
        self._import(settings)

    @work(thread=True, exit_on_error=False, exclusive=True, group="bag-import")
    def _import(self, settings: ImportSettings) -> None:
        worker = get_current_worker()
        bar = self.query_one("#bag-progress", ProgressBar)
        last = [0.0]

        def progress(fraction: float) -> None:
            if fraction - last[0] >= 0.01 or fraction >= 1.0:
                last[0] = fraction
                self.app.call_from_thread(bar.update, progress=fraction)

        try:
            drives: tuple[DriveLog, ...] = tuple(
                load(self.path, settings=settings, progress=progress)
            )
            message: DriveLoaded | DriveLoadFailed = DriveLoaded(self.path, drives)
        except DriveLogError as exc:
            message = DriveLoadFailed(self.path, str(exc))
        except Exception as exc:  # a bad bag must never take the app down
            message = DriveLoadFailed(self.path, f"{self.path}: cannot import: {exc!r}")
        if not worker.is_cancelled:
            self.post_message(message)

    def on_drive_load_failed(self, message: DriveLoadFailed) -> None:
        """A refusal is shown here, in place, and the choices stay to be changed."""
        self.query_one("#bag-progress").display = False
        self.show_status(in_screen_terms(message.error), error=True)
        message.stop()

    def on_drive_loaded(self, message: DriveLoaded) -> None:
        self.query_one("#bag-progress").display = False
        self.show_status("")

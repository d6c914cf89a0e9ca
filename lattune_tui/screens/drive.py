"""What was loaded: a summary of the drive log and its recorded d and κ, before setting up a run.

A campaign of several logs is a table of its drives instead (duration, samples,
speed range, max |d|, role, group), and the plots show the drive under the cursor.

Seeing the duration, the sample interval and the curves first catches the wrong
file or a broken recording before any tuning time is spent on it. A log the
loader had to split (at gaps or standstills) is summed over its segments, and
the loader's notes say where it was cut and what was left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from rich.table import Table
from rich.text import Text
from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Container, Horizontal, VerticalScroll
from textual.screen import Screen
from textual.widgets import DataTable, Header, Static
from textual.worker import get_current_worker

from lattune_core import DriveLog
from lattune_core.campaign import CampaignDrive
from lattune_core.components import DEFAULT_COMPONENT, get_component
from lattune_core.config import TuningConfig

from ..format import Wrapped, display_path, number, plural, titled_path
from ..messages import CampaignRegrouped
from ..metadata import KeyValues
from ..roles import OTHER_ROLE, change_words, changed, start_cost
from ..series import drive_series
from ..widgets.footer import Footer
from ..widgets.group_field import GroupField, asking
from ..widgets.plot import Plot
from .styled_once import StyledOnce


def drive_summary(drives: Sequence[DriveLog]) -> list[tuple[str, str]]:
    """The facts about a drive that tell whether it is the one to tune on, over all its segments.

    The intervals are those within segments: a gap the loader cut out is not a sample interval.
    """
    dt = np.concatenate([drive.dt for drive in drives])
    interval = f"{number(float(np.mean(dt)), 3)} s"
    if np.ptp(dt) > 1e-6 * float(np.mean(dt)):
        interval += f" ({number(float(dt.min()), 3)}…{number(float(dt.max()), 3)})"
    # Segments keep the loader's reference objects, so one path used by two is counted once.
    paths = {id(ref): ref for drive in drives for ref in drive.references}
    lengths = [ref.length for ref in paths.values()]
    reference = f"{number(lengths[0], 5)} m"
    if len(lengths) > 1:
        reference = f"{len(lengths)} paths, {number(min(lengths), 5)}…{number(max(lengths), 5)} m"
    v = np.concatenate([drive.v for drive in drives])
    d = np.concatenate([drive.d for drive in drives])
    kappa = np.concatenate([drive.kappa for drive in drives])
    v_lo, v_hi = float(v.min()), float(v.max())
    segments = [("segments", str(len(drives)))] if len(drives) > 1 else []
    # An imported bag's poses include those left out (beyond the reference's ends):
    # the farthest of them says whether the reference is the right one.
    imported = [
        float(d.metadata["import_farthest_m"]) for d in drives if "import_farthest_m" in d.metadata
    ]
    farthest = (
        [("farthest pose", f"{number(max(imported), 3)} m from the reference")] if imported else []
    )
    return [
        ("file", display_path(drives[0].source or "")),
        *segments,
        ("duration", f"{number(sum(drive.duration_s for drive in drives), 4)} s"),
        ("samples", str(sum(drive.n_samples for drive in drives))),
        ("interval", interval),
        (
            "speed",
            f"{number(v_lo, 3)}…{number(v_hi, 3)} m/s ({v_lo * 3.6:.0f}…{v_hi * 3.6:.0f} km/h)",
        ),
        ("max |d|", f"{number(float(np.abs(d).max()), 3)} m"),
        *farthest,
        ("max |κ|", f"{number(float(np.abs(kappa).max()), 3)} 1/m"),
        ("reference", reference),
    ]


def drive_name(drive: CampaignDrive) -> str:
    """The log's file name, and the segment's number when the log was split."""
    return Path(drive.path).name + (f" #{drive.segment + 1}" if drive.segment else "")


def drive_rows(campaign: Sequence[CampaignDrive]) -> list[tuple[str, ...]]:
    """One row per drive of a campaign: what tells the drives apart, and what each is for."""
    rows = []
    for d in campaign:
        drive = d.drive
        group = "" if d.group == d.path else d.group  # by default a log is its own group
        rows.append(
            (
                drive_name(d),
                f"{number(drive.duration_s, 4)} s",
                str(drive.n_samples),
                f"{number(float(drive.v.min()), 3)}…{number(float(drive.v.max()), 3)}",
                number(float(np.abs(drive.d).max()), 3),
                d.role,
                group,
            )
        )
    return rows


DRIVE_COLUMNS = ("drive", "duration", "samples", "speed m/s", "max |d| m", "role", "group")
TEXT_COLUMNS = ("drive", "role", "group")


def campaign_summary(campaign: Sequence[CampaignDrive]) -> str:
    """One line: how many logs and drives, how long, how many for validation."""
    logs = len({d.path for d in campaign})
    validation = [d for d in campaign if d.role == "validation"]
    total = sum(d.drive.duration_s for d in campaign)
    line = f"{plural(logs, 'log')}, {plural(len(campaign), 'drive')}, {number(total, 4)} s"
    if validation:
        line += f"; {len(validation)} for validation (scored after the run, never tuned on)"
    return line


def drive_notes(drives: Sequence[DriveLog], *, named: bool = False) -> list[str]:
    """The loader's notes, each once (every segment repeats those about the whole file).

    Without the file's path that starts each of them: the screen names the file already;
    ``named`` (a campaign of several logs): with the file's name instead.
    """
    return list(
        dict.fromkeys(
            (f"{Path(drive.source or '').name}: " if named else "")
            + note.removeprefix(f"{drive.source}: ")
            for drive in drives
            for note in drive.notes
        )
    )


class DriveScreen(StyledOnce, Screen[None]):
    """The loaded drive log at a glance."""

    HELP = """\
The drive log you opened: its length, sampling and ranges, the recording's
metadata, and the recorded lateral offset **d** and curvature **κ** over time.

A log with gaps (the sensors dropped out) or standstills is split into
*segments*: the figures are totals over them, the notes say where the log was
cut, and the plots break where a stretch was left out. A run tunes on all of them.

A *campaign* (several logs) is a table of its drives: duration, samples, speed
range, max |d|, its role (*train*: tuned on; *validation*: only scored after the
run) and its group; the plots show the drive under the cursor (arrow keys). **v**
makes the highlighted drive's log a validation log or a training one again, **g** names
its group (type it, Enter; blank: its own): said below the table with J at the start
weights on the training and validation drives, as the next run counts them.

Press **s** (or Enter) to set up the tuning run, **h** for the runs kept for this
log, **o** (or Escape) to open another log.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("s,enter", "app.setup", "Set up", id="drive.setup"),
        Binding("h", "app.history", "History", id="drive.history"),
        Binding("o", "app.browse", "Open log", id="drive.open"),
        Binding("v", "toggle_role", "Role", tooltip="train or validation", id="drive.role"),
        Binding("g", "edit_group", "Group", id="drive.group"),
        Binding("escape", "back", "Back", show=False, id="drive.back"),
    ]

    def __init__(
        self,
        campaign: Sequence[CampaignDrive],
        kept_runs: int = 0,
        planner: Any = None,
        component: str = DEFAULT_COMPONENT,
    ) -> None:
        super().__init__()
        self.campaign = tuple(campaign)
        self.change = ""  # what the last change of a role or group made of its log
        # J at the start weights as last said, with the roles and draft it was for: a
        # group changes only the folds, so its change says that J again
        self.costed: tuple[tuple[str, ...], dict, str] | None = None
        # where the recording goes beyond what the component's bounds allow (in the notes)
        self.outside = get_component(component).envelope_warnings(
            [d.drive for d in self.campaign], planner
        )
        self.drives = tuple(d.drive for d in self.campaign)
        self.kept_runs = kept_runs  # runs of this log in the history
        self.many = len({d.path for d in self.campaign}) > 1

    def compose(self) -> ComposeResult:
        yield Header()
        if self.many:
            yield Static(id="campaign-summary")
            yield DataTable(cursor_type="row", zebra_stripes=True, id="drives")
            yield GroupField("drive-group")
            yield Static(id="campaign-change", markup=False)
        with Horizontal(id="drive-top"):
            summary = Static(id="summary")
            summary.border_title = "Drive"
            yield summary
            with VerticalScroll(id="metadata") as metadata:
                metadata.border_title = "Metadata"
                yield Static(id="metadata-text")
        with VerticalScroll(id="drive-notes"):
            yield Static(id="drive-notes-text", markup=False)
        with Container(classes="plots"):
            yield Plot("d [m]", x_unit="s", id="plot-d")
            yield Plot("κ [1/m]", x_unit="s", id="plot-kappa")
        yield Footer()

    def on_mount(self) -> None:
        if self.many:
            self._show_campaign()
        else:
            self._show_log()

    def _show_campaign(self) -> None:
        self.query_one("#drive-top").display = False
        self.query_one("#campaign-change").display = False
        self.sub_title = f"Campaign · {plural(len(self.campaign), 'drive')}"
        self._summary_line()
        table = self.query_one("#drives", DataTable)
        for name in DRIVE_COLUMNS:
            table.add_column(Text(name, justify="left" if name in TEXT_COLUMNS else "right"))
        self._fill()
        notes = drive_notes(self.drives, named=True) + [f"⚠ {w}" for w in self.outside]
        self.query_one("#drive-notes-text", Static).update("\n".join(f"• {n}" for n in notes))
        self.query_one("#drive-notes").display = bool(notes)
        table.focus()
        self._plot(0)

    def _summary_line(self) -> None:
        line = campaign_summary(self.campaign)
        if self.kept_runs:
            line += f" · {plural(self.kept_runs, 'run')} kept (h shows them)"
        self.query_one("#campaign-summary", Static).update(line)

    def _fill(self) -> None:
        """The table's rows, the cursor kept where it was."""
        table = self.query_one("#drives", DataTable)
        cursor = table.cursor_row
        table.clear()
        for row in drive_rows(self.campaign):
            table.add_row(
                *(
                    Text(c, justify="left" if n in TEXT_COLUMNS else "right")
                    for n, c in zip(DRIVE_COLUMNS, row, strict=True)
                )
            )
        table.move_cursor(row=cursor)

    def regrouped(self, runs: int, config: TuningConfig) -> None:
        """The session holds the changed campaign: ``runs`` kept under its key (its roles
        are part of it), J at the start weights of the draft ``config`` computed next."""
        self.kept_runs = runs
        self._summary_line()
        roles, draft = tuple(d.role for d in self.campaign), config.to_dict()
        if self.costed is not None and self.costed[:2] == (roles, draft):
            self._said(f"{self.change}; {self.costed[2]}")
            return
        self._said(f"{self.change}; J at the start weights …")
        self._cost(self.campaign, config, self.change)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        """Roles and groups are a campaign's, changed from its table (not while a group
        is typed)."""
        if action in ("toggle_role", "edit_group"):
            return self.many and not self.query_one(GroupField).is_open
        return True

    def action_toggle_role(self) -> None:
        index = self.query_one("#drives", DataTable).cursor_row
        role = OTHER_ROLE[self.campaign[index].role]
        campaign = changed(self.campaign, index, role=role)
        if not any(d.role == "train" for d in campaign):
            self._said("a campaign needs a training log: this is its last", error=True)
            return
        self._regroup(campaign, index)

    def action_edit_group(self) -> None:
        drive = self.campaign[self.query_one("#drives", DataTable).cursor_row]
        self.query_one(GroupField).ask("" if drive.group == drive.path else drive.group)
        self.refresh_bindings()
        self._said(asking(Path(drive.path).name))

    @on(GroupField.Given)
    def _group_given(self, event: GroupField.Given) -> None:
        event.stop()
        index = self.query_one("#drives", DataTable).cursor_row
        self._close_group()
        self._regroup(changed(self.campaign, index, group=event.group), index)

    def _close_group(self) -> None:
        self.query_one(GroupField).close()
        self.query_one("#drives", DataTable).focus()
        self.refresh_bindings()

    def action_back(self) -> None:
        """Escape drops the group being typed; else back to the file browser."""
        if self.many and self.query_one(GroupField).is_open:
            self._close_group()
            self._said("")
            return
        self.app.action_browse()

    def _regroup(self, campaign: tuple[CampaignDrive, ...], index: int) -> None:
        """The campaign with a listing's new role or group: the table's, the session's
        (the app's, which calls :meth:`regrouped`), said with J as the next run counts it."""
        self.campaign, self.change = campaign, change_words(campaign, index)
        self._summary_line()
        self._fill()
        self._said(self.change)
        self.post_message(CampaignRegrouped(campaign))

    @work(thread=True, exclusive=True, exit_on_error=False, group="drive-cost")
    def _cost(self, campaign: tuple[CampaignDrive, ...], config: TuningConfig, said: str) -> None:
        try:
            cost = start_cost(campaign, config)
        except Exception as exc:  # a drive the draft cannot run: said, the change kept
            cost = f"J not computed: {exc}"
        else:
            self.costed = (tuple(d.role for d in campaign), config.to_dict(), cost)
        if not get_current_worker().is_cancelled:
            self.app.call_from_thread(self._said, f"{said}; {cost}")

    def _said(self, text: str, *, error: bool = False) -> None:
        change = self.query_one("#campaign-change", Static)
        change.update(text)
        change.set_class(error, "-error")
        change.display = bool(text)

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        self._plot(event.cursor_row)

    def on_data_table_row_selected(self) -> None:
        """Enter on the table sets up the run, as it does on a single log's summary."""
        self.app.action_setup()

    def _plot(self, index: int) -> None:
        """d and κ of one drive of the campaign (a single log: of all its segments)."""
        drives = (self.drives[index],) if self.many else self.drives
        d, kappa = drive_series(drives)
        plot_d = self.query_one("#plot-d", Plot)
        if self.many:
            plot_d.title = f"d [m] · {drive_name(self.campaign[index])}"
        plot_d.set_series(d)
        self.query_one("#plot-kappa", Plot).set_series(kappa)

    def _show_log(self) -> None:
        drives = self.drives
        drive = drives[0]
        self.sub_title = titled_path(drive.source or "", self.app.size.width)
        table = Table.grid(padding=(0, 1))
        table.add_column(style="bold", no_wrap=True)
        table.add_column(overflow="fold")  # a long path is broken at its slashes, not cut
        for label, value in drive_summary(drives):
            table.add_row(label, Wrapped(value) if label == "file" else value)
        if self.kept_runs:
            table.add_row("history", f"{plural(self.kept_runs, 'run')} kept (h shows them)")
        self.query_one("#summary", Static).update(table)
        notes = drive_notes(drives) + [f"⚠ {w}" for w in self.outside]
        self.query_one("#drive-notes-text", Static).update("\n".join(f"• {n}" for n in notes))
        self.query_one("#drive-notes").display = bool(notes)
        metadata = KeyValues(drive.metadata) if drive.metadata else "(none)"
        self.query_one("#metadata-text", Static).update(metadata)
        self._plot(0)

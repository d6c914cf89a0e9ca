"""What was loaded: a summary of the drive log and its recorded d and κ, before setting up a run.

Seeing the duration, the sample interval and the curves first catches the wrong
file or a broken recording before any tuning time is spent on it.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Container, Horizontal, VerticalScroll
from textual.screen import Screen
from textual.widgets import Footer, Header, Static

from lattune_core import DriveLog

from ..format import display_path, number
from ..series import drive_series
from ..widgets.plot import Plot


def drive_summary(drive: DriveLog) -> list[tuple[str, str]]:
    """The facts about a drive that tell whether it is the one to tune on."""
    dt = drive.dt
    interval = f"{number(float(np.mean(dt)), 3)} s"
    if np.ptp(dt) > 1e-6 * float(np.mean(dt)):
        interval += f" ({number(float(dt.min()), 3)}…{number(float(dt.max()), 3)})"
    lengths = [ref.length for ref in drive.references]
    reference = f"{number(lengths[0], 5)} m"
    if len(lengths) > 1:
        reference = f"{len(lengths)} paths, {number(min(lengths), 5)}…{number(max(lengths), 5)} m"
    v_lo, v_hi = float(drive.v.min()), float(drive.v.max())
    return [
        ("file", display_path(drive.source or "")),
        ("duration", f"{number(drive.duration_s, 4)} s"),
        ("samples", str(drive.n_samples)),
        ("interval", interval),
        (
            "speed",
            f"{number(v_lo, 3)}…{number(v_hi, 3)} m/s ({v_lo * 3.6:.0f}…{v_hi * 3.6:.0f} km/h)",
        ),
        ("max |d|", f"{number(float(np.abs(drive.d).max()), 3)} m"),
        ("max |κ|", f"{number(float(np.abs(drive.kappa).max()), 3)} 1/m"),
        ("reference", reference),
    ]


class DriveScreen(Screen[None]):
    """The loaded drive log at a glance."""

    HELP = """\
The drive log you opened: its length, sampling and ranges, the recording's
metadata, and the recorded lateral offset **d** and curvature **κ** over time.

Press **s** (or Enter) to set up the tuning run, **o** to open another log.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("s,enter", "app.setup", "Set up", id="drive.setup"),
        Binding("o", "app.browse", "Open log", id="drive.open"),
    ]

    def __init__(self, drive: DriveLog) -> None:
        super().__init__()
        self.drive = drive

    def compose(self) -> ComposeResult:
        yield Header()
        with Horizontal(id="drive-top"):
            summary = Static(id="summary")
            summary.border_title = "Drive"
            yield summary
            with VerticalScroll(id="metadata") as metadata:
                metadata.border_title = "Metadata"
                yield Static(id="metadata-text")
        with Container(classes="plots"):
            yield Plot("d [m]", x_unit="s", id="plot-d")
            yield Plot("κ [1/m]", x_unit="s", id="plot-kappa")
        yield Footer()

    def on_mount(self) -> None:
        drive = self.drive
        self.sub_title = display_path(drive.source or "")
        table = Table.grid(padding=(0, 1))
        table.add_column(style="bold", no_wrap=True)
        table.add_column()
        for label, value in drive_summary(drive):
            table.add_row(label, value)
        for note in drive.notes:
            table.add_row("note", note)
        self.query_one("#summary", Static).update(table)
        meta = Text()
        for key, value in sorted(drive.metadata.items()):
            meta.append(key, style="bold").append(f" {value}\n")
        meta.rstrip()
        self.query_one("#metadata-text", Static).update(meta if drive.metadata else "(none)")
        d, kappa = drive_series(drive)
        self.query_one("#plot-d", Plot).set_series(d)
        self.query_one("#plot-kappa", Plot).set_series(kappa)

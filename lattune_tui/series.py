"""The d and κ curves every screen plots: recorded, with the start weights, with the best ones.

One place decides their labels, colours and NO_COLOR markers, so the drive,
run and results screens read the same way.
"""

from __future__ import annotations

from lattune_core import ClosedLoopRun, DriveLog

from .widgets.plot import Series


def drive_series(
    drive: DriveLog,
    start: ClosedLoopRun | None = None,
    best: ClosedLoopRun | None = None,
    best_label: str = "best",
) -> tuple[list[Series], list[Series]]:
    """The d and κ series of the recording and of the runs that are known."""
    d = [Series("recorded", drive.t, drive.d, color="foreground", marker="•")]
    kappa = [Series("recorded", drive.t, drive.kappa, color="foreground", marker="•")]
    for run, label, color, marker in (
        (start, "start", "warning", "·"),
        (best, best_label, "success", "+"),
    ):
        if run is not None:
            d.append(Series(label, drive.t, run.states[:, 0], color=color, marker=marker))
            kappa.append(Series(label, drive.t, run.states[:, 2], color=color, marker=marker))
    return d, kappa

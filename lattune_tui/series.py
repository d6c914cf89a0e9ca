"""The d and κ curves every screen plots: recorded, with the start weights, with the best ones.

One place decides their labels, colours and NO_COLOR markers, so the drive,
run and results screens read the same way. A log split into segments is drawn
on the recording's clock, with a break (a NaN) where a gap or a standstill was
cut out, so no line is drawn across a stretch that was never tuned on.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lattune_core import ClosedLoopRun, DriveLog

from .widgets.plot import Series


def recording_time(drives: Sequence[DriveLog]) -> list[np.ndarray]:
    """Each segment's sample times in seconds since the first segment's first sample."""
    t0 = drives[0].start_time_ns
    return [drive.t + (drive.start_time_ns - t0) / 1e9 for drive in drives]


def joined(parts: Sequence[np.ndarray]) -> np.ndarray:
    """The segments' values end to end, with a NaN between two segments for the plot's break."""
    return np.concatenate([np.append(part, np.nan) for part in parts])[:-1]


def drive_series(
    drives: Sequence[DriveLog],
    start: Sequence[ClosedLoopRun] = (),
    best: Sequence[ClosedLoopRun] = (),
    best_label: str = "best",
) -> tuple[list[Series], list[Series]]:
    """The d and κ series of the recording and of the runs that are known (one per segment)."""
    t = joined(recording_time(drives))
    d = [Series("recorded", t, joined([drive.d for drive in drives]), "foreground", "•")]
    kappa = [Series("recorded", t, joined([drive.kappa for drive in drives]), "foreground", "•")]
    for runs, label, color, marker in (
        (start, "start", "warning", "·"),
        (best, best_label, "success", "+"),
    ):
        if runs:
            d.append(Series(label, t, joined([run.states[:, 0] for run in runs]), color, marker))
            kappa.append(
                Series(label, t, joined([run.states[:, 2] for run in runs]), color, marker)
            )
    return d, kappa

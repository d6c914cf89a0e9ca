"""The curves every screen plots: d and κ (recorded, start, best), the steering of a
component that has that channel (Autoware's δ in rad, Apollo's chassis percent: each in
the component's own unit, as its contract's ``steer_unit`` says), the lateral
acceleration v²κ, and the cost per iteration.

One place decides their labels, colours and NO_COLOR markers, so the drive,
run, results and comparison screens read the same way. A log split into segments is drawn
on the recording's clock, with a break (a NaN) where a gap or a standstill was
cut out, so no line is drawn across a stretch that was never tuned on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lattune_core import ClosedLoopRun, DriveLog
from lattune_core.components import get_component

from .widgets.plot import Series


def recording_time(drives: Sequence[DriveLog]) -> list[np.ndarray]:
    """Each segment's sample times in seconds since the first segment's first sample."""
    t0 = drives[0].start_time_ns
    return [drive.t + (drive.start_time_ns - t0) / 1e9 for drive in drives]


def joined(parts: Sequence[np.ndarray]) -> np.ndarray:
    """The segments' values end to end, with a NaN between two segments for the plot's break."""
    return np.concatenate([np.append(part, np.nan) for part in parts])[:-1]


@dataclass(frozen=True, eq=False)
class Curves:
    """The closed-loop runs (one per segment) to draw as one labelled line in d and in κ."""

    label: str
    runs: Sequence[ClosedLoopRun]
    color: str
    marker: str


def curves(
    drives: Sequence[DriveLog], named: Sequence[Curves]
) -> tuple[list[Series], list[Series]]:
    """The d and κ series of the recording, then of each set of runs that is known."""
    t = joined(recording_time(drives))
    d = [Series("recorded", t, joined([drive.d for drive in drives]), "foreground", "•")]
    kappa = [Series("recorded", t, joined([drive.kappa for drive in drives]), "foreground", "•")]
    for line in named:
        if line.runs:
            d.append(
                Series(
                    line.label,
                    t,
                    joined([r.named("d") for r in line.runs]),
                    line.color,
                    line.marker,
                )
            )
            kappa.append(
                Series(
                    line.label,
                    t,
                    joined([r.named("kappa") for r in line.runs]),
                    line.color,
                    line.marker,
                )
            )
    return d, kappa


def steer_column(component: str) -> int | None:
    """The column of a run's states that is the steering angle δ (None: no such series)."""
    return get_component(component).series.get("steer")


def steer_name(component: str) -> str:
    """What the component's steering series is: the road-wheel angle δ (in rad), or the
    steering in a unit of its own (Apollo's chassis percent)."""
    return "δ" if get_component(component).steer_unit == "rad" else "steering"


def steer_label(component: str) -> str:
    """The steering plot's title, in the component's unit: δ [rad], steering [%]."""
    return f"{steer_name(component)} [{get_component(component).steer_unit}]"


def steer_series(
    drives: Sequence[DriveLog],
    column: int,
    start: Sequence[ClosedLoopRun] = (),
    best: Sequence[ClosedLoopRun] = (),
    best_label: str = "best",
) -> list[Series]:
    """The steering recorded (where the drives have a steering report), of the start and
    best runs, in the component's unit (the run's column and the report alike)."""
    t = joined(recording_time(drives))
    lines = []
    if all(drive.steer is not None for drive in drives):
        steer = joined([np.asarray(drive.steer, dtype=float) for drive in drives])
        lines.append(Series("recorded", t, steer, "foreground", "•"))
    for label, runs, color, marker in (
        ("start", start, "warning", "·"),
        (best_label, best, "success", "+"),
    ):
        if runs:
            values = joined([r.states[:, column] for r in runs])
            lines.append(Series(label, t, values, color, marker))
    return lines


def lateral_acceleration_series(
    drives: Sequence[DriveLog],
    start: Sequence[ClosedLoopRun] = (),
    best: Sequence[ClosedLoopRun] = (),
    best_label: str = "best",
) -> list[Series]:
    """a_y = v²κ (the comfort KPIs' signal, docs/kpis.md) of the recording, the start and the
    best runs: each run's κ at the recorded speed v it was re-simulated at."""
    t = joined(recording_time(drives))

    def along(kappas: Sequence[np.ndarray]) -> np.ndarray:
        return joined([d.v * d.v * k for d, k in zip(drives, kappas, strict=True)])

    lines = [Series("recorded", t, along([d.kappa for d in drives]), "foreground", "•")]
    for label, runs, color, marker in (
        ("start", start, "warning", "·"),
        (best_label, best, "success", "+"),
    ):
        if runs:
            lines.append(Series(label, t, along([r.named("kappa") for r in runs]), color, marker))
    return lines


def drive_series(
    drives: Sequence[DriveLog],
    start: Sequence[ClosedLoopRun] = (),
    best: Sequence[ClosedLoopRun] = (),
    best_label: str = "best",
) -> tuple[list[Series], list[Series]]:
    """The d and κ series of the recording, the start weights' runs and the best ones."""
    return curves(
        drives, [Curves("start", start, "warning", "·"), Curves(best_label, best, "success", "+")]
    )


def cost_series(history: Sequence[tuple[int, float, float]]) -> list[Series]:
    """The cost of each iteration and the best so far, from (iteration, cost, best) rows."""
    if not history:
        return []
    its = np.array([h[0] for h in history], dtype=float)
    return [
        Series("cost", its, np.array([h[1] for h in history]), "primary", "·"),
        Series("best", its, np.array([h[2] for h in history]), "success", "+"),
    ]

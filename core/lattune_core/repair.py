"""Split a loaded drive where it cannot be tuned on as one piece, and say where.

A tuning run replays the planner along the recorded samples. Across a gap in the
recording (a sensor dropout, or a damaged chunk skipped on request) the state jumps
by an unknown amount, and while the vehicle stands still its lateral dynamics vanish
(they scale with the speed), so neither teaches the tuner anything but noise. Rather
than refusing the whole log, the loader cuts it there into segments, each a drive
in its own right (the engine tunes on several drives at once), and every cut is
described so that the user sees exactly what was left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .drive import DriveLog
from .errors import DriveLogError

GAP_FACTOR = 5.0  # a gap is an interval longer than this many median intervals
STANDSTILL_SPEED = 0.1  # m/s; slower counts as standing still
STANDSTILL_DURATION = 1.0  # s; standing still for longer than this is cut out
MIN_SEGMENT_SAMPLES = 2  # a piece of a drive with fewer samples is dropped
MIN_SEGMENT_DURATION = 1.0  # s; a piece of a drive that is shorter is dropped
SAMPLES_CHANNEL = "/lattune/vehicle"  # how refusals name the samples, whatever file they came from


@dataclass(frozen=True)
class Cut:
    """One place where the drive is split: a gap, or a standstill whose samples are removed.

    ``text`` says what and where (sample indices and ``t`` of the whole log), e.g.
    ``a gap of 2.000 s between sample 99 (t=7.920 s) and sample 100 (t=9.920 s), ...``.
    """

    sample: int
    removes_samples: bool
    text: str

    @property
    def note(self) -> str:
        return ("cut out " if self.removes_samples else "split at ") + self.text


@dataclass(frozen=True)
class SplitPlan:
    """The [start, stop) sample ranges kept as segments, the cuts, and the pieces too short to keep.

    A plan without cuts keeps the whole drive as its one segment.
    """

    segments: tuple[tuple[int, int], ...]
    cuts: tuple[Cut, ...]
    dropped: tuple[str, ...]


def enough_to_tune(t: np.ndarray) -> bool:
    """Whether samples at times ``t`` (sorted) are enough to tune on: the rule every piece meets."""
    return len(t) >= MIN_SEGMENT_SAMPLES and float(t[-1] - t[0]) >= MIN_SEGMENT_DURATION


def _at(t: np.ndarray, k: int) -> str:
    return f"sample {k} (t={t[k]:.3f} s)"


def _gaps(t: np.ndarray) -> list[Cut]:
    dt = np.diff(t)
    if not dt.size:
        return []
    median = float(np.median(dt))
    return [
        Cut(
            int(k),
            False,
            f"a gap of {dt[k - 1]:.3f} s between {_at(t, k - 1)} and {_at(t, k)}, more than "
            f"{GAP_FACTOR:g} × the median sample interval ({median:.3f} s)",
        )
        for k in (np.flatnonzero(dt > GAP_FACTOR * median) + 1).tolist()
    ]


def _standstills(t: np.ndarray, v: np.ndarray) -> list[tuple[int, int, Cut]]:
    """Runs first..last of samples below STANDSTILL_SPEED lasting over STANDSTILL_DURATION."""
    still = np.concatenate([[False], v < STANDSTILL_SPEED, [False]])
    edges = np.flatnonzero(still[1:] != still[:-1])
    found = []
    for first, stop in zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True):
        last = stop - 1
        duration = float(t[last] - t[first])
        if duration > STANDSTILL_DURATION:
            text = (
                f"a standstill (v < {STANDSTILL_SPEED:g} m/s for {duration:.3f} s) from "
                f"{_at(t, first)} to {_at(t, last)}"
            )
            found.append((first, last, Cut(first, True, text)))
    return found


def plan_segments(t: np.ndarray, v: np.ndarray) -> SplitPlan:
    """Where to split a drive with sample times ``t`` (strictly increasing) and speeds ``v``."""
    n = len(t)
    keep = np.ones(n, dtype=bool)
    starts_anew = np.zeros(n, dtype=bool)  # a segment must start here (the sample after a gap)
    cuts = _gaps(t)
    for cut in cuts:
        starts_anew[cut.sample] = True
    for first, last, cut in _standstills(t, v):
        keep[first : last + 1] = False
        cuts.append(cut)
    if not cuts:
        return SplitPlan(((0, n),), (), ())

    before = np.concatenate([[False], keep[:-1]])
    after = np.concatenate([keep[1:], [False]])
    after[:-1] &= ~starts_anew[1:]
    firsts = np.flatnonzero(keep & (~before | starts_anew)).tolist()
    lasts = np.flatnonzero(keep & ~after).tolist()
    segments: list[tuple[int, int]] = []
    dropped: list[str] = []
    for first, last in zip(firsts, lasts, strict=True):
        if enough_to_tune(t[first : last + 1]):
            segments.append((first, last + 1))
        else:
            dropped.append(
                f"samples {first}..{last} (t = {t[first]:.3f}…{t[last]:.3f} s): "
                f"{last - first + 1} sample(s) over {t[last] - t[first]:.3f} s, less than the "
                f"{MIN_SEGMENT_SAMPLES} samples and {MIN_SEGMENT_DURATION:g} s a segment needs"
            )
    return SplitPlan(tuple(segments), tuple(sorted(cuts, key=lambda c: c.sample)), tuple(dropped))


def segment(drive: DriveLog, start: int, stop: int, notes: tuple[str, ...]) -> DriveLog:
    """Samples start..stop-1 of ``drive`` as a drive of their own, with time and references rebased.

    ``t`` restarts at 0 (``start_time_ns`` moves to the first sample), and only the
    references these samples use are kept, so ``reference_index`` is again 0, 1, ...
    """
    index = drive.reference_index[start:stop]
    first = int(index[0])
    # Through whole nanoseconds, as the loader computes t, so the segment round-trips exactly.
    offset_ns = np.rint(drive.t[start:stop] * 1e9).astype(np.int64)
    return replace(
        drive,
        t=(offset_ns - offset_ns[0]) / 1e9,
        s=drive.s[start:stop],
        v=drive.v[start:stop],
        d=drive.d[start:stop],
        theta=drive.theta[start:stop],
        kappa=drive.kappa[start:stop],
        steer=None if drive.steer is None else drive.steer[start:stop],
        references=drive.references[first : int(index[-1]) + 1],
        reference_index=index - first,
        start_time_ns=drive.start_time_ns + int(offset_ns[0]),
        metadata=dict(drive.metadata),
        notes=notes,
    )


def _listing(items: Sequence[str], shown: int = 3) -> str:
    more = len(items) - shown
    return "; ".join(items[:shown]) + (f"; and {more} more" if more > 0 else "")


def split_drive(drive: DriveLog) -> tuple[list[DriveLog], SplitPlan]:
    """The drive's segments (see :mod:`lattune_core.repair`), each noting how it was cut."""
    source = drive.source
    plan = plan_segments(drive.t, drive.v)
    if not plan.cuts:
        return [drive], plan
    cut_notes = [cut.note for cut in plan.cuts] + [f"dropped {text}" for text in plan.dropped]
    if not plan.segments:
        raise DriveLogError(
            f"{source}: channel {SAMPLES_CHANNEL}: nothing is left to tune on once the log is "
            f"split: {_listing(cut_notes)}"
        )
    notes = (*drive.notes, *(f"{source}: {note}" for note in cut_notes))
    n = len(plan.segments)
    segments = [
        segment(
            drive,
            start,
            stop,
            (
                *notes,
                f"{source}: segment {i} of {n}: samples {start}..{stop - 1} of the log, "
                f"t = {drive.t[start]:.3f}…{drive.t[stop - 1]:.3f} s",
            ),
        )
        for i, (start, stop) in enumerate(plan.segments, 1)
    ]
    return segments, plan

"""Drive validation: the one set of rules a drive satisfies, however it was made.

Whether read from a lattune-layout log, imported from a ROS 2 bag, built from
arrays or about to be written, a drive goes through :func:`build_drive`, which
refuses anything unusable with one :class:`DriveLogError` naming the source and
the first offending sample or reference. Messages name the drive's parts by the
lattune layout's channels (``/lattune/vehicle``, ``/lattune/reference``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..drive import DriveLog
from ..errors import DriveLogError
from ..reference import ReferencePath

VEHICLE_TOPIC = "/lattune/vehicle"
REFERENCE_TOPIC = "/lattune/reference"
METADATA_NAME = "lattune"
VEHICLE_FIELDS = ("s", "v", "d", "theta", "kappa")
# An optional field of the vehicle samples: the road-wheel steering angle (rad) of a steering
# report, in every sample or in none (the schema leaves it out, so older readers pass it by).
STEER_FIELD = "steer"
REFERENCE_FIELDS = ("s", "theta", "kappa")
MEMORY_SOURCE = "<memory>"
MAX_LOG_TIME_NS = 2**63 - 1  # times are held as int64 ns
# Beyond these a value is no measurement of a car on a road but a unit or encoding error.
MAX_ABS_D = 100.0  # m
MAX_ABS_KAPPA = 1.0  # 1/m, a turn radius of 1 m
# A heading this far from the reference's, for this long, is a vehicle driving against its
# reference (a path recorded the other way round, a heading in another frame), not a manoeuvre.
AGAINST_RAD = np.pi / 2
AGAINST_S = 1.0


class Bad(Exception):
    """A problem with one message or array; the caller adds file, channel and sample."""


def sample_where(k: int, log_ns: np.ndarray) -> str:
    t = (int(log_ns[k]) - int(log_ns[0])) / 1e9
    return f"channel {VEHICLE_TOPIC}, sample {k} (t={t:.3f} s, log_time {int(log_ns[k])} ns)"


def reference_problem(s: np.ndarray, theta: np.ndarray, kappa: np.ndarray) -> str | None:
    """Why a reference path is unusable, or None; shared by messages and in-memory paths."""
    lengths = {"s": len(s), "theta": len(theta), "kappa": len(kappa)}
    if len(set(lengths.values())) != 1:
        return (
            "arrays differ in length (" + ", ".join(f"{k}: {n}" for k, n in lengths.items()) + ")"
        )
    if len(s) < 2:
        return f"has {len(s)} point(s); a reference needs at least 2"
    for name, values in (("s", s), ("theta", theta), ("kappa", kappa)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            return f"{name}[{bad[0]}] is not finite ({float(values[bad[0]])})"
    steps = np.flatnonzero(np.diff(s) <= 0)
    if steps.size:
        i = int(steps[0]) + 1
        return (
            f"s does not strictly increase at index {i} ({float(s[i])!r} after {float(s[i - 1])!r})"
        )
    return None


def validate(
    source: str,
    log_ns: np.ndarray,
    columns: Mapping[str, np.ndarray],
    references: Sequence[ReferencePath],
    reference_index: np.ndarray,
    metadata: Mapping[str, str],
) -> None:
    """The one set of rules a drive log must satisfy, whether loaded, built or about to be written.

    ``log_ns`` are the samples' absolute times (int64 ns), ``columns`` the float64
    vehicle fields. Raises DriveLogError naming the first offending sample.
    """
    n = len(log_ns)
    if n < 2:
        raise DriveLogError(
            f"{source}: channel {VEHICLE_TOPIC}: {n} sample(s); a drive log needs at least 2"
        )
    for name in VEHICLE_FIELDS:
        if columns[name].shape != (n,):
            raise DriveLogError(
                f"{source}: channel {VEHICLE_TOPIC}: field '{name}' has shape "
                f"{columns[name].shape}, expected ({n},) like the sample times"
            )
    if not references:
        raise DriveLogError(f"{source}: channel {REFERENCE_TOPIC}: no reference path")
    for j, ref in enumerate(references):
        problem = reference_problem(ref.s, ref.theta, ref.kappa)
        if problem:
            raise DriveLogError(f"{source}: channel {REFERENCE_TOPIC}, reference {j}: {problem}")
    _check_reference_index(source, reference_index, n, len(references))

    steps = np.flatnonzero(np.diff(log_ns) <= 0)
    if steps.size:
        k = int(steps[0]) + 1
        how = "the same time as" if log_ns[k] == log_ns[k - 1] else "an earlier time than"
        raise DriveLogError(
            f"{source}: {sample_where(k, log_ns)}: has {how} sample {k - 1} "
            f"(log_time {int(log_ns[k - 1])} ns); samples must be sorted by strictly "
            "increasing log_time"
        )
    for name in VEHICLE_FIELDS:
        bad = np.flatnonzero(~np.isfinite(columns[name]))
        if bad.size:
            k = int(bad[0])
            raise DriveLogError(
                f"{source}: {sample_where(k, log_ns)}: field '{name}' is not finite "
                f"({float(columns[name][k])})"
            )
    for name, limit, unit in (("d", MAX_ABS_D, "m"), ("kappa", MAX_ABS_KAPPA, "1/m")):
        bad = np.flatnonzero(np.abs(columns[name]) > limit)
        if bad.size:
            k = int(bad[0])
            raise DriveLogError(
                f"{source}: {sample_where(k, log_ns)}: field '{name}' is "
                f"{float(columns[name][k])!r} {unit}, beyond ±{limit:g} {unit}: not a plausible "
                "value (a unit or encoding error?)"
            )
    _check_heading(source, log_ns, columns, references, reference_index)
    v = columns["v"]
    bad = np.flatnonzero(v < 0)
    if bad.size:
        k = int(bad[0])
        raise DriveLogError(
            f"{source}: {sample_where(k, log_ns)}: speed v is negative ({float(v[k])!r} m/s)"
        )
    s_min = np.array([ref.s[0] for ref in references])[reference_index]
    s_max = np.array([ref.s[-1] for ref in references])[reference_index]
    s = columns["s"]
    bad = np.flatnonzero((s < s_min) | (s > s_max))
    if bad.size:
        k = int(bad[0])
        j = int(reference_index[k])
        outside = (
            f"{source}: {sample_where(k, log_ns)}: s={float(s[k])!r} m lies outside reference "
            f"{j}, which covers s={float(s_min[k])!r}..{float(s_max[k])!r} m"
        )
        if s[k] > s_max[k]:
            uses = np.flatnonzero(reference_index == j)
            far = int(uses[np.argmax(s[uses])])
            outside += (
                f": the reference is shorter than the drive, which goes on to s={float(s[far])!r} "
                f"m at sample {far} (t={(int(log_ns[far]) - int(log_ns[0])) / 1e9:.3f} s)"
            )
        raise DriveLogError(outside)
    for key, value in metadata.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise DriveLogError(
                f"{source}: metadata '{METADATA_NAME}': entry {key!r}: {value!r} is not text; "
                "metadata keys and values must be str"
            )


def heading_error(
    columns: Mapping[str, np.ndarray],
    references: Sequence[ReferencePath],
    reference_index: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """θ_r(s) of each sample's reference, and θ − θ_r(s) wrapped into [−π, π)."""
    s, theta = columns["s"], columns["theta"]
    theta_r = np.empty_like(theta)
    for j, ref in enumerate(references):
        at = reference_index == j
        theta_r[at] = np.interp(s[at], ref.s, ref.theta)
    return theta_r, (theta - theta_r + np.pi) % (2 * np.pi) - np.pi


def _check_heading(
    source: str,
    log_ns: np.ndarray,
    columns: Mapping[str, np.ndarray],
    references: Sequence[ReferencePath],
    reference_index: np.ndarray,
) -> None:
    """Refuse a drive whose heading is against its reference's for ``AGAINST_S`` or longer.

    Such a drive cannot be tuned on: the planner would turn the car round. A shorter
    stretch (a spike of the heading sensor) is left to the cost.
    """
    paths = [_unwrapped(ref)[0] for ref in references]
    error = heading_error(columns, paths, reference_index)[1]
    against = np.abs(error) > AGAINST_RAD
    if not against.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], against.astype(np.int8), [0]])))
    t = (log_ns - log_ns[0]) / 1e9
    for first, stop in zip(edges[::2], edges[1::2], strict=True):
        last = int(stop) - 1
        if t[last] - t[first] >= AGAINST_S:
            worst = float(np.abs(error[first : last + 1]).max())
            raise DriveLogError(
                f"{source}: {sample_where(int(first), log_ns)}: the heading is {worst:.2f} rad "
                "from the reference's (|θ − θ_r(s)| > π/2 "
                f"from t={t[first]:.3f} s to t={t[last]:.3f} s, samples {int(first)}..{last}): "
                "the vehicle drives against its reference (a path recorded the other way "
                "round, or a heading in another frame?)"
            )


def _unwrapped(ref: ReferencePath) -> tuple[ReferencePath, np.ndarray]:
    """The path with θ_r unwrapped along s (itself if it never jumps), and where it jumped."""
    jumps = np.flatnonzero(np.abs(np.diff(ref.theta)) > np.pi)
    if not jumps.size:
        return ref, jumps
    return ReferencePath(ref.s, np.unwrap(ref.theta), ref.kappa), jumps


def unwrap_headings(
    columns: Mapping[str, np.ndarray],
    references: Sequence[ReferencePath],
    reference_index: np.ndarray,
    log_ns: np.ndarray,
) -> tuple[dict[str, np.ndarray], list[ReferencePath], list[str]]:
    """Headings made continuous, with a note per array changed.

    A logger that wraps θ into ±π makes θ and θ_r jump by 2π where the car heads
    west, which the planner takes for a turn of a full circle. Each reference's
    θ_r is unwrapped along s; each sample's θ is then taken within π of its θ_r(s)
    (so a wrapped θ follows its reference whatever the sample spacing). Values that
    need no change are kept bit for bit.
    """
    notes = []
    paths = []
    for j, ref in enumerate(references):
        path, jumps = _unwrapped(ref)
        paths.append(path)
        if jumps.size:
            notes.append(
                f"channel {REFERENCE_TOPIC}, reference {j}: theta jumps by about 2π at "
                f"{jumps.size} point(s), first at s={float(ref.s[jumps[0] + 1]):.3f} m (a "
                "heading wrapped into ±π): unwrapped"
            )
    theta = columns["theta"]
    theta_r, error = heading_error(columns, paths, reference_index)
    turns = np.rint((theta - theta_r - error) / (2 * np.pi))
    moved = np.flatnonzero(turns != 0)
    out = dict(columns)
    if moved.size:
        fixed = theta.copy()
        fixed[moved] = theta[moved] - 2 * np.pi * turns[moved]
        out["theta"] = fixed
        k = int(moved[0])
        notes.append(
            f"{sample_where(k, log_ns)}: theta differs from the reference's by whole turns "
            f"(2π) at {moved.size} sample(s) (a heading wrapped into ±π): taken within π of "
            "θ_r(s)"
        )
    return out, paths, notes


def _check_reference_index(
    source: str, reference_index: np.ndarray, n: int, n_references: int
) -> None:
    """reference_index must be the canonical form a file can express: 0, then +0/+1 steps, all used.

    Anything else could not be written as "the latest reference at or before the sample".
    """
    where = f"{source}: channel {REFERENCE_TOPIC}: reference_index"
    if reference_index.shape != (n,) or reference_index.dtype.kind not in "iu":
        raise DriveLogError(
            f"{where} must be {n} integers, got shape {reference_index.shape} "
            f"of {reference_index.dtype}"
        )
    steps = np.diff(reference_index)
    if reference_index[0] != 0 or np.any((steps != 0) & (steps != 1)):
        raise DriveLogError(f"{where} must start at 0 and step by 0 or 1 from sample to sample")
    if reference_index[-1] != n_references - 1:
        raise DriveLogError(
            f"{where} uses {int(reference_index[-1]) + 1} of {n_references} references; "
            "every reference must apply to at least one sample"
        )


def build_drive(
    source: str,
    log_ns: np.ndarray,
    columns: Mapping[str, np.ndarray],
    references: Sequence[ReferencePath],
    reference_index: np.ndarray,
    metadata: Mapping[str, str],
    notes: tuple[str, ...] = (),
    sha256: str | None = None,
    steer: np.ndarray | None = None,
) -> DriveLog:
    """The validated drive: ``log_ns`` are int64 ns, ``columns`` the float64 vehicle fields.

    ``references[reference_index[k]]`` applies at sample k. This is the drive
    constructor every reader and importer ends in; ``steer`` is the recorded steering
    angle per sample where the source has one (a ROS 2 bag's steering report).
    """
    validate(source, log_ns, columns, references, reference_index, metadata)
    columns, references, unwrapped = unwrap_headings(columns, references, reference_index, log_ns)
    notes = (*notes, *(f"{source}: {note}" for note in unwrapped))
    return DriveLog(
        t=(log_ns - log_ns[0]) / 1e9,
        references=tuple(references),
        reference_index=reference_index,
        metadata=dict(metadata),
        source=source,
        start_time_ns=int(log_ns[0]),
        notes=notes,
        sha256=sha256,
        steer=None if steer is None else np.asarray(steer, dtype=np.float64),
        **columns,
    )


def float_array(name: str, values: Any) -> np.ndarray:
    """A 1-D float64 copy of numeric input; bools and objects are refused, not coerced."""
    array = np.asarray(values)
    if array.dtype.kind not in "iuf" or array.ndim != 1:
        raise Bad(f"'{name}' must be a 1-D array of numbers, got {array.dtype} shape {array.shape}")
    return array.astype(np.float64)


def log_times(source: str, t: np.ndarray, start_time_ns: int) -> np.ndarray:
    """Absolute int64 ns of each sample, exactly as the writer stores them."""
    scaled = t * 1e9
    bad = np.flatnonzero(~(np.abs(scaled) < 2.0**63))  # also catches nan
    if bad.size:
        k = int(bad[0])
        raise DriveLogError(
            f"{source}: channel {VEHICLE_TOPIC}, sample {k}: "
            f"time t={float(t[k])!r} s is not finite or too large"
        )
    log_ns = [start_time_ns + offset for offset in np.rint(scaled).astype(np.int64).tolist()]
    for k, log_time in enumerate(log_ns):
        if not 0 <= log_time <= MAX_LOG_TIME_NS:
            raise DriveLogError(
                f"{source}: channel {VEHICLE_TOPIC}, sample {k}: log_time {log_time} ns "
                f"(start_time_ns + t) is outside 0..{MAX_LOG_TIME_NS} ns"
            )
    return np.array(log_ns, dtype=np.int64)


def drive_from_arrays(
    t: Sequence[float] | np.ndarray,
    s: Sequence[float] | np.ndarray,
    v: Sequence[float] | np.ndarray,
    d: Sequence[float] | np.ndarray,
    theta: Sequence[float] | np.ndarray,
    kappa: Sequence[float] | np.ndarray,
    reference: ReferencePath | Sequence[ReferencePath],
    metadata: Mapping[str, str] | None = None,
    *,
    reference_index: Sequence[int] | np.ndarray | None = None,
    start_time_ns: int = 0,
    source: str = MEMORY_SOURCE,
    notes: tuple[str, ...] = (),
) -> DriveLog:
    """A DriveLog from plain arrays, checked by the loader's rules.

    ``reference`` is one path, or several with ``reference_index`` saying which
    applies at each sample (0, then steps of 0 or 1). ``t`` is rounded to whole
    nanoseconds and shifted to start at 0 (its offset goes into ``start_time_ns``),
    so the result equals what writing and loading it gives.
    """
    try:
        arrays = {
            name: float_array(name, values)
            for name, values in zip(("t", *VEHICLE_FIELDS), (t, s, v, d, theta, kappa), strict=True)
        }
    except Bad as bad:
        raise DriveLogError(f"{source}: channel {VEHICLE_TOPIC}: {bad}") from None
    log_ns = log_times(source, arrays.pop("t"), start_time_ns)
    paths = [reference] if isinstance(reference, ReferencePath) else list(reference)
    index = (
        np.zeros(len(log_ns), dtype=np.int64)
        if reference_index is None
        else np.asarray(reference_index)
    )
    return build_drive(
        source,
        log_ns,
        arrays,
        [float_reference(source, j, path) for j, path in enumerate(paths)],
        index,
        metadata or {},
        notes,
    )


def float_reference(source: str, j: int, reference: ReferencePath) -> ReferencePath:
    """``reference`` with float64 arrays, or a DriveLogError naming it."""
    try:
        return ReferencePath(
            *(float_array(name, getattr(reference, name)) for name in REFERENCE_FIELDS)
        )
    except Bad as bad:
        raise DriveLogError(f"{source}: channel {REFERENCE_TOPIC}, reference {j}: {bad}") from None

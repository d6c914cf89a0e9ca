"""The lattune layout: Frenet samples on ``/lattune/vehicle``, paths on ``/lattune/reference``.

A drive log holds the expert's samples on ``/lattune/vehicle``, the reference
path on ``/lattune/reference`` and free-text ``lattune`` metadata, all JSON; see
``docs/drive_log_format.md``. Reading refuses anything unusable with one
:class:`DriveLogError` naming file, channel and sample, because a tuning run on
a silently repaired log would tune against data nobody recorded. The few repairs
it does make (the samples before a truncation, the intact parts of a damaged file
when asked, segments split at gaps and standstills) are each reported in
``DriveLog.notes``; ``docs/bad_logs.md`` lists every case.
"""

from __future__ import annotations

import json
import math
import os
import sys
from typing import Any

import numpy as np
from mcap.well_known import MessageEncoding

from ..drive import DriveLog
from ..errors import DamagedLogError, DriveLogError
from ..reference import ReferencePath
from ..repair import MIN_SEGMENT_DURATION, MIN_SEGMENT_SAMPLES, enough_to_tune, split_drive
from .mcap_container import Damage, LoadLimits, Scan, listed, quoted, scan_file
from .validate import (
    MAX_LOG_TIME_NS,
    METADATA_NAME,
    REFERENCE_FIELDS,
    REFERENCE_TOPIC,
    STEER_FIELD,
    VEHICLE_FIELDS,
    VEHICLE_TOPIC,
    Bad,
    build_drive,
    reference_problem,
    sample_where,
)

VEHICLE_SCHEMA_NAME = "lattune.VehicleState"
REFERENCE_SCHEMA_NAME = "lattune.ReferencePath"
_CHANNELS_NAMED = 5  # how many foreign channels a "not a drive log" message lists
_FIELDS_NAMED = 8  # how many fields a "field is missing" message lists

_NUMBER = {"type": "number"}
VEHICLE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": VEHICLE_SCHEMA_NAME,
    "description": "One sample of the vehicle's lateral state; its time is the message log_time.",
    "type": "object",
    "properties": {
        "s": {**_NUMBER, "description": "arc length of the base point along the reference (m)"},
        "v": {**_NUMBER, "minimum": 0, "description": "speed (m/s)"},
        "d": {**_NUMBER, "description": "lateral offset from the reference, left positive (m)"},
        "theta": {**_NUMBER, "description": "heading, counterclockwise positive (rad)"},
        "kappa": {**_NUMBER, "description": "curvature, left turn positive (1/m)"},
    },
    "required": list(VEHICLE_FIELDS),
}
_NUMBER_ARRAY = {"type": "array", "items": _NUMBER, "minItems": 2}
REFERENCE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": REFERENCE_SCHEMA_NAME,
    "description": (
        "Reference path sampled at arc lengths s; arrays of equal length. It applies from "
        "its log_time until the next reference message."
    ),
    "type": "object",
    "properties": {
        "s": {**_NUMBER_ARRAY, "description": "arc length, strictly increasing (m)"},
        "theta": {**_NUMBER_ARRAY, "description": "heading, same frame as the vehicle (rad)"},
        "kappa": {**_NUMBER_ARRAY, "description": "curvature, left turn positive (1/m)"},
    },
    "required": list(REFERENCE_FIELDS),
}


def _json_object(data: bytes) -> dict[str, Any]:
    try:
        value = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise Bad(f"payload is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise Bad(f"payload is not valid JSON ({exc.msg} at char {exc.pos})") from None
    except RecursionError:
        raise Bad("payload is not valid JSON (nested too deeply)") from None
    except ValueError:  # Python refuses integers longer than sys.get_int_max_str_digits()
        raise Bad(
            f"payload is not valid JSON (an integer of more than {sys.get_int_max_str_digits()} "
            "digits)"
        ) from None
    if not isinstance(value, dict):
        raise Bad(f"payload is a JSON {type(value).__name__}, expected a JSON object")
    return value


def _number(value: Any, what: str) -> float:
    """A JSON number as float; null, bool, text etc. are refused. Overflow becomes ±inf,
    which validation then reports as not finite."""
    if value is None:
        raise Bad(f"{what} is null")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise Bad(f"{what} is not a number (got {type(value).__name__} {value!r:.40})")
    try:
        return float(value)
    except OverflowError:
        return math.copysign(math.inf, value)


def _field(obj: dict[str, Any], name: str) -> Any:
    if name not in obj:
        present = listed(sorted(obj), _FIELDS_NAMED) or "none"
        raise Bad(f"field '{name}' is missing (fields present: {present})")
    return obj[name]


def _vehicle_sample(data: bytes) -> list[float]:
    """The sample's vehicle fields, then its steering angle (NaN where it has none)."""
    obj = _json_object(data)
    values = [_number(_field(obj, name), f"field '{name}'") for name in VEHICLE_FIELDS]
    steer = obj.get(STEER_FIELD)
    return [*values, float("nan") if steer is None else _number(steer, f"field '{STEER_FIELD}'")]


def _reference_path(data: bytes) -> ReferencePath:
    obj = _json_object(data)
    arrays = {}
    for name in REFERENCE_FIELDS:
        values = _field(obj, name)
        if not isinstance(values, list):
            raise Bad(f"field '{name}' is a JSON {type(values).__name__}, expected an array")
        arrays[name] = np.array(
            [_number(x, f"{name}[{i}]") for i, x in enumerate(values)], dtype=np.float64
        )
    problem = reference_problem(arrays["s"], arrays["theta"], arrays["kappa"])
    if problem:
        raise Bad(problem)
    return ReferencePath(**arrays)


def _parse_references(
    messages: list[tuple[int, bytes]], source: str
) -> tuple[np.ndarray, list[ReferencePath]]:
    """Every reference message checked, in order; a republished identical payload is parsed once."""
    times = np.empty(len(messages), dtype=np.int64)
    paths: list[ReferencePath] = []
    for j, (log_time, data) in enumerate(messages):
        where = f"{source}: channel {REFERENCE_TOPIC}, message {j} (log_time {log_time} ns)"
        if log_time > MAX_LOG_TIME_NS:
            raise DriveLogError(f"{where}: log_time is beyond {MAX_LOG_TIME_NS} ns")
        if j and log_time < times[j - 1]:
            raise DriveLogError(
                f"{where}: is earlier than message {j - 1} (log_time {times[j - 1]} ns); "
                "messages must be sorted by log_time"
            )
        times[j] = log_time
        if j and data == messages[j - 1][1]:
            paths.append(paths[-1])
            continue
        try:
            paths.append(_reference_path(data))
        except Bad as bad:
            raise DriveLogError(f"{where}: {bad}") from None
    return times, paths


def _assign_references(
    messages: list[tuple[int, bytes]],
    ref_ns: np.ndarray,
    paths: list[ReferencePath],
    log_ns: np.ndarray,
) -> tuple[list[ReferencePath], np.ndarray]:
    """Per sample, the latest reference message at or before it (the first one before that).

    Only references some sample uses are kept, and consecutive identical republications
    collapse into one entry, so ``reference_index`` steps only when the path changes.
    """
    message = np.maximum(np.searchsorted(ref_ns, log_ns, side="right") - 1, 0)
    changes = np.flatnonzero(np.diff(message, prepend=-1))
    new = np.zeros(len(log_ns), dtype=bool)
    references: list[ReferencePath] = []
    for k in changes:
        j = message[k]
        if k == 0 or messages[j][1] != messages[message[k - 1]][1]:
            new[k] = True
            references.append(paths[j])
    return references, np.cumsum(new, dtype=np.int64) - 1


def _check_vehicle_channel(scan: Scan) -> None:
    topics = scan.topics()
    if VEHICLE_TOPIC in topics or (not topics and scan.truncation):
        return  # a file cut off before its channels is reported as truncated, not as foreign
    has = f"it has {listed(topics, _CHANNELS_NAMED)}" if topics else "it has no channels"
    unread = ""
    if scan.damage:
        unread = f"; part of it is unreadable: {scan.damage[0].what} is damaged"
        unread += f" ({scan.damage[0].reason})"
    elif scan.truncation:
        unread = f"; it is {scan.truncation}"
    raise DriveLogError(
        f"{scan.source}: not a lattune drive log: no channel {VEHICLE_TOPIC} ({has}){unread}"
    )


def _check_channels(scan: Scan) -> None:
    source = scan.source
    topics = scan.topics()
    if REFERENCE_TOPIC not in topics:
        raise DriveLogError(
            f"{source}: channel {REFERENCE_TOPIC} is missing; a drive log needs its reference path"
        )
    for channel in scan.channels.values():
        encoding = channel.message_encoding
        if channel.topic in (VEHICLE_TOPIC, REFERENCE_TOPIC) and encoding != MessageEncoding.JSON:
            raise DriveLogError(
                f"{source}: channel {channel.topic}: message encoding is {quoted(encoding)}, "
                f"expected '{MessageEncoding.JSON}'"
            )
    if not scan.count(REFERENCE_TOPIC):
        raise DriveLogError(f"{source}: channel {REFERENCE_TOPIC} has no messages")


def _sample_times(scan: Scan, vehicle: list[tuple[int, bytes]]) -> np.ndarray:
    """The vehicle messages' log_time as int64 ns (a u64 beyond int64 is refused)."""
    log_ns = np.array([log_time for log_time, _ in vehicle], dtype=np.uint64)
    beyond = np.flatnonzero(log_ns > MAX_LOG_TIME_NS)
    if beyond.size:
        k = int(beyond[0])
        raise DriveLogError(
            f"{scan.source}: channel {VEHICLE_TOPIC}, sample {k} (log_time {int(log_ns[k])} ns): "
            f"log_time is beyond {MAX_LOG_TIME_NS} ns"
        )
    return log_ns.astype(np.int64)


def _intact_sample(k: int, log_ns: np.ndarray) -> str:
    return f"{k} (t={(int(log_ns[k]) - int(log_ns[0])) / 1e9:.3f} s)"


def _damage_text(damage: Damage, log_ns: np.ndarray) -> str:
    """What is damaged, why, and which times it held: by its header and by the samples around it."""
    text = f"{damage.what} is damaged: {damage.reason}"
    n, k = len(log_ns), damage.before(VEHICLE_TOPIC)
    if damage.log_times is not None:
        first, last = damage.log_times
        span = f"log_time {first}..{last} ns"
        if n:
            t0 = int(log_ns[0])
            span += f", t = {(first - t0) / 1e9:.3f}…{(last - t0) / 1e9:.3f} s"
        text += f"; it held {span}"
    if k is None:
        return text
    if not n:
        return text + "; no sample survives"
    if k == 0:
        return text + f", before intact sample {_intact_sample(0, log_ns)}"
    if k >= n:
        return text + f", after intact sample {_intact_sample(n - 1, log_ns)}"
    return text + (
        f", between intact samples {_intact_sample(k - 1, log_ns)} and {_intact_sample(k, log_ns)}"
    )


def _refuse_damage(scan: Scan, log_ns: np.ndarray) -> None:
    """Without use_intact, damage is the first thing to report: it may explain everything else."""
    if scan.damage:
        more = len(scan.damage) - 1
        raise DamagedLogError(
            f"{scan.source}: {_damage_text(scan.damage[0], log_ns)}"
            + (f" (and {more} more damaged part(s))" if more else "")
            + "; refusing to tune on a damaged log",
            "use the intact parts with --use-intact (use_intact=True in Python)",
        )


def _recovery_notes(scan: Scan, log_ns: np.ndarray) -> list[str]:
    """Notes on what was skipped or missing; a DriveLogError if too little is left."""
    source = scan.source
    notes = [
        f"{source}: use_intact: {_damage_text(damage, log_ns)}; "
        + ("its samples are left out" if damage.counts_before is not None else "tuning on it as is")
        for damage in scan.damage
    ]
    t = (log_ns - log_ns[0]) / 1e9 if len(log_ns) else np.zeros(0)
    if scan.truncation:
        if not enough_to_tune(t):
            have = (
                f"only {len(t)} complete sample(s), t = 0.00…{t[-1]:.2f} s"
                if len(t)
                else f"no complete sample on {VEHICLE_TOPIC}"
            )
            raise DriveLogError(
                f"{source}: {scan.truncation}: {have}: too little to tune on (a drive needs at "
                f"least {MIN_SEGMENT_SAMPLES} samples over {MIN_SEGMENT_DURATION:g} s)"
            )
        notes.append(
            f"{source}: {scan.truncation}: recovered {len(t)} complete samples, "
            f"t = {t[0]:.2f}…{t[-1]:.2f} s"
        )
    elif scan.unterminated:
        notes.append(
            f"{source}: the file ends at byte {scan.size} without the MCAP footer (truncated "
            "after the data section, so every message is intact)"
        )
    return notes


def _load_whole(
    path: str | os.PathLike[str], use_intact: bool, limits: LoadLimits | None
) -> DriveLog:
    """The validated drive as recorded, with notes on any recovery; not yet split."""
    vehicle: list[tuple[int, bytes]] = []
    reference: list[tuple[int, bytes]] = []
    sinks = {
        VEHICLE_TOPIC: lambda log_time, data: vehicle.append((log_time, data)),
        REFERENCE_TOPIC: lambda log_time, data: reference.append((log_time, data)),
    }
    scan = scan_file(path, sinks, limits)
    return drive_from_scan(scan, vehicle, reference, use_intact)


def drive_from_scan(
    scan: Scan,
    vehicle: list[tuple[int, bytes]],
    reference: list[tuple[int, bytes]],
    use_intact: bool,
) -> DriveLog:
    """The drive of a scanned lattune-layout log, from its two channels' messages."""
    source = scan.source
    log_ns = _sample_times(scan, vehicle)
    if not use_intact:
        _refuse_damage(scan, log_ns)
    _check_vehicle_channel(scan)
    notes = _recovery_notes(scan, log_ns)
    _check_channels(scan)
    values = np.empty((len(VEHICLE_FIELDS) + 1, len(log_ns)), dtype=np.float64)
    for k, (_, data) in enumerate(vehicle):
        try:
            values[:, k] = _vehicle_sample(data)
        except Bad as bad:
            raise DriveLogError(f"{source}: {sample_where(k, log_ns)}: {bad}") from None
    ref_ns, paths = _parse_references(reference, source)
    references, reference_index = _assign_references(reference, ref_ns, paths, log_ns)
    columns = dict(zip(VEHICLE_FIELDS, values[:-1], strict=True))
    steer = _steer_column(source, values[-1])
    metadata = scan.metadata.get(METADATA_NAME, {})
    return build_drive(
        source,
        log_ns,
        columns,
        references,
        reference_index,
        metadata,
        tuple(notes),
        sha256=scan.sha256,
        steer=steer,
    )


def _steer_column(source: str, steer: np.ndarray) -> np.ndarray | None:
    """The recorded steering angle: in every sample (the column) or in none (None)."""
    missing = np.isnan(steer)
    if missing.all():
        return None
    if missing.any():
        k = int(np.flatnonzero(missing)[0])
        raise DriveLogError(
            f"{source}: sample {k} has no field '{STEER_FIELD}' where others have one: "
            "a steering angle is recorded in every sample or in none"
        )
    return steer


def load_drive_segments(
    path: str | os.PathLike[str], *, use_intact: bool = False, limits: LoadLimits | None = None
) -> list[DriveLog]:
    """The drive log split into the segments that can be tuned on, each a DriveLog with notes.

    A drive is split at gaps longer than 5 × its median sample interval and where
    the vehicle stands still (v < 0.1 m/s) for more than 1 s; pieces shorter than 2
    samples or 1 s are dropped. Each segment's ``notes`` say how the log was cut,
    and which part of it the segment is; a log without such places is one segment
    without notes. ``use_intact`` and ``limits`` are as for :func:`load_drive_log`.
    """
    return split_drive(_load_whole(path, use_intact, limits))[0]


def load_drive_log(
    path: str | os.PathLike[str], *, use_intact: bool = False, limits: LoadLimits | None = None
) -> DriveLog:
    """Read and validate a drive log; any problem is one DriveLogError naming file, channel, sample.

    Messages on other channels are ignored, so a drive log may live inside a bigger
    recording. A truncated file (no footer) gives the complete samples before the
    end, with a note saying so, if they are enough to tune on. Damaged parts are
    refused unless ``use_intact``, which skips them with a note. A drive that has to
    be split (see :func:`load_drive_segments`) is refused, naming where; one that
    only loses a standstill at its start or end is returned as its one segment.
    ``limits`` bounds memory (see :class:`LoadLimits`).
    """
    segments, plan = split_drive(_load_whole(path, use_intact, limits))
    if len(segments) > 1:
        cut = plan.cuts[0]
        more = f" and {len(plan.cuts) - 1} more place(s)" if len(plan.cuts) > 1 else ""
        raise DriveLogError(
            f"{segments[0].source}: channel {VEHICLE_TOPIC}: the drive has to be split into "
            f"{len(segments)} segments, at {cut.text}{more}; load_drive_segments() gives "
            "the segments to tune on"
        )
    return segments[0]

"""The drive-log file format: MCAP with JSON messages, read and written here.

A drive log holds the expert's samples on ``/lattune/vehicle``, the reference
path on ``/lattune/reference`` and free-text ``lattune`` metadata; see
``docs/drive_log_format.md``. Loading refuses anything unusable with one
:class:`DriveLogError` naming file, channel and sample, because a tuning run on
a silently repaired log would tune against data nobody recorded. Writing is
byte-for-byte reproducible so that a generated log can be identified by its hash.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np
from mcap.exceptions import EndOfFile, InvalidMagic, RecordLengthLimitExceeded
from mcap.records import Channel, McapRecord, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from .atomic import atomic_write
from .drive import DriveLog
from .errors import DriveLogError
from .reference import ReferencePath

VEHICLE_TOPIC = "/lattune/vehicle"
REFERENCE_TOPIC = "/lattune/reference"
METADATA_NAME = "lattune"
VEHICLE_SCHEMA_NAME = "lattune.VehicleState"
REFERENCE_SCHEMA_NAME = "lattune.ReferencePath"
VEHICLE_FIELDS = ("s", "v", "d", "theta", "kappa")
REFERENCE_FIELDS = ("s", "theta", "kappa")
MEMORY_SOURCE = "<memory>"

# Fixed so that the same drive always gives the same bytes (the mcap default names
# the library version, which would change the hash on every mcap upgrade).
WRITER_LIBRARY = "lattune"
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
_MAX_LOG_TIME_NS = 2**63 - 1  # times are held as int64 ns
_CHANNELS_NAMED = 5  # how many foreign channels a "not a drive log" message lists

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


class _Bad(Exception):
    """A problem with one message or array; the caller adds file, channel and sample."""


# --------------------------------------------------------------------------- validation


def _sample_where(k: int, log_ns: np.ndarray) -> str:
    t = (int(log_ns[k]) - int(log_ns[0])) / 1e9
    return f"channel {VEHICLE_TOPIC}, sample {k} (t={t:.3f} s, log_time {int(log_ns[k])} ns)"


def _reference_problem(s: np.ndarray, theta: np.ndarray, kappa: np.ndarray) -> str | None:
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


def _validate(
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
        problem = _reference_problem(ref.s, ref.theta, ref.kappa)
        if problem:
            raise DriveLogError(f"{source}: channel {REFERENCE_TOPIC}, reference {j}: {problem}")
    _validate_reference_index(source, reference_index, n, len(references))

    steps = np.flatnonzero(np.diff(log_ns) <= 0)
    if steps.size:
        k = int(steps[0]) + 1
        how = "the same time as" if log_ns[k] == log_ns[k - 1] else "an earlier time than"
        raise DriveLogError(
            f"{source}: {_sample_where(k, log_ns)}: has {how} sample {k - 1} "
            f"(log_time {int(log_ns[k - 1])} ns); samples must be sorted by strictly "
            "increasing log_time"
        )
    for name in VEHICLE_FIELDS:
        bad = np.flatnonzero(~np.isfinite(columns[name]))
        if bad.size:
            k = int(bad[0])
            raise DriveLogError(
                f"{source}: {_sample_where(k, log_ns)}: field '{name}' is not finite "
                f"({float(columns[name][k])})"
            )
    v = columns["v"]
    bad = np.flatnonzero(v < 0)
    if bad.size:
        k = int(bad[0])
        raise DriveLogError(
            f"{source}: {_sample_where(k, log_ns)}: speed v is negative ({float(v[k])!r} m/s)"
        )
    s_min = np.array([ref.s[0] for ref in references])[reference_index]
    s_max = np.array([ref.s[-1] for ref in references])[reference_index]
    s = columns["s"]
    bad = np.flatnonzero((s < s_min) | (s > s_max))
    if bad.size:
        k = int(bad[0])
        raise DriveLogError(
            f"{source}: {_sample_where(k, log_ns)}: s={float(s[k])!r} m lies outside reference "
            f"{int(reference_index[k])}, which covers s={float(s_min[k])!r}..{float(s_max[k])!r} m"
        )
    for key, value in metadata.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise DriveLogError(
                f"{source}: metadata '{METADATA_NAME}': entry {key!r}: {value!r} is not text; "
                "metadata keys and values must be str"
            )


def _validate_reference_index(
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


def _build_drive(
    source: str,
    log_ns: np.ndarray,
    columns: Mapping[str, np.ndarray],
    references: Sequence[ReferencePath],
    reference_index: np.ndarray,
    metadata: Mapping[str, str],
) -> DriveLog:
    _validate(source, log_ns, columns, references, reference_index, metadata)
    return DriveLog(
        t=(log_ns - log_ns[0]) / 1e9,
        references=tuple(references),
        reference_index=reference_index,
        metadata=dict(metadata),
        source=source,
        start_time_ns=int(log_ns[0]),
        **columns,
    )


def _float_array(name: str, values: Any) -> np.ndarray:
    """A 1-D float64 copy of numeric input; bools and objects are refused, not coerced."""
    array = np.asarray(values)
    if array.dtype.kind not in "iuf" or array.ndim != 1:
        raise _Bad(
            f"'{name}' must be a 1-D array of numbers, got {array.dtype} shape {array.shape}"
        )
    return array.astype(np.float64)


def _log_times(source: str, t: np.ndarray, start_time_ns: int) -> np.ndarray:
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
        if not 0 <= log_time <= _MAX_LOG_TIME_NS:
            raise DriveLogError(
                f"{source}: channel {VEHICLE_TOPIC}, sample {k}: log_time {log_time} ns "
                f"(start_time_ns + t) is outside 0..{_MAX_LOG_TIME_NS} ns"
            )
    return np.array(log_ns, dtype=np.int64)


def drive_from_arrays(
    t: Sequence[float] | np.ndarray,
    s: Sequence[float] | np.ndarray,
    v: Sequence[float] | np.ndarray,
    d: Sequence[float] | np.ndarray,
    theta: Sequence[float] | np.ndarray,
    kappa: Sequence[float] | np.ndarray,
    reference: ReferencePath,
    metadata: Mapping[str, str] | None = None,
    *,
    start_time_ns: int = 0,
) -> DriveLog:
    """A DriveLog from plain arrays, checked by the loader's rules (source ``<memory>``).

    ``t`` is rounded to whole nanoseconds and shifted to start at 0 (its offset goes
    into ``start_time_ns``), so the result equals what writing and loading it gives.
    """
    try:
        arrays = {
            name: _float_array(name, values)
            for name, values in zip(("t", *VEHICLE_FIELDS), (t, s, v, d, theta, kappa), strict=True)
        }
    except _Bad as bad:
        raise DriveLogError(f"{MEMORY_SOURCE}: channel {VEHICLE_TOPIC}: {bad}") from None
    log_ns = _log_times(MEMORY_SOURCE, arrays.pop("t"), start_time_ns)
    return _build_drive(
        MEMORY_SOURCE,
        log_ns,
        arrays,
        [_float_reference(MEMORY_SOURCE, 0, reference)],
        np.zeros(len(log_ns), dtype=np.int64),
        metadata or {},
    )


def _float_reference(source: str, j: int, reference: ReferencePath) -> ReferencePath:
    """``reference`` with float64 arrays, or a DriveLogError naming it."""
    try:
        return ReferencePath(
            *(_float_array(name, getattr(reference, name)) for name in REFERENCE_FIELDS)
        )
    except _Bad as bad:
        raise DriveLogError(f"{source}: channel {REFERENCE_TOPIC}, reference {j}: {bad}") from None


# --------------------------------------------------------------------------- loading


def _json_object(data: bytes) -> dict[str, Any]:
    try:
        value = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise _Bad(f"payload is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise _Bad(f"payload is not valid JSON ({exc.msg} at char {exc.pos})") from None
    except RecursionError:
        raise _Bad("payload is not valid JSON (nested too deeply)") from None
    if not isinstance(value, dict):
        raise _Bad(f"payload is a JSON {type(value).__name__}, expected a JSON object")
    return value


def _number(value: Any, what: str) -> float:
    """A JSON number as float; null, bool, text etc. are refused. Overflow becomes ±inf,
    which validation then reports as not finite."""
    if value is None:
        raise _Bad(f"{what} is null")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _Bad(f"{what} is not a number (got {type(value).__name__} {value!r:.40})")
    try:
        return float(value)
    except OverflowError:
        return math.copysign(math.inf, value)


def _field(obj: dict[str, Any], name: str) -> Any:
    if name not in obj:
        raise _Bad(
            f"field '{name}' is missing (fields present: {', '.join(sorted(obj)) or 'none'})"
        )
    return obj[name]


def _vehicle_sample(data: bytes) -> list[float]:
    obj = _json_object(data)
    return [_number(_field(obj, name), f"field '{name}'") for name in VEHICLE_FIELDS]


def _reference_path(data: bytes) -> ReferencePath:
    obj = _json_object(data)
    arrays = {}
    for name in REFERENCE_FIELDS:
        values = _field(obj, name)
        if not isinstance(values, list):
            raise _Bad(f"field '{name}' is a JSON {type(values).__name__}, expected an array")
        arrays[name] = np.array(
            [_number(x, f"{name}[{i}]") for i, x in enumerate(values)], dtype=np.float64
        )
    problem = _reference_problem(arrays["s"], arrays["theta"], arrays["kappa"])
    if problem:
        raise _Bad(problem)
    return ReferencePath(**arrays)


def _records(stream: IO[bytes], source: str, size: int) -> Iterator[McapRecord]:
    """The file's records in order; whatever the mcap library raises becomes a DriveLogError.

    The streaming reader is used on purpose: the indexed reader trips (KeyError) on
    valid files whose summary does not repeat the channel records.
    """
    # A record cannot be longer than the file; a corrupt length then fails fast
    # instead of asking for gigabytes.
    records = iter(StreamReader(stream, validate_crcs=True, record_size_limit=size).records)
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except Exception as exc:  # KeyError, struct.error, CRC ValueError, zstd/lz4 errors, ...
            raise DriveLogError(f"{source}: not a valid MCAP file: {_describe(exc)}") from None
        yield record


def _describe(exc: Exception) -> str:
    if isinstance(exc, InvalidMagic):
        return "it does not start (or end) with the MCAP magic bytes"
    if isinstance(exc, EndOfFile):
        return "it ends early (truncated, or still being written)"
    if isinstance(exc, RecordLengthLimitExceeded):
        return f"a record runs past the end of the file (truncated, or a corrupt length): {exc}"
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


class _Scan:
    """What one pass over the file collects: our channels' messages and metadata."""

    def __init__(self) -> None:
        self.channels: dict[int, Channel] = {}
        self.vehicle: list[tuple[int, bytes]] = []
        self.reference: list[tuple[int, bytes]] = []
        self.metadata: dict[str, str] = {}

    def add(self, record: McapRecord) -> None:
        if isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Message):
            channel = self.channels.get(record.channel_id)
            if channel is not None and channel.topic == VEHICLE_TOPIC:
                self.vehicle.append((record.log_time, record.data))
            elif channel is not None and channel.topic == REFERENCE_TOPIC:
                self.reference.append((record.log_time, record.data))
        elif isinstance(record, Metadata) and record.name == METADATA_NAME:
            self.metadata.update(record.metadata)

    def topics(self) -> list[str]:
        return list(dict.fromkeys(channel.topic for channel in self.channels.values()))


def _check_channels(scan: _Scan, source: str) -> None:
    topics = scan.topics()
    if VEHICLE_TOPIC not in topics:
        if topics:
            named = ", ".join(topics[:_CHANNELS_NAMED])
            more = len(topics) - _CHANNELS_NAMED
            has = f"it has {named}" + (f" and {more} more" if more > 0 else "")
        else:
            has = "it has no channels"
        raise DriveLogError(
            f"{source}: not a lattune drive log: no channel {VEHICLE_TOPIC} ({has})"
        )
    if REFERENCE_TOPIC not in topics:
        raise DriveLogError(
            f"{source}: channel {REFERENCE_TOPIC} is missing; a drive log needs its reference path"
        )
    for channel in scan.channels.values():
        if channel.topic in (VEHICLE_TOPIC, REFERENCE_TOPIC) and (
            channel.message_encoding != MessageEncoding.JSON
        ):
            raise DriveLogError(
                f"{source}: channel {channel.topic}: message encoding is "
                f"'{channel.message_encoding}', expected '{MessageEncoding.JSON}'"
            )
    if not scan.reference:
        raise DriveLogError(f"{source}: channel {REFERENCE_TOPIC} has no messages")


def _parse_references(scan: _Scan, source: str) -> tuple[np.ndarray, list[ReferencePath]]:
    """Every reference message checked, in order; a republished identical payload is parsed once."""
    times = np.empty(len(scan.reference), dtype=np.int64)
    paths: list[ReferencePath] = []
    for j, (log_time, data) in enumerate(scan.reference):
        where = f"{source}: channel {REFERENCE_TOPIC}, message {j} (log_time {log_time} ns)"
        if log_time > _MAX_LOG_TIME_NS:
            raise DriveLogError(f"{where}: log_time is beyond {_MAX_LOG_TIME_NS} ns")
        if j and log_time < times[j - 1]:
            raise DriveLogError(
                f"{where}: is earlier than message {j - 1} (log_time {times[j - 1]} ns); "
                "messages must be sorted by log_time"
            )
        times[j] = log_time
        if j and data == scan.reference[j - 1][1]:
            paths.append(paths[-1])
            continue
        try:
            paths.append(_reference_path(data))
        except _Bad as bad:
            raise DriveLogError(f"{where}: {bad}") from None
    return times, paths


def _assign_references(
    scan: _Scan, ref_ns: np.ndarray, paths: list[ReferencePath], log_ns: np.ndarray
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
        if k == 0 or scan.reference[j][1] != scan.reference[message[k - 1]][1]:
            new[k] = True
            references.append(paths[j])
    return references, np.cumsum(new, dtype=np.int64) - 1


def load_drive_log(path: str | os.PathLike[str]) -> DriveLog:
    """Read and validate a drive log; any problem is one DriveLogError naming file, channel, sample.

    Messages on other channels are ignored, so a drive log may live inside a bigger recording.
    """
    source = str(path)
    scan = _Scan()
    try:
        with open(path, "rb") as stream:
            size = os.fstat(stream.fileno()).st_size
            for record in _records(stream, source, size):
                scan.add(record)
    except OSError as exc:
        raise DriveLogError(f"{source}: cannot read: {exc.strerror or exc}") from None
    _check_channels(scan, source)

    n = len(scan.vehicle)
    log_ns = np.empty(n, dtype=np.int64)
    values = np.empty((len(VEHICLE_FIELDS), n), dtype=np.float64)
    for k, (log_time, data) in enumerate(scan.vehicle):
        if log_time > _MAX_LOG_TIME_NS:
            raise DriveLogError(
                f"{source}: channel {VEHICLE_TOPIC}, sample {k} (log_time {log_time} ns): "
                f"log_time is beyond {_MAX_LOG_TIME_NS} ns"
            )
        log_ns[k] = log_time
        try:
            values[:, k] = _vehicle_sample(data)
        except _Bad as bad:
            raise DriveLogError(f"{source}: {_sample_where(k, log_ns)}: {bad}") from None
    ref_ns, paths = _parse_references(scan, source)
    references, reference_index = _assign_references(scan, ref_ns, paths, log_ns)
    columns = dict(zip(VEHICLE_FIELDS, values, strict=True))
    return _build_drive(source, log_ns, columns, references, reference_index, scan.metadata)


# --------------------------------------------------------------------------- writing


def _json_bytes(obj: Mapping[str, Any]) -> bytes:
    # Python floats print with repr, the shortest text that reads back exactly.
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _schema_bytes(schema: Mapping[str, Any]) -> bytes:
    return json.dumps(schema, sort_keys=True, separators=(",", ":")).encode("utf-8")


def _write_mcap(
    stream: IO[bytes],
    log_ns: np.ndarray,
    columns: Mapping[str, np.ndarray],
    references: Sequence[ReferencePath],
    reference_index: np.ndarray,
    metadata: Mapping[str, str],
    compression: CompressionType,
    chunk_size: int,
) -> None:
    writer = Writer(stream, chunk_size=chunk_size, compression=compression)
    writer.start(profile="", library=WRITER_LIBRARY)
    if metadata:
        writer.add_metadata(METADATA_NAME, dict(sorted(metadata.items())))
    vehicle_schema = writer.register_schema(
        VEHICLE_SCHEMA_NAME, SchemaEncoding.JSONSchema, _schema_bytes(VEHICLE_SCHEMA)
    )
    reference_schema = writer.register_schema(
        REFERENCE_SCHEMA_NAME, SchemaEncoding.JSONSchema, _schema_bytes(REFERENCE_SCHEMA)
    )
    vehicle = writer.register_channel(VEHICLE_TOPIC, MessageEncoding.JSON, vehicle_schema)
    reference = writer.register_channel(REFERENCE_TOPIC, MessageEncoding.JSON, reference_schema)

    # Reference j is published with the first sample it applies to, just before it.
    first_use = np.flatnonzero(np.diff(reference_index, prepend=-1)).tolist()
    published_at = {k: j for j, k in enumerate(first_use)}
    rows = zip(*(columns[name].tolist() for name in VEHICLE_FIELDS), strict=True)
    for k, (log_time, row) in enumerate(zip(log_ns.tolist(), rows, strict=True)):
        j = published_at.get(k)
        if j is not None:
            path = {name: getattr(references[j], name).tolist() for name in REFERENCE_FIELDS}
            writer.add_message(reference, log_time, _json_bytes(path), log_time, j)
        sample = dict(zip(VEHICLE_FIELDS, row, strict=True))
        writer.add_message(vehicle, log_time, _json_bytes(sample), log_time, k)
    writer.finish()


def write_drive_log(
    path: str | os.PathLike[str],
    drive: DriveLog,
    *,
    compression: Literal["zstd", "lz4", "none"] = "zstd",
    chunk_size: int = 1024 * 1024,
) -> None:
    """Write ``drive`` atomically; the same drive always gives the same bytes.

    Sample k is stored at ``start_time_ns + round(t[k] * 1e9)`` ns, so ``t`` keeps
    nanosecond resolution (a loaded or ``drive_from_arrays`` drive round-trips exactly).
    A drive the loader would refuse is refused here, before anything is written.
    """
    if compression not in _COMPRESSION:
        raise ValueError(
            f"compression must be one of {', '.join(_COMPRESSION)}, not {compression!r}"
        )
    target = Path(path)
    label = drive.source or MEMORY_SOURCE
    try:
        try:
            t = _float_array("t", drive.t)
            columns = {name: _float_array(name, getattr(drive, name)) for name in VEHICLE_FIELDS}
        except _Bad as bad:
            raise DriveLogError(f"{label}: channel {VEHICLE_TOPIC}: {bad}") from None
        references = [_float_reference(label, j, ref) for j, ref in enumerate(drive.references)]
        reference_index = np.asarray(drive.reference_index)
        log_ns = _log_times(label, t, drive.start_time_ns)
        _validate(label, log_ns, columns, references, reference_index, drive.metadata)
    except DriveLogError as exc:
        raise DriveLogError(f"{target}: not written: {exc}") from None

    def write(stream: IO[bytes]) -> None:
        _write_mcap(
            stream,
            log_ns,
            columns,
            references,
            reference_index,
            drive.metadata,
            _COMPRESSION[compression],
            chunk_size,
        )

    atomic_write(target, write)


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes, to tell which log a result was tuned on."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()

"""The drive-log file format: MCAP with JSON messages, read and written here.

A drive log holds the expert's samples on ``/lattune/vehicle``, the reference
path on ``/lattune/reference`` and free-text ``lattune`` metadata; see
``docs/drive_log_format.md``. Loading refuses anything unusable with one
:class:`DriveLogError` naming file, channel and sample, because a tuning run on
a silently repaired log would tune against data nobody recorded. The few repairs
it does make (the samples before a truncation, the intact parts of a damaged file
when asked, segments split at gaps and standstills) are each reported in
``DriveLog.notes``; ``docs/bad_logs.md`` lists every case. Writing is
byte-for-byte reproducible so that a generated log can be identified by its hash.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import stat
import struct
import sys
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Literal

import lz4.frame
import numpy as np
import zstandard
from mcap.opcode import Opcode
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from .atomic import atomic_write
from .drive import DriveLog
from .errors import DamagedLogError, DriveLogError
from .reference import ReferencePath
from .repair import (
    MIN_SEGMENT_DURATION,
    MIN_SEGMENT_SAMPLES,
    SplitPlan,
    enough_to_tune,
    plan_segments,
    segment,
)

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
# Beyond these a value is no measurement of a car on a road but a unit or encoding error.
MAX_ABS_D = 100.0  # m
MAX_ABS_KAPPA = 1.0  # 1/m, a turn radius of 1 m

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


_SHOWN_CHARS = 40  # how much of a name taken from the file a message quotes
_FIELDS_NAMED = 8  # how many fields a "field is missing" message lists


def _shown(text: str) -> str:
    """Text from the file (a topic, a field name) made safe for a one-line message.

    Control characters would break the line and a long name would drown the
    message, so such text appears as a shortened Python literal instead.
    """
    if len(text) > _SHOWN_CHARS or not text.isprintable():
        return _quoted(text)
    return text


def _quoted(text: str) -> str:
    """Text from the file as a Python literal, shortened: one line whatever it holds."""
    return repr(text[:_SHOWN_CHARS]) + ("…" if len(text) > _SHOWN_CHARS else "")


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
    for name, limit, unit in (("d", MAX_ABS_D, "m"), ("kappa", MAX_ABS_KAPPA, "1/m")):
        bad = np.flatnonzero(np.abs(columns[name]) > limit)
        if bad.size:
            k = int(bad[0])
            raise DriveLogError(
                f"{source}: {_sample_where(k, log_ns)}: field '{name}' is "
                f"{float(columns[name][k])!r} {unit}, beyond ±{limit:g} {unit}: not a plausible "
                "value (a unit or encoding error?)"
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
        j = int(reference_index[k])
        outside = (
            f"{source}: {_sample_where(k, log_ns)}: s={float(s[k])!r} m lies outside reference "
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
    notes: tuple[str, ...] = (),
    sha256: str | None = None,
) -> DriveLog:
    _validate(source, log_ns, columns, references, reference_index, metadata)
    return DriveLog(
        t=(log_ns - log_ns[0]) / 1e9,
        references=tuple(references),
        reference_index=reference_index,
        metadata=dict(metadata),
        source=source,
        start_time_ns=int(log_ns[0]),
        notes=notes,
        sha256=sha256,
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


# --------------------------------------------------------------------------- reading MCAP
#
# The file is read as a stream of records by this reader rather than by the mcap
# library's: a crashed logger's file must be readable up to the byte where it ends,
# a damaged chunk must not hide the chunks after it, and no declared size may make
# the loader allocate more than LoadLimits allows, none of which the library's
# readers offer. Only the records a drive log needs are decoded; the summary
# section after DataEnd is never needed, because every message is in the data section.


@dataclass(frozen=True)
class LoadLimits:
    """Caps that keep a broken or hostile file from taking unbounded memory or time.

    ``max_record_bytes`` bounds every record the loader holds in memory (a message,
    channel, metadata or chunk record) and every chunk's decompressed contents;
    ``max_decompressed_bytes`` bounds the sum over all compressed chunks. Both are
    checked against the sizes a file declares before anything is read or
    decompressed, and decompression stops one byte past a chunk's declared size, so
    a header that lies cannot inflate either. Raise them for recordings with bigger
    chunks; peak memory is about three times ``max_record_bytes`` plus the drive's
    own messages.
    """

    max_record_bytes: int = 64 * 2**20
    max_decompressed_bytes: int = 2**30

    def __post_init__(self) -> None:
        for name in ("max_record_bytes", "max_decompressed_bytes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"LoadLimits.{name} must be a positive int, not {value!r}")


_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length of the body that follows
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log_time, publish_time
_CHUNK_HEAD = struct.Struct("<QQQI")  # message start/end time, uncompressed size and CRC
_CHANNEL_HEAD = struct.Struct("<HH")  # channel id, schema id
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
# Records read into memory (and so bounded by max_record_bytes); others are skipped in blocks.
_HELD = frozenset({Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK, Opcode.METADATA, Opcode.DATA_END})
_SKIP_BLOCK = 1 << 20
_ZSTD_WINDOW = (1 << 10, 1 << 31)  # the window sizes zstd accepts as a cap


class _Malformed(Exception):
    """Bytes that do not parse as the record they claim to be; the caller says where."""


def _record_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace("_", " ") + " record"
    except ValueError:
        return f"record with opcode 0x{opcode:02x}"


def _string(data: bytes, pos: int, stop: int) -> tuple[str, int]:
    """The length-prefixed UTF-8 string at ``pos`` and the position after it."""
    if pos + 4 > stop:
        raise _Malformed("a string's length runs past the end of the record")
    (length,) = _U32.unpack_from(data, pos)
    pos += 4
    if pos + length > stop:
        raise _Malformed(f"a {length}-byte string runs past the end of the record")
    try:
        return data[pos : pos + length].decode("utf-8"), pos + length
    except UnicodeDecodeError as exc:
        raise _Malformed(f"a string is not UTF-8 ({exc.reason})") from None


def _channel(data: bytes, pos: int, stop: int) -> tuple[int, str, str]:
    """Channel id, topic and message encoding of the channel record body data[pos:stop]."""
    if pos + _CHANNEL_HEAD.size > stop:
        raise _Malformed("the channel record is too short")
    channel_id, _schema_id = _CHANNEL_HEAD.unpack_from(data, pos)
    topic, pos = _string(data, pos + _CHANNEL_HEAD.size, stop)
    encoding, _ = _string(data, pos, stop)
    return channel_id, topic, encoding


def _message(data: bytes, pos: int, stop: int) -> tuple[int, int, bytes]:
    """Channel id, log_time and payload of the message record body data[pos:stop]."""
    if pos + _MESSAGE_HEAD.size > stop:
        raise _Malformed("the message record is too short")
    channel_id, _sequence, log_time, _publish_time = _MESSAGE_HEAD.unpack_from(data, pos)
    return channel_id, log_time, data[pos + _MESSAGE_HEAD.size : stop]


def _metadata(data: bytes) -> tuple[str, dict[str, str]]:
    """Name and entries of a metadata record body."""
    name, pos = _string(data, 0, len(data))
    if pos + 4 > len(data):
        raise _Malformed("the metadata record is too short")
    (length,) = _U32.unpack_from(data, pos)
    pos += 4
    end = pos + length
    if end > len(data):
        raise _Malformed(f"its {length}-byte map runs past the end of the record")
    entries = {}
    while pos < end:
        key, pos = _string(data, pos, end)
        value, pos = _string(data, pos, end)
        entries[key] = value
    return name, entries


_Parsed = tuple[int, int, Any]  # (opcode, channel id, log_time and payload or topic and encoding)


def _chunk_records(data: bytes, parsed: list[_Parsed]) -> None:
    """Append the channel and message records in a chunk's decompressed contents to ``parsed``.

    Raises _Malformed at the first record that does not parse or is cut off; what was
    parsed before it stays in ``parsed`` (the prefix a truncated chunk can still give).
    """
    pos, end = 0, len(data)
    while pos < end:
        if pos + _RECORD_HEAD.size > end:
            raise _Malformed(f"the record at chunk byte {pos} is cut off")
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        body = pos + _RECORD_HEAD.size
        stop = body + length
        if stop > end:
            raise _Malformed(f"the {_record_name(opcode)} at chunk byte {pos} is cut off")
        if opcode == Opcode.MESSAGE:
            channel_id, log_time, payload = _message(data, body, stop)
            parsed.append((opcode, channel_id, (log_time, payload)))
        elif opcode == Opcode.CHANNEL:
            channel_id, topic, encoding = _channel(data, body, stop)
            parsed.append((opcode, channel_id, (topic, encoding)))
        elif opcode == 0:
            raise _Malformed(f"chunk byte {pos} holds the reserved opcode 0x00")
        pos = stop


def _decompress(
    compression: str, data: bytes | memoryview, size: int, limits: LoadLimits
) -> tuple[bytes, str | None]:
    """At most ``size`` + 1 bytes of ``data`` decompressed, and what stopped it early, if anything.

    Reading one byte past the declared size is how a lying header shows itself without
    inflating the rest of a bomb. Input that simply ends (a truncated chunk) stops
    without an error; whatever decompressed until then is returned either way.
    """
    if compression == "":
        return bytes(data), None
    parts: list[bytes] = []
    got = 0
    try:
        if compression == "zstd":
            window = min(max(limits.max_record_bytes, _ZSTD_WINDOW[0]), _ZSTD_WINDOW[1])
            reader = zstandard.ZstdDecompressor(max_window_size=window).stream_reader(
                data, read_across_frames=True
            )
            while got <= size and (part := reader.read(min(size + 1 - got, _SKIP_BLOCK))):
                parts.append(part)
                got += len(part)
        elif compression == "lz4":
            decompressor = lz4.frame.LZ4FrameDecompressor()
            part = decompressor.decompress(data, max_length=min(size + 1, _SKIP_BLOCK))
            while part:
                parts.append(part)
                got += len(part)
                if got > size or decompressor.eof or decompressor.needs_input:
                    break
                part = decompressor.decompress(b"", max_length=min(size + 1 - got, _SKIP_BLOCK))
        else:
            return b"", (
                f"its compression {_quoted(compression)} is not supported (zstd, lz4 or none)"
            )
    except (zstandard.ZstdError, RuntimeError) as exc:  # lz4 reports corrupt frames as RuntimeError
        return b"".join(parts), f"it does not decompress ({compression}: {exc})"
    return b"".join(parts), None


@dataclass(frozen=True)
class _Damage:
    """A part of the file whose messages are lost; ``samples_before`` intact samples precede it.

    ``samples_before`` is None where the damage cannot be located (a data-section CRC).
    """

    what: str
    reason: str
    samples_before: int | None
    log_times: tuple[int, int] | None = None  # as the chunk header declares them


class _Scan:
    """One pass over a file: our channels' messages, the metadata, and what was lost or missing."""

    def __init__(self, source: str, size: int, limits: LoadLimits) -> None:
        self.source = source
        self.size = size
        self.limits = limits
        self.channels: dict[int, tuple[str, str]] = {}  # id → (topic, message encoding)
        self.vehicle: list[tuple[int, bytes]] = []
        self.reference: list[tuple[int, bytes]] = []
        self._route: dict[int, list[tuple[int, bytes]]] = {}
        self.metadata: dict[str, str] = {}
        self.damage: list[_Damage] = []
        self.truncation: str | None = None  # where and how the file ends without a footer
        self.unterminated = False  # the data section is complete but the footer is missing
        self.decompressed = 0
        self.sha256: str | None = None  # of the file's bytes as this scan read them

    def topics(self) -> list[str]:
        return list(dict.fromkeys(topic for topic, _ in self.channels.values()))

    def _add_channel(self, channel_id: int, topic: str, encoding: str) -> None:
        self.channels[channel_id] = (topic, encoding)
        if topic == VEHICLE_TOPIC:
            self._route[channel_id] = self.vehicle
        elif topic == REFERENCE_TOPIC:
            self._route[channel_id] = self.reference
        else:
            self._route.pop(channel_id, None)

    def _add_message(self, channel_id: int, log_time: int, payload: bytes) -> None:
        target = self._route.get(channel_id)
        if target is not None:
            target.append((log_time, payload))

    def _damaged(self, what: str, reason: str, log_times: tuple[int, int] | None = None) -> None:
        self.damage.append(_Damage(what, reason, len(self.vehicle), log_times))

    def _too_big(self, what: str, declared: int, of: str = "") -> None:
        limit = self.limits.max_record_bytes
        raise DriveLogError(
            f"{self.source}: the {what} declares {declared} bytes{of}, more than "
            f"LoadLimits.max_record_bytes ({limit} bytes) allows: a corrupt size, or pass "
            "limits=LoadLimits(max_record_bytes=...) to read bigger records"
        )

    def read(self, stream: IO[bytes]) -> None:
        """Read the data section record by record, until DataEnd, the footer or the damage."""
        magic = stream.read(len(_MAGIC))
        if magic != _MAGIC:
            if _MAGIC.startswith(magic):
                raise DriveLogError(
                    f"{self.source}: not a valid MCAP file: it ends early (truncated, or still "
                    "being written)"
                )
            raise DriveLogError(
                f"{self.source}: not a valid MCAP file: it does not start (or end) with the MCAP "
                "magic bytes"
            )
        stream.seek(max(self.size - len(_MAGIC), len(_MAGIC)))
        complete = stream.read(len(_MAGIC)) == _MAGIC  # a finished file ends with the magic
        stream.seek(len(_MAGIC))
        pos, crc = len(_MAGIC), zlib.crc32(_MAGIC)
        while True:
            crc_before = crc
            head = stream.read(_RECORD_HEAD.size)
            if len(head) < _RECORD_HEAD.size:
                where = f"inside a record header at byte {pos}" if head else "after a whole record"
                self._truncated(pos, complete, where)
                return
            opcode, length = _RECORD_HEAD.unpack(head)
            crc = zlib.crc32(head, crc)
            body_at = pos + _RECORD_HEAD.size
            if opcode == 0:  # reserved; where a record should start, it means zeros or garbage
                if not complete and _only_zeros(stream):
                    self.truncation = (
                        f"truncated at byte {pos} (no footer; the remaining {self.size - pos} "
                        "bytes are zeros)"
                    )
                else:
                    self._damaged(f"the file from byte {pos} on", "it holds no valid record there")
                return
            if opcode in _HELD and length > self.limits.max_record_bytes:
                self._too_big(f"{_record_name(opcode)} at byte {pos}", length)
            if length > self.size - body_at:
                if complete:
                    self._damaged(
                        f"the file from byte {pos} on",
                        f"the {_record_name(opcode)} there declares {length} bytes, more than "
                        f"the {self.size - body_at} left in the file",
                    )
                    return
                if opcode == Opcode.CHUNK:
                    self._chunk(stream.read(self.size - body_at), pos, complete=False)
                self._truncated(pos, complete, f"inside a {_record_name(opcode)} from byte {pos}")
                return
            if opcode == Opcode.FOOTER:
                return
            if opcode not in _HELD:
                crc = _skip(stream, length, crc)
            else:
                body = stream.read(length)
                if len(body) < length:  # the file shrank while being read
                    self._truncated(pos, False, f"inside a {_record_name(opcode)} from byte {pos}")
                    return
                if opcode == Opcode.DATA_END:
                    self._data_end(body, crc_before)
                    self.unterminated = not complete
                    return
                crc = zlib.crc32(body, crc)
                self._record(opcode, body, pos)
            pos = body_at + length

    def _truncated(self, pos: int, complete: bool, where: str) -> None:
        if complete:  # the end is there, so the records before it are what is broken
            self._damaged(f"the file from byte {pos} on", "a record there is cut off")
        else:
            self.truncation = f"truncated at byte {self.size} (no footer; {where})"

    def _record(self, opcode: int, body: bytes, pos: int) -> None:
        if opcode == Opcode.CHUNK:
            self._chunk(body, pos, complete=True)
            return
        try:
            if opcode == Opcode.MESSAGE:
                self._add_message(*_message(body, 0, len(body)))
            elif opcode == Opcode.CHANNEL:
                self._add_channel(*_channel(body, 0, len(body)))
            else:
                name, entries = _metadata(body)
                if name == METADATA_NAME:
                    self.metadata.update(entries)
        except _Malformed as bad:
            self._damaged(f"the {_record_name(opcode)} at byte {pos}", str(bad))

    def _data_end(self, body: bytes, crc: int) -> None:
        stored = _U32.unpack_from(body)[0] if len(body) >= _U32.size else 0
        if stored and stored != crc and not self.damage:  # damage found already explains it
            reason = (
                f"crc validation failed (stored {stored:#010x}, computed {crc:#010x}); the "
                "damage is in bytes no chunk CRC covers, so which samples it hit is unknown"
            )
            self.damage.append(_Damage("the data section", reason, None))

    def _chunk(self, body: bytes, pos: int, *, complete: bool) -> None:
        """Decode a chunk: a whole one must check out entirely, a cut-off one gives its prefix."""
        what = f"chunk at byte {pos}"
        try:
            start, end, size, stored_crc = _CHUNK_HEAD.unpack_from(body)
            compression, at = _string(body, _CHUNK_HEAD.size, len(body))
            (length,) = _U64.unpack_from(body, at)
        except (struct.error, _Malformed):
            if complete:
                self._damaged(what, "its header is cut off or malformed")
            return  # a chunk cut off inside its header has nothing to recover
        at += _U64.size
        if size > self.limits.max_record_bytes:
            self._too_big(what, size, " once decompressed")
        if compression:
            if self.decompressed + size > self.limits.max_decompressed_bytes:
                raise DriveLogError(
                    f"{self.source}: the {what} would decompress to {size} more bytes, beyond "
                    f"the {self.limits.max_decompressed_bytes} bytes "
                    "LoadLimits.max_decompressed_bytes allows for the whole file: a "
                    "decompression bomb, or pass limits=LoadLimits(max_decompressed_bytes=...)"
                )
            self.decompressed += size
        data, error = _decompress(
            compression, memoryview(body)[at : at + length], size, self.limits
        )
        parsed: list[_Parsed] = []
        if complete:
            if error is None and at + length > len(body):
                error = f"its {length} bytes of records run past the end of the record"
            if error is None and len(data) != size:
                more = "more" if len(data) > size else f"only {len(data)}"
                error = f"it decompresses to {more} than its declared {size} bytes"
            crc = zlib.crc32(data) if error is None and stored_crc else stored_crc
            if crc != stored_crc:
                error = f"crc validation failed (stored {stored_crc:#010x}, computed {crc:#010x})"
            if error is None:
                try:
                    _chunk_records(data, parsed)
                except _Malformed as bad:
                    error = str(bad)
            if error is not None:
                self._damaged(what, error, (start, end))
                return
        else:
            with contextlib.suppress(_Malformed):  # the cut-off record ends the usable prefix
                _chunk_records(data, parsed)
        for opcode, channel_id, fields in parsed:
            if opcode == Opcode.MESSAGE:
                self._add_message(channel_id, *fields)
            else:
                self._add_channel(channel_id, *fields)


def _skip(stream: IO[bytes], length: int, crc: int) -> int:
    """Read past a record the loader does not need, in bounded blocks; the updated CRC."""
    while length > 0:
        block = stream.read(min(length, _SKIP_BLOCK))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        length -= len(block)
    return crc


def _only_zeros(stream: IO[bytes]) -> bool:
    """Whether the rest of the file is zero bytes, as a preallocated file left by a crash is."""
    while block := stream.read(_SKIP_BLOCK):
        if block.count(0) != len(block):
            return False
    return True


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
    except ValueError:  # Python refuses integers longer than sys.get_int_max_str_digits()
        raise _Bad(
            f"payload is not valid JSON (an integer of more than {sys.get_int_max_str_digits()} "
            "digits)"
        ) from None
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


def _listed(names: Sequence[str], shown: int) -> str:
    """The first ``shown`` names, made safe, and how many more there are."""
    more = len(names) - shown
    return ", ".join(_shown(n) for n in names[:shown]) + (f" and {more} more" if more > 0 else "")


def _field(obj: dict[str, Any], name: str) -> Any:
    if name not in obj:
        present = _listed(sorted(obj), _FIELDS_NAMED) or "none"
        raise _Bad(f"field '{name}' is missing (fields present: {present})")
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


class _HashingReader:
    """A file opened for reading that hashes its bytes in order as the loader reads them.

    Reads past the hashed prefix (the check of the file's last bytes) are not
    hashed; :meth:`hexdigest` hashes whatever the loader did not read from the
    same open file, so the digest is of the bytes this one opening saw.
    """

    def __init__(self, stream: IO[bytes]) -> None:
        self._stream = stream
        self._digest = hashlib.sha256()
        self._hashed = 0

    def read(self, size: int = -1) -> bytes:
        pos = self._stream.tell()
        data = self._stream.read(size)
        if pos <= self._hashed < pos + len(data):
            self._digest.update(data[self._hashed - pos :])
            self._hashed = pos + len(data)
        return data

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        return self._stream.seek(offset, whence)

    def tell(self) -> int:
        return self._stream.tell()

    def hexdigest(self) -> str:
        self._stream.seek(self._hashed)
        while self.read(1 << 20):
            pass
        return self._digest.hexdigest()


def _scan(path: str | os.PathLike[str], limits: LoadLimits) -> _Scan:
    """Read the file the user named (and nothing else) into a _Scan, hashing it on the way."""
    source = str(path)
    try:
        with open(path, "rb") as raw:
            info = os.fstat(raw.fileno())
            if not stat.S_ISREG(info.st_mode):
                raise DriveLogError(f"{source}: cannot read: not a regular file")
            scan = _Scan(source, info.st_size, limits)
            stream = _HashingReader(raw)
            scan.read(stream)
            scan.sha256 = stream.hexdigest()
    except OSError as exc:
        raise DriveLogError(f"{source}: cannot read: {exc.strerror or exc}") from None
    return scan


def _check_vehicle_channel(scan: _Scan) -> None:
    topics = scan.topics()
    if VEHICLE_TOPIC in topics or (not topics and scan.truncation):
        return  # a file cut off before its channels is reported as truncated, not as foreign
    has = f"it has {_listed(topics, _CHANNELS_NAMED)}" if topics else "it has no channels"
    unread = ""
    if scan.damage:
        unread = f"; part of it is unreadable: {scan.damage[0].what} is damaged"
        unread += f" ({scan.damage[0].reason})"
    elif scan.truncation:
        unread = f"; it is {scan.truncation}"
    raise DriveLogError(
        f"{scan.source}: not a lattune drive log: no channel {VEHICLE_TOPIC} ({has}){unread}"
    )


def _check_channels(scan: _Scan) -> None:
    source = scan.source
    topics = scan.topics()
    if REFERENCE_TOPIC not in topics:
        raise DriveLogError(
            f"{source}: channel {REFERENCE_TOPIC} is missing; a drive log needs its reference path"
        )
    for topic, encoding in scan.channels.values():
        if topic in (VEHICLE_TOPIC, REFERENCE_TOPIC) and encoding != MessageEncoding.JSON:
            raise DriveLogError(
                f"{source}: channel {topic}: message encoding is {_quoted(encoding)}, "
                f"expected '{MessageEncoding.JSON}'"
            )
    if not scan.reference:
        raise DriveLogError(f"{source}: channel {REFERENCE_TOPIC} has no messages")


def _sample_times(scan: _Scan) -> np.ndarray:
    """The vehicle messages' log_time as int64 ns (a u64 beyond int64 is refused)."""
    log_ns = np.array([log_time for log_time, _ in scan.vehicle], dtype=np.uint64)
    beyond = np.flatnonzero(log_ns > _MAX_LOG_TIME_NS)
    if beyond.size:
        k = int(beyond[0])
        raise DriveLogError(
            f"{scan.source}: channel {VEHICLE_TOPIC}, sample {k} (log_time {int(log_ns[k])} ns): "
            f"log_time is beyond {_MAX_LOG_TIME_NS} ns"
        )
    return log_ns.astype(np.int64)


def _intact_sample(k: int, log_ns: np.ndarray) -> str:
    return f"{k} (t={(int(log_ns[k]) - int(log_ns[0])) / 1e9:.3f} s)"


def _damage_text(damage: _Damage, log_ns: np.ndarray) -> str:
    """What is damaged, why, and which times it held: by its header and by the samples around it."""
    text = f"{damage.what} is damaged: {damage.reason}"
    n, k = len(log_ns), damage.samples_before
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


def _refuse_damage(scan: _Scan, log_ns: np.ndarray) -> None:
    """Without use_intact, damage is the first thing to report: it may explain everything else."""
    if scan.damage:
        more = len(scan.damage) - 1
        raise DamagedLogError(
            f"{scan.source}: {_damage_text(scan.damage[0], log_ns)}"
            + (f" (and {more} more damaged part(s))" if more else "")
            + "; refusing to tune on a damaged log",
            "use the intact parts with --use-intact (use_intact=True in Python)",
        )


def _recovery_notes(scan: _Scan, log_ns: np.ndarray) -> list[str]:
    """Notes on what was skipped or missing; a DriveLogError if too little is left."""
    source = scan.source
    notes = [
        f"{source}: use_intact: {_damage_text(damage, log_ns)}; "
        + (
            "its samples are left out"
            if damage.samples_before is not None
            else "tuning on it as is"
        )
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
    scan = _scan(path, limits or LoadLimits())
    source = scan.source
    log_ns = _sample_times(scan)
    if not use_intact:
        _refuse_damage(scan, log_ns)
    _check_vehicle_channel(scan)
    notes = _recovery_notes(scan, log_ns)
    _check_channels(scan)
    values = np.empty((len(VEHICLE_FIELDS), len(log_ns)), dtype=np.float64)
    for k, (_, data) in enumerate(scan.vehicle):
        try:
            values[:, k] = _vehicle_sample(data)
        except _Bad as bad:
            raise DriveLogError(f"{source}: {_sample_where(k, log_ns)}: {bad}") from None
    ref_ns, paths = _parse_references(scan, source)
    references, reference_index = _assign_references(scan, ref_ns, paths, log_ns)
    columns = dict(zip(VEHICLE_FIELDS, values, strict=True))
    return _build_drive(
        source,
        log_ns,
        columns,
        references,
        reference_index,
        scan.metadata,
        tuple(notes),
        sha256=scan.sha256,
    )


def _listing(items: Sequence[str], shown: int = 3) -> str:
    more = len(items) - shown
    return "; ".join(items[:shown]) + (f"; and {more} more" if more > 0 else "")


def _split(drive: DriveLog) -> tuple[list[DriveLog], SplitPlan]:
    """The drive's segments (see :mod:`lattune_core.repair`), each noting how it was cut."""
    source = drive.source
    plan = plan_segments(drive.t, drive.v)
    if not plan.cuts:
        return [drive], plan
    cut_notes = [cut.note for cut in plan.cuts] + [f"dropped {text}" for text in plan.dropped]
    if not plan.segments:
        raise DriveLogError(
            f"{source}: channel {VEHICLE_TOPIC}: nothing is left to tune on once the log is "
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
    return _split(_load_whole(path, use_intact, limits))[0]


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
    segments, plan = _split(_load_whole(path, use_intact, limits))
    if len(segments) > 1:
        cut = plan.cuts[0]
        more = f" and {len(plan.cuts) - 1} more place(s)" if len(plan.cuts) > 1 else ""
        raise DriveLogError(
            f"{segments[0].source}: channel {VEHICLE_TOPIC}: the drive has to be split into "
            f"{len(segments)} segments, at {cut.text}{more}; load_drive_segments() gives "
            "the segments to tune on"
        )
    return segments[0]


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

"""Writing a drive in the lattune layout, byte-for-byte reproducibly.

The same drive always gives the same bytes, so that a generated log can be
identified by its hash; see ``docs/drive_log_format.md``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from ..atomic import atomic_write
from ..drive import DriveLog
from ..errors import DriveLogError
from ..reference import ReferencePath
from .lattune_layout import (
    REFERENCE_SCHEMA,
    REFERENCE_SCHEMA_NAME,
    VEHICLE_SCHEMA,
    VEHICLE_SCHEMA_NAME,
)
from .validate import (
    MEMORY_SOURCE,
    METADATA_NAME,
    REFERENCE_FIELDS,
    REFERENCE_TOPIC,
    STEER_FIELD,
    VEHICLE_FIELDS,
    VEHICLE_TOPIC,
    Bad,
    float_array,
    float_reference,
    log_times,
    validate,
)

# Fixed so that the same drive always gives the same bytes (the mcap default names
# the library version, which would change the hash on every mcap upgrade).
WRITER_LIBRARY = "lattune"
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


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
    fields = [name for name in (*VEHICLE_FIELDS, STEER_FIELD) if name in columns]
    rows = zip(*(columns[name].tolist() for name in fields), strict=True)
    for k, (log_time, row) in enumerate(zip(log_ns.tolist(), rows, strict=True)):
        j = published_at.get(k)
        if j is not None:
            path = {name: getattr(references[j], name).tolist() for name in REFERENCE_FIELDS}
            writer.add_message(reference, log_time, _json_bytes(path), log_time, j)
        sample = dict(zip(fields, row, strict=True))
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
            t = float_array("t", drive.t)
            columns = {name: float_array(name, getattr(drive, name)) for name in VEHICLE_FIELDS}
            if drive.steer is not None:  # the steering report: kept, its cost channel too
                columns[STEER_FIELD] = float_array(STEER_FIELD, drive.steer)
        except Bad as bad:
            raise DriveLogError(f"{label}: channel {VEHICLE_TOPIC}: {bad}") from None
        references = [float_reference(label, j, ref) for j, ref in enumerate(drive.references)]
        reference_index = np.asarray(drive.reference_index)
        log_ns = log_times(label, t, drive.start_time_ns)
        validate(label, log_ns, columns, references, reference_index, drive.metadata)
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

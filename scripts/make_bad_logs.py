"""Regenerate the bad-log corpus: ``python scripts/make_bad_logs.py [--out DIR]``.

Each file in ``tests/bad_logs/`` is one way a real drive log goes wrong (a logger
that crashed, a disk that filled, a damaged chunk, a tool that writes another
layout, a sensor that dropped out, ...); ``docs/bad_logs.md`` says what the loader
does with each and ``tests/test_bad_logs.py`` checks exactly that. The files are
assembled record by record from fixed numbers, with no compressor, clock or random
generator involved (the two zstd bombs are hand-made frames of RLE blocks), so the
bytes are the same on every machine and every run; the test regenerates them and
compares.
"""

from __future__ import annotations

import argparse
import json
import struct
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from mcap.data_stream import RecordBuilder
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "tests" / "bad_logs"
MAGIC = b"\x89MCAP0\r\n"
START_NS = 1_700_000_000_000_000_000
DT_NS = 80_000_000  # 12.5 Hz, like the test track
SAMPLES = 100
PER_CHUNK = 20  # so that damage can hit one chunk in the middle
VEHICLE, REFERENCE = 1, 2  # channel ids
GIB = 2**30

Sample = dict[str, Any]


# --------------------------------------------------------------------------- content


def samples(n: int = SAMPLES, *, speed: Sequence[float] | None = None) -> list[Sample]:
    """A calm drive along ``reference()``: 12 m/s, a slow ±0.1 m weave, on a gentle left curve.

    Only exact decimal arithmetic, so no platform's libm can change a digit.
    """
    v = list(speed) if speed is not None else [12.0] * n
    out, s = [], 5.0
    for k in range(n):
        weave = abs(k % 40 - 20) - 10  # a triangle wave, -10..10
        out.append(
            {
                "s": s,
                "v": v[k],
                "d": round(0.01 * weave, 4),
                "theta": round(0.002 * s + 0.0005 * weave, 6),
                "kappa": 0.002,
            }
        )
        s = round(s + v[k] * DT_NS / 1e9, 4)
    return out


def reference(length: float = 300.0) -> dict[str, list[float]]:
    s = [10.0 * i for i in range(int(length / 10) + 1)]
    return {"s": s, "theta": [round(0.002 * x, 6) for x in s], "kappa": [0.002] * len(s)}


def times(n: int = SAMPLES) -> list[int]:
    return [START_NS + k * DT_NS for k in range(n)]


def payload(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


# --------------------------------------------------------------------------- records


def record(rec: McapRecord) -> bytes:
    builder = RecordBuilder()
    rec.write(builder)
    return builder.end()


def channel(channel_id: int, topic: str, encoding: str, schema_id: int) -> Channel:
    return Channel(
        id=channel_id, topic=topic, message_encoding=encoding, metadata={}, schema_id=schema_id
    )


def message(channel: int, log_time: int, data: bytes, sequence: int = 0) -> Message:
    return Message(
        channel_id=channel, log_time=log_time, data=data, publish_time=log_time, sequence=sequence
    )


def chunk(
    messages: Sequence[Message], *, compression: str = "", data: bytes | None = None
) -> Chunk:
    """A chunk of ``messages``, stored as they are unless ``data`` replaces its contents."""
    records = b"".join(record(m) for m in messages)
    return Chunk(
        compression=compression,
        data=records if data is None else data,
        message_start_time=min(m.log_time for m in messages),
        message_end_time=max(m.log_time for m in messages),
        uncompressed_crc=zlib.crc32(records),
        uncompressed_size=len(records),
    )


def opening(*, profile: str = "", channels: Sequence[Channel] | None = None) -> list[bytes]:
    """Magic, header, schemas and channels: what every file starts with."""
    if channels is None:
        channels = [
            channel(VEHICLE, "/lattune/vehicle", "json", 1),
            channel(REFERENCE, "/lattune/reference", "json", 2),
        ]
    schemas = [
        Schema(id=1, data=b'{"type":"object"}', encoding="jsonschema", name="lattune.VehicleState"),
        Schema(
            id=2, data=b'{"type":"object"}', encoding="jsonschema", name="lattune.ReferencePath"
        ),
    ]
    head = record(Header(profile=profile, library="lattune make_bad_logs"))
    return [MAGIC, head, *(record(r) for r in schemas), *(record(c) for c in channels)]


def closing(data_crc: int = 0) -> list[bytes]:
    return [
        record(DataEnd(data_crc)),
        record(Footer(summary_start=0, summary_offset_start=0, summary_crc=0)),
        MAGIC,
    ]


def drive_messages(
    vehicle: Sequence[Sample | bytes],
    log_times: Sequence[int] | None = None,
    ref: dict[str, list[float]] | None = None,
) -> list[Message]:
    """The reference at the first sample's time, then one message per sample."""
    log_times = times(len(vehicle)) if log_times is None else log_times
    first = [message(REFERENCE, log_times[0], payload(ref or reference()))]
    return first + [
        message(VEHICLE, t, v if isinstance(v, bytes) else payload(v), k)
        for k, (t, v) in enumerate(zip(log_times, vehicle, strict=True))
    ]


def chunks_of(messages: Sequence[Message]) -> list[Chunk]:
    """PER_CHUNK samples to a chunk (the first also holds the reference)."""
    size = PER_CHUNK + 1
    return [chunk(messages[:size])] + [
        chunk(messages[i : i + PER_CHUNK]) for i in range(size, len(messages), PER_CHUNK)
    ]


def mcap(chunks: Sequence[Chunk], *, metadata: bool = True) -> bytes:
    parts = opening()
    if metadata:
        parts.append(record(Metadata(name="lattune", metadata={"vehicle": "corpus car"})))
    return b"".join([*parts, *(record(c) for c in chunks), *closing()])


def drive_log(
    vehicle: Sequence[Sample | bytes] | None = None,
    log_times: Sequence[int] | None = None,
    ref: dict[str, list[float]] | None = None,
) -> bytes:
    return mcap(
        chunks_of(drive_messages(samples() if vehicle is None else vehicle, log_times, ref))
    )


def chunk_offsets(data: bytes) -> list[int]:
    """Byte offsets of the top-level chunk records, found by walking the records."""
    offsets, pos = [], len(MAGIC)
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x06:
            offsets.append(pos)
        if opcode == 0x02:
            break
        pos += 9 + length
    return offsets


def rle_zstd_frame(total: int, byte: int = 0) -> bytes:
    """A zstd frame of ``total`` copies of ``byte``, in RLE blocks of 128 KiB, 4 bytes each.

    The frame header gives no content size, so only decompressing reveals it.
    """
    block = 128 * 1024
    parts = [b"\x28\xb5\x2f\xfd", b"\x00", b"\x38"]  # magic, no content size, 128 KiB window
    while total > 0:
        size = min(block, total)
        total -= size
        parts.append(((size << 3) | (1 << 1) | (total == 0)).to_bytes(3, "little"))
        parts.append(bytes([byte]))
    return b"".join(parts)


# --------------------------------------------------------------------------- cases


def with_sample(k: int, **fields: Any) -> list[Sample]:
    vehicle = samples()
    vehicle[k] = {**vehicle[k], **fields}
    return vehicle


def without_field(k: int, name: str) -> list[Sample]:
    vehicle = samples()
    vehicle[k] = {key: value for key, value in vehicle[k].items() if key != name}
    return vehicle


def standstill(first: int, last: int, n: int = SAMPLES, still: float = 0.0) -> list[Sample]:
    speed = [still if first <= k <= last else 12.0 for k in range(n)]
    return samples(n, speed=speed)


def shifted_times(k: int, by_ns: int) -> list[int]:
    """Sample k and all after it delayed by ``by_ns`` (a sensor dropout)."""
    return [t + (by_ns if i >= k else 0) for i, t in enumerate(times())]


def truncated(fraction_into_chunk: float, chunk_index: int) -> bytes:
    data = drive_log()
    at = chunk_offsets(data)[chunk_index]
    length = struct.unpack_from("<Q", data, at + 1)[0]
    return data[: at + int(fraction_into_chunk * length)]


def zero_tail() -> bytes:
    data = drive_log()
    return data[: chunk_offsets(data)[3]] + bytes(4096)


def after_data_section() -> bytes:
    data = drive_log()
    return data[: data.rindex(record(DataEnd(0))) + len(record(DataEnd(0)))]


def replace_chunk(index: int, make: Callable[[Chunk], Chunk]) -> bytes:
    chunks = chunks_of(drive_messages(samples()))
    chunks[index] = make(chunks[index])
    return mcap(chunks)


def crc_mismatch(original: Chunk) -> Chunk:
    """One digit changed: the JSON still parses, only the CRC can tell."""
    damaged = original.data.replace(b'"v":12.0', b'"v":42.0', 1)
    return Chunk(**{**vars(original), "data": damaged})


def undecodable(original: Chunk) -> Chunk:
    return Chunk(**{**vars(original), "compression": "zstd"})  # plain records, not a zstd frame


def lying_bomb(original: Chunk) -> Chunk:
    return Chunk(**{**vars(original), "compression": "zstd", "data": rle_zstd_frame(GIB)})


def honest_bomb(original: Chunk) -> Chunk:
    total = GIB + 128 * 1024
    return Chunk(
        **{
            **vars(original),
            "compression": "zstd",
            "data": rle_zstd_frame(total),
            "uncompressed_size": total,
            "uncompressed_crc": 0,
        }
    )


def gigantic_record() -> bytes:
    data = drive_log()
    at = chunk_offsets(data)[2]
    fake = struct.pack("<BQ", 0x05, 2**40) + struct.pack("<HIQQ", VEHICLE, 0, START_NS, START_NS)
    return data[:at] + fake + data[at:]


def corrupt_length() -> bytes:
    """Chunk 2's record length overwritten: the file is complete, the framing is not."""
    data = bytearray(drive_log())
    at = chunk_offsets(bytes(data))[2]
    struct.pack_into("<Q", data, at + 1, 10**6)
    return bytes(data)


def rosbag_like() -> bytes:
    channels = [
        channel(1, "/rosout", "cdr", 1),
        channel(2, "/tf", "cdr", 2),
        channel(3, "/parameter_events", "cdr", 1),
    ]
    messages = [
        message(1 + k % 3, START_NS + k * DT_NS, bytes([0, 1, 0, 0]) + bytes(range(k, k + 12)))
        for k in range(30)
    ]
    return b"".join(
        [*opening(profile="ros2", channels=channels), record(chunk(messages)), *closing()]
    )


def unchunked_data_crc() -> bytes:
    """Messages outside chunks and a data-section CRC; one digit changed after the CRC was taken."""
    messages = drive_messages(samples())
    body = b"".join([*opening(), *(record(m) for m in messages)])
    crc = zlib.crc32(body)
    damaged = body.replace(b'"d":0.05', b'"d":0.95', 1)
    return b"".join([damaged, *closing(crc)])


def huge_integer() -> list[Sample | bytes]:
    vehicle: list[Sample | bytes] = list(samples())
    vehicle[12] = b'{"s":1' + b"0" * 5000 + b',"v":12.0,"d":0.0,"theta":0.0,"kappa":0.002}'
    return vehicle


def no_reference() -> bytes:
    channels = [channel(VEHICLE, "/lattune/vehicle", "json", 1)]
    vehicle = [
        message(VEHICLE, t, payload(v), k)
        for k, (t, v) in enumerate(zip(times(), samples(), strict=True))
    ]
    return b"".join([*opening(channels=channels), record(chunk(vehicle)), *closing()])


def wrong_encoding() -> bytes:
    channels = [
        channel(VEHICLE, "/lattune/vehicle", "cdr", 1),
        channel(REFERENCE, "/lattune/reference", "json", 2),
    ]
    messages = drive_messages(samples())
    return b"".join([*opening(channels=channels), record(chunk(messages)), *closing()])


def not_increasing_reference() -> dict[str, list[float]]:
    ref = reference()
    ref["s"][7] = ref["s"][6]
    return ref


CASES: dict[str, Callable[[], bytes]] = {
    "good.mcap": drive_log,
    # the file ends early, or its end is lost
    "truncated.mcap": lambda: truncated(0.55, 3),
    "truncated_early.mcap": lambda: truncated(0.6, 0),
    "zero_tail.mcap": zero_tail,
    "no_footer.mcap": after_data_section,
    # damage inside the file
    "crc_mismatch.mcap": lambda: replace_chunk(2, crc_mismatch),
    "undecodable_chunk.mcap": lambda: replace_chunk(2, undecodable),
    "corrupt_length.mcap": corrupt_length,
    "unchunked_data_crc.mcap": unchunked_data_crc,
    # resource bounds
    "gigantic_record.mcap": gigantic_record,
    "decompression_bomb.mcap": lambda: replace_chunk(2, lying_bomb),
    "huge_declared_chunk.mcap": lambda: replace_chunk(2, honest_bomb),
    # not a drive log
    "not_mcap.mcap": lambda: b"t,s,v,d,theta,kappa\n0.0,5.0,12.0,0.1,0.01,0.002\n",
    "empty.mcap": lambda: b"",
    "rosbag_like.mcap": rosbag_like,
    "no_reference.mcap": no_reference,
    "wrong_encoding.mcap": wrong_encoding,
    # content
    "missing_field.mcap": lambda: drive_log(without_field(37, "d")),
    "null_value.mcap": lambda: drive_log(with_sample(41, kappa=None)),
    "nan_value.mcap": lambda: drive_log(
        [
            payload(v) if k != 53 else payload(v).replace(b'"v":12.0', b'"v":NaN')
            for k, v in enumerate(samples())
        ]
    ),
    "huge_integer.mcap": lambda: drive_log(huge_integer()),
    "negative_speed.mcap": lambda: drive_log(with_sample(61, v=-0.4)),
    "absurd_d.mcap": lambda: drive_log(with_sample(17, d=250.0)),
    "absurd_kappa.mcap": lambda: drive_log(with_sample(23, kappa=5.7)),
    "duplicate_timestamps.mcap": lambda: drive_log(
        log_times=[t if k != 44 else times()[43] for k, t in enumerate(times())]
    ),
    "backwards_timestamps.mcap": lambda: drive_log(
        log_times=[t if k != 71 else times()[70] - 1_000_000 for k, t in enumerate(times())]
    ),
    "reference_not_increasing.mcap": lambda: drive_log(ref=not_increasing_reference()),
    "reference_too_short.mcap": lambda: drive_log(ref=reference(60.0)),
    # repairs: split into segments
    "gap.mcap": lambda: drive_log(log_times=shifted_times(50, 2_000_000_000)),
    "gap_short_tail.mcap": lambda: drive_log(log_times=shifted_times(96, 2_000_000_000)),
    "standstill_middle.mcap": lambda: drive_log(standstill(40, 79)),
    "standstill_start.mcap": lambda: drive_log(standstill(0, 29)),
    "standstill_only.mcap": lambda: drive_log(standstill(0, SAMPLES - 1, still=0.05)),
}


def write_corpus(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, build in CASES.items():
        path = out / name
        path.write_bytes(build())
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})"
    )
    args = parser.parse_args(argv)
    for path in write_corpus(args.out):
        print(f"{path.name:32} {path.stat().st_size:7} bytes")


if __name__ == "__main__":
    main()

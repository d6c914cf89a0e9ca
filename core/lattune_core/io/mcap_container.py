"""The MCAP container: records, chunks, limits and damage, whatever the messages hold.

The file is read as a stream of records by this reader rather than by the mcap
library's: a crashed logger's file must be readable up to the byte where it ends,
a damaged chunk must not hide the chunks after it, and no declared size may make
the loader allocate more than LoadLimits allows, none of which the library's
readers offer. The framing (opcode, length, chunk contents) and the decompression
are done here; each record's body is parsed by the mcap package's own record
classes, over a stream that refuses to read past the record, except the message
record's four fixed fields, unpacked in place (a bag holds tens of thousands of
messages; see :func:`_message`). The summary section
after DataEnd is never needed, because every message is in the data section.

A scan routes the messages of the topics it is given to their sinks (a callable
taking log_time and payload), counts the messages of every channel, and keeps
the header, channels, schemas and metadata it meets.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import stat
import struct
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import IO

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema

from ..errors import DriveLogError

Sink = Callable[[int, bytes], None]  # receives (log_time ns, payload) of one message

_SHOWN_CHARS = 40  # how much of a name taken from the file a message quotes


def shown(text: str, chars: int = _SHOWN_CHARS) -> str:
    """Text from the file (a topic, a field name) made safe for a one-line message.

    Control characters would break the line and a long name would drown the
    message, so such text appears as a Python literal shortened to ``chars``.
    """
    if len(text) > chars or not text.isprintable():
        return quoted(text, chars)
    return text


def quoted(text: str, chars: int = _SHOWN_CHARS) -> str:
    """Text from the file as a Python literal, shortened: one line whatever it holds."""
    return repr(text[:chars]) + ("…" if len(text) > chars else "")


def listed(names: Sequence[str], shown_count: int) -> str:
    """The first ``shown_count`` names, made safe, and how many more there are."""
    more = len(names) - shown_count
    return ", ".join(shown(n) for n in names[:shown_count]) + (
        f" and {more} more" if more > 0 else ""
    )


def mib(size: int) -> str:
    """A byte count in MiB, as the settings that raise a limit give it."""
    return f"{size / 2**20:g} MiB"


@dataclass(frozen=True)
class LoadLimits:
    """Caps that keep a broken or hostile file from taking unbounded memory or time.

    ``max_record_bytes`` bounds every record the loader holds in memory (a message,
    channel, schema, metadata or chunk record) and every chunk's decompressed
    contents; ``max_decompressed_bytes`` bounds the sum over all compressed chunks.
    Both are checked against the sizes a file declares before anything is read or
    decompressed, and decompression stops one byte past a chunk's declared size, so
    a header that lies cannot inflate either. Raise them for recordings with bigger
    chunks (the import settings' ``max_record_mb`` and ``max_decompressed_mb``, the CLI's
    ``--max-record-mb`` and ``--max-decompressed-mb``); peak memory is about three times
    ``max_record_bytes`` plus the drive's own messages.
    """

    max_record_bytes: int = 64 * 2**20
    max_decompressed_bytes: int = 2**30

    def __post_init__(self) -> None:
        for name in ("max_record_bytes", "max_decompressed_bytes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"LoadLimits.{name} must be a positive int, not {value!r}")


MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length of the body that follows
_U32 = struct.Struct("<I")
# Records read into memory (and so bounded by max_record_bytes); others are skipped in blocks.
_HELD = frozenset(
    {
        Opcode.HEADER,
        Opcode.SCHEMA,
        Opcode.CHANNEL,
        Opcode.MESSAGE,
        Opcode.CHUNK,
        Opcode.METADATA,
        Opcode.DATA_END,
    }
)
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log_time, publish_time
_SKIP_BLOCK = 1 << 20
_ZSTD_WINDOW = (1 << 10, 1 << 31)  # the window sizes zstd accepts as a cap


class _Malformed(Exception):
    """Bytes that do not parse as the record they claim to be; the caller says where."""


def record_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace("_", " ") + " record"
    except ValueError:
        return f"record with opcode 0x{opcode:02x}"


class _RecordStream(ReadDataStream):
    """mcap's stream, but a read past the end of the record is an error, not a short value.

    A cut-off chunk (``short_tail``) may end inside its last field, the compressed
    records, which then come back as far as they go.
    """

    def __init__(self, stream: IO[bytes], *, short_tail: bool = False) -> None:
        super().__init__(stream)
        self._short_tail = short_tail

    def read(self, length: int) -> bytes:
        try:
            data = super().read(length)
        except EndOfFile:
            raise _Malformed(f"a {length}-byte field runs past the end of the record") from None
        if len(data) < length and not self._short_tail:
            raise _Malformed(f"a {length}-byte field runs past the end of the record")
        return data


def _parse(opcode: int, body: bytes) -> Header | Schema | Channel | Message | Metadata:
    """The mcap record class instance of a whole record body."""
    if opcode == Opcode.MESSAGE:
        return _message(body, 0, len(body))
    stream = _RecordStream(io.BytesIO(body))
    try:
        reader = {
            Opcode.HEADER: Header.read,
            Opcode.SCHEMA: Schema.read,
            Opcode.CHANNEL: Channel.read,
            Opcode.METADATA: Metadata.read,
        }[opcode]
        return reader(stream)
    except UnicodeDecodeError as exc:
        raise _Malformed(f"a string is not UTF-8 ({exc.reason})") from None


def _message(data: bytes, start: int, stop: int) -> Message:
    """The message record whose body is ``data[start:stop]``: four fixed fields, then the payload.

    The one record a bag holds tens of thousands of, so it is read by one struct
    unpack in place (the fields Message.read reads, in its order) rather than field by
    field through a stream over a copy of the body.
    """
    if stop - start < _MESSAGE_HEAD.size:
        raise _Malformed("the message record is too short")
    channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, start)
    return Message(
        channel_id=channel_id,
        log_time=log_time,
        data=data[start + _MESSAGE_HEAD.size : stop],
        publish_time=publish_time,
        sequence=sequence,
    )


class _Window(io.RawIOBase):
    """At most ``length`` bytes of ``stream`` from where it is, with their running CRC."""

    def __init__(self, stream: IO[bytes], length: int, crc: int) -> None:
        self._stream = stream
        self.left = length
        self.crc = crc

    def readable(self) -> bool:
        return True

    def read(self, size: int = -1) -> bytes:
        size = self.left if size < 0 else min(size, self.left)
        data = self._stream.read(size)
        self.left -= len(data)
        self.crc = zlib.crc32(data, self.crc)
        return data

    def drain(self) -> None:
        while self.left > 0 and self.read(min(self.left, _SKIP_BLOCK)):
            pass


def _decompress(
    compression: str, data: bytes, size: int, limits: LoadLimits
) -> tuple[bytes, str | None]:
    """At most ``size`` + 1 bytes of ``data`` decompressed, and what stopped it early, if anything.

    Reading one byte past the declared size is how a lying header shows itself without
    inflating the rest of a bomb. Input that simply ends (a truncated chunk) stops
    without an error; whatever decompressed until then is returned either way.
    """
    if compression == "":
        return data, None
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
            supported = "zstd, lz4 or none"
            return b"", f"its compression {quoted(compression)} is not supported ({supported})"
    except (zstandard.ZstdError, RuntimeError) as exc:  # lz4 reports corrupt frames as RuntimeError
        return b"".join(parts), f"it does not decompress ({compression}: {exc})"
    return b"".join(parts), None


_InChunk = tuple[int, Channel | Message]


def _chunk_records(data: bytes, parsed: list[_InChunk]) -> None:
    """Append the channel and message records in a chunk's decompressed contents to ``parsed``.

    Raises _Malformed at the first record that does not parse or is cut off; what was
    parsed before it stays in ``parsed`` (the prefix a truncated chunk can still give).
    Schemas belong outside chunks in rosbag2 files but may sit inside: they are kept too.
    """
    pos, end = 0, len(data)
    while pos < end:
        if pos + _RECORD_HEAD.size > end:
            raise _Malformed(f"the record at chunk byte {pos} is cut off")
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        body = pos + _RECORD_HEAD.size
        stop = body + length
        if stop > end:
            raise _Malformed(f"the {record_name(opcode)} at chunk byte {pos} is cut off")
        if opcode == Opcode.MESSAGE:
            parsed.append((opcode, _message(data, body, stop)))
        elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
            parsed.append((opcode, _parse(opcode, data[body:stop])))
        elif opcode == 0:
            raise _Malformed(f"chunk byte {pos} holds the reserved opcode 0x00")
        pos = stop


@dataclass(frozen=True)
class Damage:
    """A part of the file whose messages are lost, and how many of each topic's precede it.

    ``counts_before`` is None where the damage cannot be located (a data-section CRC).
    """

    what: str
    reason: str
    counts_before: Mapping[str, int] | None
    log_times: tuple[int, int] | None = None  # as the chunk header declares them

    def before(self, topic: str) -> int | None:
        """How many intact messages on ``topic`` precede the damage (None: unknown)."""
        return None if self.counts_before is None else self.counts_before.get(topic, 0)


class Scan:
    """One pass over a file: the routed messages, the container's records, what was lost."""

    def __init__(
        self,
        source: str,
        size: int,
        limits: LoadLimits,
        sinks: Mapping[str, Sink],
        progress: Callable[[float], None] | None = None,
    ) -> None:
        self.source = source
        self._progress = progress
        self.size = size
        self.limits = limits
        self.profile: str | None = None  # from the header record
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.counts: dict[int, int] = {}  # channel id → messages read
        self.metadata: dict[str, dict[str, str]] = {}  # name → entries, later ones winning
        self.damage: list[Damage] = []
        self.truncation: str | None = None  # where and how the file ends without a footer
        self.unterminated = False  # the data section is complete but the footer is missing
        self.decompressed = 0
        self.sha256: str | None = None  # of the file's bytes as this scan read them
        # a rosbag2 folder's files by name with the sha256 of each as read; the folder's
        # own sha256 is that of their "name:sha256" lines, in metadata.yaml's order
        self.files_sha256: dict[str, str] = {}
        self._sinks = sinks
        self._route: dict[int, Sink] = {}

    def topics(self) -> list[str]:
        return list(dict.fromkeys(channel.topic for channel in self.channels.values()))

    def topic_counts(self) -> dict[str, int]:
        """Messages read per topic (channels sharing a topic are summed)."""
        counts = dict.fromkeys(self.topics(), 0)
        for channel_id, count in self.counts.items():
            counts[self.channels[channel_id].topic] += count
        return counts

    def count(self, topic: str) -> int:
        """Messages read on ``topic``."""
        return self.topic_counts().get(topic, 0)

    def _add(self, record: Header | Schema | Channel | Message | Metadata) -> None:
        if isinstance(record, Message):
            channel_id = record.channel_id
            if channel_id in self.channels:
                self.counts[channel_id] = self.counts.get(channel_id, 0) + 1
            sink = self._route.get(channel_id)
            if sink is not None:
                sink(record.log_time, record.data)
        elif isinstance(record, Channel):
            self.channels[record.id] = record
            sink = self._sinks.get(record.topic)
            if sink is not None:
                self._route[record.id] = sink
            else:
                self._route.pop(record.id, None)
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata.setdefault(record.name, {}).update(record.metadata)
        elif self.profile is None:
            self.profile = record.profile

    def _damaged(self, what: str, reason: str, log_times: tuple[int, int] | None = None) -> None:
        self.damage.append(Damage(what, reason, self.topic_counts(), log_times))

    def _too_big(self, what: str, declared: int, of: str = "") -> None:
        limit = self.limits.max_record_bytes
        raise DriveLogError(
            f"{self.source}: the {what} declares {declared} bytes{of}, more than the "
            f"{mib(limit)} a record may hold: a corrupt size, or a log that needs more: "
            "raise the limit with --max-record-mb MB, or max_record_mb under [import] in the "
            "config"
        )

    def read(self, stream: IO[bytes]) -> None:
        """Read the data section record by record, until DataEnd, the footer or the damage."""
        magic = stream.read(len(MAGIC))
        if magic != MAGIC:
            if MAGIC.startswith(magic):
                raise DriveLogError(
                    f"{self.source}: not a valid MCAP file: it ends early (truncated, or still "
                    "being written)"
                )
            raise DriveLogError(
                f"{self.source}: not a valid MCAP file: it does not start (or end) with the MCAP "
                "magic bytes"
            )
        stream.seek(max(self.size - len(MAGIC), len(MAGIC)))
        complete = stream.read(len(MAGIC)) == MAGIC  # a finished file ends with the magic
        stream.seek(len(MAGIC))
        pos, crc = len(MAGIC), zlib.crc32(MAGIC)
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
                self._too_big(f"{record_name(opcode)} at byte {pos}", length)
            if length > self.size - body_at:
                if complete:
                    self._damaged(
                        f"the file from byte {pos} on",
                        f"the {record_name(opcode)} there declares {length} bytes, more than "
                        f"the {self.size - body_at} left in the file",
                    )
                    return
                if opcode == Opcode.CHUNK:
                    self._chunk(_Window(stream, self.size - body_at, crc), pos, complete=False)
                self._truncated(pos, complete, f"inside a {record_name(opcode)} from byte {pos}")
                return
            if opcode == Opcode.FOOTER:
                return
            if opcode == Opcode.CHUNK:
                window = _Window(stream, length, crc)
                self._chunk(window, pos, complete=True)
                window.drain()
                crc = window.crc
                if window.left:  # the file shrank while being read
                    self._truncated(pos, False, f"inside a {record_name(opcode)} from byte {pos}")
                    return
            elif opcode not in _HELD:
                crc = _skip(stream, length, crc)
            else:
                body = stream.read(length)
                if len(body) < length:  # the file shrank while being read
                    self._truncated(pos, False, f"inside a {record_name(opcode)} from byte {pos}")
                    return
                if opcode == Opcode.DATA_END:
                    self._data_end(body, crc_before)
                    self.unterminated = not complete
                    return
                crc = zlib.crc32(body, crc)
                try:
                    self._add(_parse(opcode, body))
                except _Malformed as bad:
                    self._damaged(f"the {record_name(opcode)} at byte {pos}", str(bad))
            pos = body_at + length
            if self._progress is not None:
                self._progress(pos / self.size)

    def _truncated(self, pos: int, complete: bool, where: str) -> None:
        if complete:  # the end is there, so the records before it are what is broken
            self._damaged(f"the file from byte {pos} on", "a record there is cut off")
        else:
            self.truncation = f"truncated at byte {self.size} (no footer; {where})"

    def _data_end(self, body: bytes, crc: int) -> None:
        stored = _U32.unpack_from(body)[0] if len(body) >= _U32.size else 0
        if stored and stored != crc and not self.damage:  # damage found already explains it
            reason = (
                f"crc validation failed (stored {stored:#010x}, computed {crc:#010x}); the "
                "damage is in bytes no chunk CRC covers, so which samples it hit is unknown"
            )
            self.damage.append(Damage("the data section", reason, None))

    def _chunk_head(self, window: _Window, what: str, complete: bool) -> Chunk | None:
        """The chunk record as mcap parses it, its records still compressed; None if unusable."""
        try:
            chunk = Chunk.read(_RecordStream(window, short_tail=not complete))  # type: ignore[arg-type]
        except (_Malformed, struct.error, UnicodeDecodeError) as bad:
            if complete:
                why = str(bad) if isinstance(bad, _Malformed) else "its header is malformed"
                self._damaged(what, why)
            return None  # a chunk cut off inside its header has nothing to recover
        if chunk.uncompressed_size > self.limits.max_record_bytes:
            self._too_big(what, chunk.uncompressed_size, " once decompressed")
        return chunk

    def _chunk(self, window: _Window, pos: int, *, complete: bool) -> None:
        """Decode a chunk: a whole one must check out entirely, a cut-off one gives its prefix."""
        what = f"chunk at byte {pos}"
        chunk = self._chunk_head(window, what, complete)
        if chunk is None:
            return
        size = chunk.uncompressed_size
        if chunk.compression:
            if self.decompressed + size > self.limits.max_decompressed_bytes:
                limit = self.limits.max_decompressed_bytes
                raise DriveLogError(
                    f"{self.source}: the {what} would decompress to {size} more bytes, beyond "
                    f"the {mib(limit)} the whole file may decompress to: a decompression "
                    "bomb, or a log that needs more: raise the limit with "
                    "--max-decompressed-mb MB, or max_decompressed_mb under [import] in the config"
                )
            self.decompressed += size
        data, error = _decompress(chunk.compression, chunk.data, size, self.limits)
        parsed: list[_InChunk] = []
        if complete:
            if error is None and len(data) != size:
                more = "more" if len(data) > size else f"only {len(data)}"
                error = f"it decompresses to {more} than its declared {size} bytes"
            stored_crc = chunk.uncompressed_crc
            crc = zlib.crc32(data) if error is None and stored_crc else stored_crc
            if crc != stored_crc:
                error = f"crc validation failed (stored {stored_crc:#010x}, computed {crc:#010x})"
            if error is None:
                try:
                    _chunk_records(data, parsed)
                except _Malformed as bad:
                    error = str(bad)
            if error is not None:
                self._damaged(what, error, (chunk.message_start_time, chunk.message_end_time))
                return
        else:
            with contextlib.suppress(_Malformed):  # the cut-off record ends the usable prefix
                _chunk_records(data, parsed)
        for _, record in parsed:
            self._add(record)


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


def scan_file(
    path: str | os.PathLike[str],
    sinks: Mapping[str, Sink],
    limits: LoadLimits | None = None,
    *,
    progress: Callable[[float], None] | None = None,
) -> Scan:
    """Read the file the user named (and nothing else), routing ``sinks``' topics to them,
    and hash it on the way.

    ``progress`` is told the fraction of the file read after each record.
    """
    source = str(path)
    try:
        with open(path, "rb") as raw:
            info = os.fstat(raw.fileno())
            if not stat.S_ISREG(info.st_mode):
                raise DriveLogError(f"{source}: cannot read: not a regular file")
            scan = Scan(source, info.st_size, limits or LoadLimits(), sinks, progress)
            stream = _HashingReader(raw)
            scan.read(stream)
            scan.sha256 = stream.hexdigest()
    except OSError as exc:
        raise DriveLogError(f"{source}: cannot read: {exc.strerror or exc}") from None
    return scan


@dataclass(frozen=True)
class SummaryHint:
    """What a finished file's summary section says it holds: a hint, not the data.

    The summary is written by the recorder when it closes the file, so it can be
    absent, stale or wrong; whatever a hint is used for must be checked against
    the data section, which :func:`scan_file` reads.
    """

    channels: dict[int, Channel]
    schemas: dict[int, Schema]
    counts: dict[int, int]  # channel id → messages, from the Statistics record

    def topic_counts(self) -> dict[str, int]:
        """Messages per topic (channels sharing a topic are summed), as the summary says."""
        counts = dict.fromkeys((channel.topic for channel in self.channels.values()), 0)
        for channel_id, channel in self.channels.items():
            counts[channel.topic] += self.counts.get(channel_id, 0)
        return counts


def summary_hint(
    path: str | os.PathLike[str], limits: LoadLimits | None = None
) -> SummaryHint | None:
    """The channels, schemas and message counts of the file's summary section, parsed by
    the mcap package (records no bigger than ``LoadLimits.max_record_bytes``); None if
    the file has no usable summary (none written, cut off, malformed, no statistics)."""
    limit = (limits or LoadLimits()).max_record_bytes
    try:
        with open(path, "rb") as stream:
            summary = SeekingReader(stream, record_size_limit=limit).get_summary()
    except Exception:  # any way a summary can be unusable: then there is no hint
        return None
    if summary is None or summary.statistics is None or not summary.channels:
        return None
    return SummaryHint(
        dict(summary.channels),
        dict(summary.schemas),
        dict(summary.statistics.channel_message_counts),
    )


_HEADER_MAX_BYTES = 1 << 16  # a header record holds two short strings


def header_profile(path: str | os.PathLike[str]) -> str | None:
    """The profile in the file's header record, or None if it has no readable one."""
    try:
        with open(path, "rb") as stream:
            head = stream.read(len(MAGIC) + _RECORD_HEAD.size)
            if len(head) < len(MAGIC) + _RECORD_HEAD.size or not head.startswith(MAGIC):
                return None
            opcode, length = _RECORD_HEAD.unpack_from(head, len(MAGIC))
            if opcode != Opcode.HEADER or length > _HEADER_MAX_BYTES:
                return None
            header = _parse(opcode, stream.read(length))
    except (OSError, struct.error, _Malformed):
        return None
    return header.profile if isinstance(header, Header) else None


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes, to tell which log a result was tuned on."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# --------------------------------------------------------------------------- rosbag2 folders

BAG_METADATA = "metadata.yaml"


def bag_folder_files(path: str | os.PathLike[str]) -> list[str] | None:
    """The MCAP files of a rosbag2 folder in recording order, or None if ``path`` is none.

    A recorder that splits a bag (``--max-bag-size``, ``--max-bag-duration``) writes
    ``metadata.yaml`` beside the parts, listing them in ``relative_file_paths``.
    """
    import yaml

    folder = os.fspath(path)
    meta = os.path.join(folder, BAG_METADATA)
    if not os.path.isdir(folder) or not os.path.isfile(meta):
        return None
    try:
        with open(meta, encoding="utf-8") as stream:
            info = yaml.safe_load(stream)["rosbag2_bagfile_information"]
        names = [str(name) for name in info["relative_file_paths"]]
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise DriveLogError(
            f"{folder}: {BAG_METADATA} does not list the bag's files ({type(exc).__name__})"
        ) from None
    if not names:
        raise DriveLogError(f"{folder}: {BAG_METADATA} lists no files")
    return [os.path.join(folder, name) for name in names]


def scan_log(
    path: str | os.PathLike[str],
    sinks: Mapping[str, Sink],
    limits: LoadLimits | None = None,
    *,
    progress: Callable[[float], None] | None = None,
) -> Scan:
    """:func:`scan_file`, or for a rosbag2 folder every part in order, as one Scan.

    Each part has its own schema and channel records; a topic keeps the first part's
    channel (and its id), and its messages are counted across the parts, so a split
    bag reads as the one recording it is. The hash is of the parts' hashes in order.
    """
    parts = bag_folder_files(path)
    if parts is None:
        return scan_file(path, sinks, limits, progress=progress)
    sizes = [os.path.getsize(part) if os.path.isfile(part) else 0 for part in parts]
    whole = Scan(os.fspath(path), sum(sizes), limits or LoadLimits(), sinks)
    digest = hashlib.sha256()
    done = 0
    for part, size in zip(parts, sizes, strict=True):

        def report(fraction: float, before: int = done, size: int = size) -> None:
            if progress is not None and whole.size:
                progress((before + fraction * size) / whole.size)

        scan = scan_file(part, sinks, limits, progress=report)
        _merge(whole, scan, os.path.basename(part))
        digest.update(f"{os.path.basename(part)}:{scan.sha256}\n".encode())
        whole.files_sha256[os.path.basename(part)] = scan.sha256 or ""
        done += size
    whole.sha256 = digest.hexdigest()
    return whole


def _merge(whole: Scan, part: Scan, name: str) -> None:
    """Add one part's records and counts to ``whole`` (see :func:`scan_log`)."""
    import dataclasses

    whole.profile = whole.profile if whole.profile is not None else part.profile
    schema_ids: dict[int, int] = {}
    for schema_id, schema in part.schemas.items():
        same = next(
            (
                i
                for i, s in whole.schemas.items()
                if (s.name, s.encoding, s.data) == (schema.name, schema.encoding, schema.data)
            ),
            None,
        )
        if same is None:
            same = len(whole.schemas) + 1
            whole.schemas[same] = dataclasses.replace(schema, id=same)
        schema_ids[schema_id] = same
    by_topic = {channel.topic: i for i, channel in whole.channels.items()}
    for channel_id, channel in part.channels.items():
        merged = by_topic.get(channel.topic)
        if merged is None:
            merged = len(whole.channels) + 1
            whole.channels[merged] = dataclasses.replace(
                channel, id=merged, schema_id=schema_ids.get(channel.schema_id, 0)
            )
            by_topic[channel.topic] = merged
        whole.counts[merged] = whole.counts.get(merged, 0) + part.counts.get(channel_id, 0)
    for key, entries in part.metadata.items():
        whole.metadata.setdefault(key, {}).update(entries)
    whole.damage += [dataclasses.replace(d, what=f"{name}: {d.what}") for d in part.damage]
    if part.truncation and whole.truncation is None:
        whole.truncation = f"{name}: {part.truncation}"
    whole.decompressed += part.decompressed

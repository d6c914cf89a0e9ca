"""A topic's messages decoded by rosbags' CDR deserializer, from the schema the bag carries.

The schema text (``ros2msg`` or ``ros2idl``) is registered in a typestore of its
own, with the nested messages inlined so that rosbags builds fewer objects; a
message republished unchanged after its header can be told without decoding it;
a trajectory's points (a sequence of fixed-layout messages) can be read as
columns (:mod:`.columns`), each byte order and alignment checked once against
rosbags' own decode of the message.
"""

from __future__ import annotations

import contextlib
import gc
import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from operator import attrgetter
from typing import Any

import numpy as np
from mcap.records import Schema
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ...errors import DriveLogError
from ..mcap_container import shown
from .columns import (
    CHECKED_LENGTH,
    Columns,
    ElementLayout,
    element_layout,
    sequence_end,
)
from .fields import FieldReader
from .roles import _type


class _Decoder:
    """rosbags' CDR deserializer for one channel, from the schema the bag carries."""

    def __init__(
        self, source: str, topic: str, schema: Schema | None, *, columns: bool = False
    ) -> None:
        """``columns``: a message ending in a sequence of fixed-layout messages decodes with
        that sequence as :class:`.columns.Columns` (checked against rosbags' own decode)."""
        where = f"{source}: topic {shown(topic)}"
        if schema is None:
            raise DriveLogError(f"{where}: has no schema to decode its messages with")
        self.type = schema.name
        self.where = where
        try:
            text = schema.data.decode("utf-8")
            if schema.encoding == "ros2msg":
                types = get_types_from_msg(text, schema.name)
            elif schema.encoding == "ros2idl":
                types = {}
                for part in text.split("=" * 80 + "\n")[1:]:
                    types.update(get_types_from_idl(part.split("\n", 1)[1]))
            else:
                raise DriveLogError(
                    f"{where}: schema encoding {shown(schema.encoding)} is not ros2msg or ros2idl"
                )
        except DriveLogError:
            raise
        except Exception as exc:
            kind = "IDL" if schema.encoding == "ros2idl" else "ros2msg"
            raise DriveLogError(
                f"{where}: the {kind} schema of {_type(schema.name)} cannot be read by the "
                f"decoder ({type(exc).__name__}: {_one_line(exc, 80)})"
            ) from None
        self._store = get_typestore(Stores.EMPTY)
        try:
            self._store.register(types)
        except Exception as exc:
            raise DriveLogError(
                f"{where}: the schema of {_type(schema.name)} cannot be read by the decoder "
                f"({type(exc).__name__}: {_one_line(exc, 80)})"
            ) from None
        if schema.name not in self._store.types:
            raise DriveLogError(f"{where}: the schema does not define {_type(schema.name)}")
        self.count = 0
        self.flat = False
        self._decode_as = schema.name
        try:
            flat = _flattened(self._store, schema.name)
            self._store.register(flat)
        except Exception:
            pass  # decoded nested, as the schema has it: as right, only slower
        else:
            self.flat = True
            self._decode_as = _FLAT_PREFIX + schema.name
        self._columns = _SequenceReader.of(self._store, self._decode_as) if columns else None
        self._checked: set[tuple[int, int, int]] = set()  # (byte order, residue, length) read right
        fields = self._store.fielddefs[schema.name][1]
        kind, name = fields[0][1] if fields else (None, None)
        try:  # the first field's decoder, if it is a message (the header)
            self._header = self._store.get_msgdef(name) if kind == Nodetype.NAME else None
        except Exception:
            self._header = None  # then every message is decoded whole, which says what fails

    def after_header(self, data: bytes) -> tuple[bytes, int, bytes] | None:
        """What decodes to the fields after the first (the header): None if unknown.

        The encapsulation, the alignment where the rest starts and its bytes; two
        messages with equal ones decode to equal fields after the header. rosbags
        decodes only the header to find where it ends.
        """
        if self._header is None or data[:2] not in (b"\x00\x00", b"\x00\x01"):
            return None
        header = self._header
        read = header.deserialize_cdr_le if data[1] else header.deserialize_cdr_be
        try:
            _, end = read(memoryview(data)[4:], 0, header.cls, self._store)
        except Exception:
            return None  # the whole decode says what is wrong
        return data[:4], end % 8, data[4 + end :]

    def skip(self) -> None:
        """Count a message that needs no decoding, so later messages keep their index."""
        self.count += 1

    def getter(self, *paths: str) -> Callable[[Any], Any]:
        """Reads the fields at dotted ``paths`` (``pose.pose.position.x``) of a decoded message
        (or of an element of a decoded sequence of messages): a value, or a tuple for several."""
        return attrgetter(*(path.replace(".", _FLAT_JOIN) if self.flat else path for path in paths))

    def reader(self, *paths: str) -> _Reading:
        """Reads the numbers at dotted ``paths`` of each message ``(log_time, data)``, as a
        tuple: straight from its bytes (:mod:`.fields`) where the type's layout allows,
        decoded by rosbags otherwise (and where rosbags would refuse the message)."""
        names = [path.replace(".", _FLAT_JOIN) if self.flat else path for path in paths]
        fields = FieldReader.of(self._store.fielddefs[self._decode_as][1], names)
        return _Reading(self, names, fields if self.flat else None)

    def values(self, items: Any, path: str) -> np.ndarray:
        """The field at dotted ``path`` of every element of a decoded sequence, as float64."""
        if isinstance(items, Columns):
            return items[path.replace(".", _FLAT_JOIN)].astype(np.float64)
        return np.fromiter(map(self.getter(path), items), np.float64, len(items))

    def __call__(self, log_time: int, data: bytes) -> Any:
        k = self.count
        self.count += 1
        if self._columns is not None:
            message = self._as_columns(data)
            if message is not None:
                return message
        try:
            return self._store.deserialize_cdr(data, self._decode_as)
        except Exception as exc:
            raise DriveLogError(
                f"{self.where}, message {k} (log_time {log_time} ns): does not decode as "
                f"{_type(self.type)} ({type(exc).__name__}: {_one_line(exc, 60)})"
            ) from None

    def _as_columns(self, data: bytes) -> Any:
        """The message with its last sequence as columns; None if rosbags must decode it.

        The first message of each byte order, start residue and length (up to a whole
        period) is decoded by rosbags as well: if any field differs, rosbags decodes
        every message of the topic from then on.
        """
        reader = self._columns
        assert reader is not None
        read = reader.read(data, self._store)
        if read is None:
            return None
        message, key = read
        if key not in self._checked:
            try:
                whole = self._store.deserialize_cdr(data, self._decode_as)
            except Exception:
                return None  # the whole decode says what is wrong
            if not reader.same(message, whole):
                self._columns = None
                return whole
            self._checked.add(key)
        return message


class _Reading:
    """A decoder's reading of some numbers of each message: the first message of each byte
    order and set of alignments is decoded by rosbags as well, and if any value differs,
    rosbags decodes every message from then on."""

    def __init__(self, decoder: _Decoder, names: list[str], fields: FieldReader | None) -> None:
        self._decoder, self._fields = decoder, fields
        self._names = [attrgetter(name) for name in names]
        self._checked: set[int] = set()

    def _getter(self, message: Any) -> tuple[Any, ...]:
        return tuple(get(message) for get in self._names)

    def __call__(self, log_time: int, data: bytes) -> tuple[Any, ...]:
        decoder = self._decoder
        read = self._fields.read(data) if self._fields is not None else None
        if read is not None:
            values, key = read
            if key in self._checked:
                decoder.count += 1  # counted as decoded
                return values
            with contextlib.suppress(Exception):  # if rosbags refuses it, it says so below
                whole = self._getter(decoder._store.deserialize_cdr(data, decoder._decode_as))
                if all(map(_same_value, values, whole)):
                    self._checked.add(key)
                    decoder.skip()
                    return values
                self._fields = None
                decoder.skip()
                return whole
        return self._getter(decoder(log_time, data))

    def columns(self, datas: Sequence[bytes]) -> list[Any] | None:
        """The values of many messages at once, counted as decoded: for each path an array
        over the messages (a string: its one text); None where they must be read one by
        one, as the call reads them (the first one's layout not yet checked against
        rosbags' decode, lengths, byte orders or strings that differ).

        Each message then has the layout of the first (:meth:`.fields.FieldReader.places`),
        so its numbers are the ones the call would unpack from it, read as NumPy columns.
        """
        if self._fields is None or not datas:
            return None
        first = datas[0]
        places = self._fields.places(first)
        if places is None or places.key not in self._checked:
            return None
        size = len(first)
        if any(len(data) != size for data in datas):
            return None
        rows = np.frombuffer(b"".join(datas), np.uint8).reshape(len(datas), size)
        for lo, hi in places.fixed:
            if not (rows[:, lo:hi] == rows[0, lo:hi]).all():
                return None
        order = "<" if first[1] else ">"
        out: list[Any] = []
        for place in places.values:
            if isinstance(place, str):
                out.append(place)
                continue
            at, code = place
            dtype = np.dtype(order + code)
            column = np.ascontiguousarray(rows[:, at : at + dtype.itemsize]).view(dtype)
            out.append(column[:, 0].astype(dtype.newbyteorder("=")))
        self._decoder.count += len(datas)
        return out

    def peek(self, data: bytes) -> tuple[Any, ...] | None:
        """The values of one message where its layout is checked already, without counting
        it (None otherwise): what the call will return for it."""
        read = self._fields.read(data) if self._fields is not None else None
        return read[0] if read is not None and read[1] in self._checked else None


def _same_value(a: Any, b: Any) -> bool:
    """Equal numbers of one type; floats bit for bit (a NaN, the sign of a zero)."""
    if type(a) is not type(b):
        return False
    return _F8.pack(a) == _F8.pack(b) if isinstance(a, float) else a == b


@dataclass(frozen=True)
class _SequenceReader:
    """A flattened message whose last field is a sequence of fixed-layout messages: the
    fields before it decoded by rosbags (as a type of their own), the sequence as columns."""

    head: Any  # rosbags' Msgdef of the fields before the sequence
    names: tuple[str, ...]  # those fields
    sequence: str  # the sequence's field name
    layout: ElementLayout
    message: type  # the flattened message's class

    @classmethod
    def of(cls, store: Typestore, name: str) -> _SequenceReader | None:
        """The reader for flattened type ``name``, None if it does not end so."""
        fields = store.fielddefs[name][1]
        if not name.startswith(_FLAT_PREFIX) or len(fields) < 2:
            return None
        sequence, (kind, rest) = fields[-1]
        if kind != Nodetype.SEQUENCE or rest[0][0] != Nodetype.NAME:
            return None
        element = store.fielddefs[rest[0][1]][1]
        primitive = all(desc[0] == Nodetype.BASE for _, desc in element)
        layout = element_layout([(f, desc[1][0]) for f, desc in element]) if primitive else None
        if layout is None:
            return None
        head_name = _HEAD_PREFIX + name
        try:
            store.register({head_name: ([], fields[:-1])})
            head = store.get_msgdef(head_name)
        except Exception:
            return None
        names = tuple(f for f, _ in fields[:-1])
        return cls(head, names, sequence, layout, store.get_msgdef(name).cls)

    def read(self, data: bytes, store: Typestore) -> tuple[Any, tuple[int, int, int]] | None:
        """The message and what its layout depends on; None where rosbags must decode it."""
        if data[:2] not in (b"\x00\x00", b"\x00\x01"):
            return None
        little = data[1]
        payload = memoryview(data)[4:]
        head = self.head
        read = head.deserialize_cdr_le if little else head.deserialize_cdr_be
        try:
            fields, pos = read(payload, 0, head.cls, store)
            pos = (pos + 3) & -4
            (n,) = (_U32_LE if little else _U32_BE).unpack_from(payload, pos)
        except Exception:
            return None
        pos += 4
        if pos + n * int(self.layout.sizes.min()) > len(payload):
            return None  # a count the bytes cannot hold
        end = sequence_end(self.layout, pos, n)
        if end > len(payload) or end + 3 < len(payload):
            return None  # cut off, or bytes left over: rosbags refuses it in its words
        values = [getattr(fields, f) for f in self.names]
        message = self.message(*values, Columns(self.layout, payload, pos, n, bool(little)))
        return message, (little, pos % 8, min(n, CHECKED_LENGTH))

    def same(self, message: Any, whole: Any) -> bool:
        """Whether ``message`` holds the very values of rosbags' decode ``whole``."""
        if any(getattr(message, f) != getattr(whole, f) for f in self.names):
            return False
        columns, items = getattr(message, self.sequence), getattr(whole, self.sequence)
        return len(columns) == len(items) and all(
            np.array_equal(columns[f], np.array([getattr(i, f) for i in items]), equal_nan=True)
            for f in columns.fields()
        )


_F8 = struct.Struct("<d")
_U32_LE = struct.Struct("<I")
_U32_BE = struct.Struct(">I")
_HEAD_PREFIX = "lattune_head/msg/"
_FLAT_PREFIX = "lattune_flat/msg/"
_FLAT_JOIN = "__"  # ROS 2 field names never hold two underscores in a row


def _flattened(store: Typestore, name: str) -> dict[str, Any]:
    """Type definitions for rosbags in which ``name``'s nested messages are inlined.

    The same bytes decode to the same values, in fewer and flatter objects: CDR
    aligns every primitive to its own size and adds nothing around a nested
    message (rosbags aligns a nested message as its first field, and after it
    as its last), so ``pose.position.x`` inlined as the field ``pose__position__x``
    sits at the very same offset, and rosbags, not lattune, still computes every
    offset. A message inside a sequence or an array becomes a flattened type of
    its own (a ``TrajectoryPoint`` of 15 primitives instead of four objects), so a
    200-point trajectory snapshot decodes in ~0.4 of the time. The flattened
    types are registered under ``lattune_flat/msg/…`` beside the bag's own.
    """
    flat: dict[str, Any] = {}

    def inline(typename: str, prefix: str) -> list[tuple[str, Any]]:
        fields = []
        for field_name, desc in store.fielddefs[typename][1]:
            kind, rest = desc
            if kind == Nodetype.NAME:
                fields += inline(rest, prefix + field_name + _FLAT_JOIN)
                continue
            if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE) and rest[0][0] == Nodetype.NAME:
                desc = (kind, ((Nodetype.NAME, define(rest[0][1])), rest[1]))
            fields.append((prefix + field_name, desc))
        return fields

    def define(typename: str) -> str:
        flat_name = _FLAT_PREFIX + typename
        if flat_name not in flat:
            flat[flat_name] = ([], [])  # placeholder: a type cannot contain itself
            fields = inline(typename, "")
            if len({field for field, _ in fields}) != len(fields):
                raise ValueError(f"{typename}: flattened field names collide")
            flat[flat_name] = ([], fields)
        return flat_name

    define(name)
    return flat


@contextlib.contextmanager
def _collector_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off while the messages are decoded, then as it was.

    rosbags builds about a thousand small objects per 200-point trajectory snapshot,
    none in a cycle, all freed by reference counting as soon as the snapshot's x, y
    are taken; the collector, triggered by every 700 allocations, only scans them in
    vain, which costs 10-15 % of an import. Nothing the import keeps grows meanwhile
    beyond the packed columns and the stitched path, so memory stays as bounded.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _one_line(exc: Exception, chars: int) -> str:
    """An exception's text on one line, shortened: a parser's message may span several."""
    text = " ".join(str(exc).split())
    return text[:chars] + ("…" if len(text) > chars else "")

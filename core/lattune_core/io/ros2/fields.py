"""Some fields of a flattened message read straight from its CDR bytes, one unpack a stretch.

rosbags decodes every field of an Odometry (two strings, 14 numbers, two 36-float
covariances as arrays) into an object, about 10 µs, of which the importer keeps
ten numbers. A flattened message whose fields are numbers, fixed arrays of
numbers and strings lies in stretches of fixed-size fields between the strings:
where a stretch's fields lie follows from its start modulo 8 (every primitive is
aligned to its own size from the payload's start), and a string says its own
length. So each stretch is one ``struct`` unpack, its unwanted fields skipped as
padding, and each string is checked as rosbags checks it. The decoder
(:class:`.decode._Decoder`) compares this reading with rosbags' own decode for
each byte order and set of stretch alignments before it relies on it.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rosbags.interfaces import Nodetype

_ALIGN = 8  # CDR aligns no primitive to more than 8 bytes
# Each primitive's struct code, as rosbags unpacks it (byte signed, char unsigned).
_CODES = {
    "bool": "?",
    "byte": "b",
    "char": "B",
    "int8": "b",
    "uint8": "B",
    "int16": "h",
    "uint16": "H",
    "int32": "i",
    "uint32": "I",
    "int64": "q",
    "uint64": "Q",
    "float32": "f",
    "float64": "d",
}
# bool fields are skipped, never read (rosbags' ``?`` takes any byte for True)
_WANTED = frozenset(_CODES) - {"bool"} | {"string"}
_U32 = (struct.Struct(">I"), struct.Struct("<I"))  # by the encapsulation's little-endian flag
_ENCAPSULATIONS = (b"\x00\x00", b"\x00\x01")  # CDR big- and little-endian
_STRING, _WANTED_STRING = -1, -2
_STRINGS = (_STRING, _WANTED_STRING)


@dataclass(frozen=True)
class _Stretch:
    """Consecutive fixed-size fields: (name, struct code, count) each."""

    fields: tuple[tuple[str, str, int], ...]

    def structs(
        self, wanted: frozenset[str], little: bool
    ) -> tuple[tuple[struct.Struct, int], ...]:
        """For each start modulo 8: the unpack of the wanted fields (the rest padding) and
        the stretch's length in bytes."""
        out = []
        for residue in range(_ALIGN):
            pos, fmt = residue, ["<" if little else ">"]
            for name, code, count in self.fields:
                size = struct.calcsize(code)
                pad = -pos % size
                pos += pad + size * count
                fmt.append(f"{pad}x" if pad else "")
                fmt.append(f"{count}{code}" if name in wanted else f"{size * count}x")
            out.append((struct.Struct("".join(fmt)), pos - residue))
        return tuple(out)

    def offsets(self, wanted: frozenset[str], residue: int) -> tuple[tuple[int, str], ...]:
        """Where each wanted field lies from the stretch's start when it starts at ``residue``
        modulo 8, with its struct code: the places the unpacks of :meth:`structs` read."""
        pos, out = residue, []
        for name, code, count in self.fields:
            size = struct.calcsize(code)
            pos += -pos % size
            if name in wanted:
                out.append((pos - residue, code))
            pos += size * count
        return tuple(out)


class FieldReader:
    """The values of some numbers and strings of one flattened message type, from its bytes."""

    def __init__(self, parts: Sequence[_Stretch | str], names: Sequence[str]) -> None:
        """``parts``: the stretches in order, with the name of each string between them."""
        wanted = frozenset(names)
        stretches = [p for p in parts if isinstance(p, _Stretch)]
        # for each stretch and start modulo 8: its wanted fields' offsets and struct codes
        self._offsets = tuple(
            tuple(p.offsets(wanted, residue) for residue in range(_ALIGN)) for p in stretches
        )
        # each stretch as its index, each string as _STRING or _WANTED_STRING
        self._parts = tuple(
            stretches.index(p) if isinstance(p, _Stretch) else _STRINGS[p in wanted] for p in parts
        )
        self._structs = tuple(
            tuple(p.structs(wanted, little) for p in stretches) for little in (False, True)
        )
        order = [
            f
            for p in parts
            for f in ([g for g, _, _ in p.fields] if isinstance(p, _Stretch) else [p])
            if f in wanted
        ]
        self._order = tuple(order.index(name) for name in names)

    @classmethod
    def of(cls, fields: Sequence[tuple[str, Any]], names: Sequence[str]) -> FieldReader | None:
        """The reader of ``names`` (numbers or strings) of a message of flattened ``fields``
        (rosbags' field definitions), None if it holds anything but numbers, fixed arrays of
        numbers and strings."""
        parts: list[_Stretch | str] = []
        stretch: list[tuple[str, str, int]] = []
        kinds = {}
        for name, (node, desc) in fields:
            if node == Nodetype.BASE and desc[0] == "string":
                parts += [_Stretch(tuple(stretch)), name] if stretch else [name]
                stretch = []
                kinds[name] = ("string", 1)
                continue
            if node == Nodetype.BASE:
                kind, count = desc[0], 1
            elif node == Nodetype.ARRAY and desc[0][0] == Nodetype.BASE:
                kind, count = desc[0][1][0], desc[1]
            else:
                return None
            if kind not in _CODES:
                return None
            stretch.append((name, _CODES[kind], count))
            kinds[name] = (kind, count)
        if stretch:
            parts.append(_Stretch(tuple(stretch)))
        if not names or any(
            kinds.get(n, ("", 0))[0] not in _WANTED or kinds[n][1] != 1 for n in names
        ):
            return None
        return cls(parts, names)

    def read(self, data: bytes) -> tuple[tuple[Any, ...], int] | None:
        """The values (in the order asked) and what their places depend on (the byte order
        and each stretch's start modulo 8, as the digits of one number); None where rosbags
        must decode the message.

        None for whatever rosbags would refuse: a bad encapsulation, a string whose length,
        terminator or UTF-8 it rejects, bytes missing or more than padding left over.
        """
        if data[:2] not in _ENCAPSULATIONS:
            return None
        little = data[1]
        structs = self._structs[little]
        u32 = _U32[little]
        values: list[Any] = []
        key = little
        pos = 0  # in the payload, after the 4 bytes of encapsulation
        try:
            for part in self._parts:
                if part >= 0:  # a stretch
                    residue = pos % _ALIGN
                    unpack, size = structs[part][residue]
                    values += unpack.unpack_from(data, 4 + pos)
                    key = key * _ALIGN + residue
                    pos += size
                    continue
                # a string: aligned to 4, its length with the NUL, the text, the NUL
                pos = (pos + 3) & -4
                (length,) = u32.unpack_from(data, 4 + pos)
                end = pos + 4 + length
                if length < 1 or end + 4 > len(data) or data[3 + end] != 0:
                    return None
                text = bytes(data[8 + pos : 3 + end]).decode()  # bytes itself, or a view
                if part == _WANTED_STRING:
                    values.append(text)
                pos = end
        except (struct.error, UnicodeDecodeError):
            return None
        if pos + 7 < len(data):
            return None
        return tuple(map(values.__getitem__, self._order)), key

    def places(self, data: bytes) -> Places | None:
        """Where :meth:`read` finds each value in ``data``, None where it finds none.

        Any message of the same length whose encapsulation and strings (their length,
        text and NUL: ``Places.fixed``) are these very bytes has its numbers at the very
        same offsets, and its strings are these.
        """
        read = self.read(data)
        if read is None:
            return None
        structs = self._structs[data[1]]
        u32 = _U32[data[1]]
        fixed = [(0, 4)]
        found: list[tuple[int, str] | str] = []
        pos = 0
        for part in self._parts:
            if part >= 0:
                residue = pos % _ALIGN
                found += [(4 + pos + at, code) for at, code in self._offsets[part][residue]]
                pos += structs[part][residue][1]
                continue
            pos = (pos + 3) & -4
            (length,) = u32.unpack_from(data, 4 + pos)
            end = pos + 4 + length
            fixed.append((4 + pos, 4 + end))
            if part == _WANTED_STRING:
                found.append(bytes(data[8 + pos : 3 + end]).decode())
            pos = end
        return Places(read[1], tuple(fixed), tuple(map(found.__getitem__, self._order)))


@dataclass(frozen=True)
class Places:
    """Where :meth:`FieldReader.read` reads one message's values: the layout key it
    returns, the byte ranges that fix the layout (encapsulation and strings), and for each
    value asked its byte offset in the message and struct code, or a string's text."""

    key: int
    fixed: tuple[tuple[int, int], ...]
    values: tuple[tuple[int, str] | str, ...]

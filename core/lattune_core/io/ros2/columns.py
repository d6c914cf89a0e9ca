"""A sequence of fixed-layout messages read as columns: each field where CDR puts it.

rosbags decodes a 200-point trajectory snapshot into 200 objects of 15 fields,
3000 unpacks, of which the importer keeps two fields a point. When every field
of the sequence's element is a fixed-size number, CDR puts each one at an offset
that follows from where the element starts: every primitive is aligned to its
own size from the payload's start, and an element starts where the previous one
ends, aligned to its first field. So an element's layout depends only on its
start modulo 8, the starts of a sequence repeat with a period after at most 8
elements, and one field of every element is one gather of bytes. The decoder
(:class:`.decode._Decoder`) checks this reading against rosbags' own decode for
each start and byte order before it relies on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

_ALIGN = 8  # CDR aligns no primitive to more than 8 bytes
# The fixed-size primitives read as columns, as NumPy names them (little-endian) and as
# rosbags unpacks them (byte signed, char unsigned); bool and float128 are left to rosbags,
# which decodes them as Python objects of their own.
_DTYPES = {
    "byte": "<i1",
    "char": "<u1",
    "int8": "<i1",
    "uint8": "<u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "int64": "<i8",
    "uint64": "<u8",
    "float32": "<f4",
    "float64": "<f8",
}
CHECKED_LENGTH = _ALIGN + 1  # elements enough to cover any transient and a whole period


@dataclass(frozen=True, eq=False)
class ElementLayout:
    """Where each field of a fixed-layout element lies, for each start modulo 8."""

    dtypes: dict[str, np.dtype]  # field name → its little-endian type
    first_align: int  # an element starts aligned to its first field
    sizes: np.ndarray  # (8,) the element's bytes when it starts at that residue
    offsets: dict[str, np.ndarray]  # field name → (8,) its offset from the element's start


def element_layout(fields: Sequence[tuple[str, str]]) -> ElementLayout | None:
    """The layout of an element of ``fields`` (name, ROS primitive type), None unless all
    are fixed-size numbers."""
    if not fields or any(kind not in _DTYPES for _, kind in fields):
        return None
    dtypes = {name: np.dtype(_DTYPES[kind]) for name, kind in fields}
    sizes = np.zeros(_ALIGN, dtype=np.int64)
    offsets = {name: np.zeros(_ALIGN, dtype=np.int64) for name in dtypes}
    for residue in range(_ALIGN):
        pos = residue
        for name, dtype in dtypes.items():
            pos = _aligned(pos, dtype.itemsize)
            offsets[name][residue] = pos - residue
            pos += dtype.itemsize
        sizes[residue] = pos - residue
    return ElementLayout(dtypes, next(iter(dtypes.values())).itemsize, sizes, offsets)


def _aligned(pos: int, size: int) -> int:
    return (pos + size - 1) & -size


@lru_cache(maxsize=64)
def _starts(layout: ElementLayout, residue: int, n: int) -> np.ndarray:
    """The payload offsets of ``n`` elements whose sequence's data begins at ``residue``.

    Each start follows from the previous one's residue, so the starts are walked
    until a residue repeats (at most 8), and the period found then extends to all
    ``n``. A sequence beginning at another position of the same residue has them
    shifted by the difference.
    """
    starts: list[int] = []
    seen: dict[int, int] = {}
    pos = _aligned(residue, layout.first_align)
    while len(starts) < n and pos % _ALIGN not in seen:
        seen[pos % _ALIGN] = len(starts)
        starts.append(pos)
        pos = _aligned(pos + int(layout.sizes[pos % _ALIGN]), layout.first_align)
    if len(starts) == n:
        out = np.array(starts, dtype=np.int64)
    else:
        first = seen[pos % _ALIGN]
        cycle = np.array(starts[first:], dtype=np.int64)
        rest = np.arange(n - first)
        periodic = cycle[rest % len(cycle)] + (pos - starts[first]) * (rest // len(cycle))
        out = np.concatenate([np.array(starts[:first], dtype=np.int64), periodic])
    out.flags.writeable = False  # shared by every snapshot of this length and alignment
    return out


def sequence_end(layout: ElementLayout, pos: int, n: int) -> int:
    """Where a sequence of ``n`` elements whose data begins at ``pos`` ends."""
    if not n:
        return pos
    residue = pos % _ALIGN
    last = int(_starts(layout, residue, n)[-1])
    return pos - residue + last + int(layout.sizes[last % _ALIGN])


@lru_cache(maxsize=256)
def _field_bytes(layout: ElementLayout, residue: int, n: int, field: str) -> np.ndarray:
    """Where the bytes (n × size) of ``field`` lie in a sequence's data beginning at ``residue``."""
    starts = _starts(layout, residue, n)
    at = starts + layout.offsets[field][starts % _ALIGN]
    out = at[:, None] + np.arange(layout.dtypes[field].itemsize)
    out.flags.writeable = False
    return out


class Columns:
    """The elements of a decoded fixed-layout sequence, read a field at a time.

    ``columns["pose__position__x"]`` is that field of every element, as NumPy's
    native type of the field: the very values rosbags would unpack one by one.
    Where the bytes lie is shared by every snapshot of the same length beginning
    at the same residue, so a snapshot costs one gather a field.
    """

    def __init__(
        self, layout: ElementLayout, payload: memoryview, pos: int, n: int, little: bool
    ) -> None:
        self._layout = layout
        self._residue = pos % _ALIGN
        self._bytes = np.frombuffer(payload, dtype=np.uint8)[pos - self._residue :]
        self._n = n
        self._little = little

    def __len__(self) -> int:
        return self._n

    def fields(self) -> list[str]:
        return list(self._layout.dtypes)

    def __getitem__(self, field: str) -> np.ndarray:
        dtype = self._layout.dtypes[field]
        if not self._little:
            dtype = dtype.newbyteorder(">")
        raw = self._bytes[_field_bytes(self._layout, self._residue, self._n, field)]
        return raw.view(dtype)[:, 0].astype(dtype.newbyteorder("="))

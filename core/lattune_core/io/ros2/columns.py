"""A sequence of fixed-layout messages read as columns: each field where CDR puts it.

rosbags decodes a 200-point trajectory snapshot into 200 objects of 15 fields,
3000 unpacks, of which the importer keeps two fields a point. When every field
of the sequence's element is a fixed-size number, CDR puts each one at an offset
that follows from where the element starts: every primitive is aligned to its
own size from the payload's start, and an element starts where the previous one
ends, aligned to its first field. So an element's layout depends only on its
start modulo 8, the starts of a sequence repeat with a period after at most 8
elements, and one field of the elements at one place in the period is a strided
view of the bytes: a field of every element is at most eight of them. The decoder
(:class:`.decode._Decoder`) checks this reading against rosbags' own decode for
each start and byte order before it relies on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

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
    _walks: dict[int, _Walk] = field(default_factory=dict, repr=False)  # by start residue

    def walk(self, residue: int) -> _Walk:
        """The starts of the elements of a sequence whose data begins at ``residue``.

        Each start follows from the previous one's residue, so the starts are walked
        until a residue repeats (at most 8 elements): a transient, then a period.
        """
        walk = self._walks.get(residue)
        if walk is None:
            starts: list[int] = []
            seen: dict[int, int] = {}
            pos = _aligned(residue, self.first_align)
            while pos % _ALIGN not in seen:
                seen[pos % _ALIGN] = len(starts)
                starts.append(pos)
                pos = _aligned(pos + int(self.sizes[pos % _ALIGN]), self.first_align)
            first = seen[pos % _ALIGN]
            walk = self._walks[residue] = _Walk(tuple(starts), first, pos - starts[first])
        return walk


@dataclass(frozen=True)
class _Walk:
    """Element starts from a sequence's data at its residue: ``starts[:first]`` once, then
    ``starts[first:]`` again every ``period`` bytes."""

    starts: tuple[int, ...]
    first: int
    period: int

    def start(self, k: int) -> int:
        """Where element ``k`` starts."""
        if k < self.first:
            return self.starts[k]
        cycles, j = divmod(k - self.first, len(self.starts) - self.first)
        return self.starts[self.first + j] + cycles * self.period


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


def sequence_end(layout: ElementLayout, pos: int, n: int) -> int:
    """Where a sequence of ``n`` elements whose data begins at ``pos`` ends."""
    if not n:
        return pos
    residue = pos % _ALIGN
    last = layout.walk(residue).start(n - 1)
    return pos - residue + last + int(layout.sizes[last % _ALIGN])


class Columns:
    """The elements of a decoded fixed-layout sequence, read a field at a time.

    ``columns["pose__position__x"]`` is that field of every element, as NumPy's
    native type of the field: the very values rosbags would unpack one by one.
    The elements at one place in the period lie ``period`` bytes apart, so each
    place is one strided view of the bytes (with the transient's few read alone).
    """

    def __init__(
        self, layout: ElementLayout, payload: memoryview, pos: int, n: int, little: bool
    ) -> None:
        """``payload``: the bytes after the encapsulation, ``n`` elements from ``pos``,
        which the caller has checked to lie within them."""
        self._layout = layout
        self._residue = pos % _ALIGN
        self._base = pos - self._residue  # starts are from here
        self._payload = payload
        self._n = n
        self._little = little

    def __len__(self) -> int:
        return self._n

    def fields(self) -> list[str]:
        return list(self._layout.dtypes)

    def __getitem__(self, name: str) -> np.ndarray:
        layout, n = self._layout, self._n
        dtype = layout.dtypes[name]
        if not self._little:
            dtype = dtype.newbyteorder(">")
        offsets = layout.offsets[name]
        walk = layout.walk(self._residue)
        out = np.empty(n, dtype=dtype.newbyteorder("="))
        places = len(walk.starts) - walk.first
        for k in range(min(n, len(walk.starts))):
            start = walk.starts[k]
            at = self._base + start + int(offsets[start % _ALIGN])
            if k < walk.first:
                out[k] = np.frombuffer(self._payload, dtype, 1, at)[0]
            else:
                count = (n - k + places - 1) // places
                out[k::places] = np.ndarray((count,), dtype, self._payload, at, (walk.period,))
        return out

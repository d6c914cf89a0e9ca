"""Whatever the bytes, the loader returns a valid drive log or raises DriveLogError, nothing else.

Inputs: random bytes, random MCAP record streams, random truncations and byte flips
of real logs, and random JSON payloads in valid MCAP containers. CI runs a small
derandomized budget (deterministic, a few seconds); set LATTUNE_FUZZ_EXAMPLES to
run every test with that many examples instead, e.g.
``LATTUNE_FUZZ_EXAMPLES=20000 pytest tests/test_loader_fuzz.py --hypothesis-show-statistics``.
"""

from __future__ import annotations

import io
import json
import os
import random
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType, Writer

from lattune_core.drive import DriveLog
from lattune_core.errors import DriveLogError
from lattune_core.io import load_drive_log, load_drive_segments, write_drive_log
from lattune_core.io.validate import REFERENCE_TOPIC, VEHICLE_FIELDS, VEHICLE_TOPIC

ROOT = Path(__file__).resolve().parents[1]
MAGIC = b"\x89MCAP0\r\n"
START_NS = 1_700_000_000_000_000_000
_EXAMPLES = int(os.environ.get("LATTUNE_FUZZ_EXAMPLES", "0"))


def budget(ci_examples: int) -> Callable[[Any], Any]:
    """CI's deterministic budget, or LATTUNE_FUZZ_EXAMPLES when set."""
    return settings(
        max_examples=_EXAMPLES or ci_examples,
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz") / "input.mcap"


def check_valid(drive: DriveLog, scratch: Path) -> None:
    """A returned drive obeys the format's rules: the writer, which enforces them, accepts it."""
    assert drive.n_samples >= 2 and drive.t[0] == 0.0 and np.all(np.diff(drive.t) > 0)
    for name in VEHICLE_FIELDS:
        assert np.all(np.isfinite(getattr(drive, name))), name
    assert all(isinstance(note, str) and "\n" not in note for note in drive.notes)
    write_drive_log(scratch.with_suffix(".check.mcap"), drive)


def survive(data: bytes, scratch: Path) -> None:
    """Load ``data`` every way there is; only DriveLog or DriveLogError may come back."""
    scratch.write_bytes(data)
    for load in (
        lambda: [load_drive_log(scratch)],
        lambda: load_drive_segments(scratch, use_intact=True),
    ):
        try:
            drives = load()
        except DriveLogError as exc:
            message = str(exc)
            assert message.startswith(f"{scratch}: ") and "\n" not in message, message
            event("refused: " + " ".join(message[len(str(scratch)) + 2 :].split()[:3]))
            continue
        event(f"loaded {len(drives)} drive(s)" + (" with notes" if drives[0].notes else ""))
        for drive in drives:
            check_valid(drive, scratch)


# --------------------------------------------------------------------------- raw bytes


@budget(150)
@given(data=st.binary(max_size=2048))
def test_random_bytes(scratch: Path, data: bytes) -> None:
    survive(data, scratch)


@budget(150)
@given(body=st.binary(max_size=2048), end_magic=st.booleans())
def test_random_bytes_after_the_magic(scratch: Path, body: bytes, end_magic: bool) -> None:
    survive(MAGIC + body + (MAGIC if end_magic else b""), scratch)


_OPCODES = st.sampled_from([0x00, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x0C, 0x0F, 0x80])


@st.composite
def record_streams(draw: st.DrawFn) -> bytes:
    """Well-framed records of any type with random bodies: the parser's own paths."""
    parts = [MAGIC]
    for _ in range(draw(st.integers(0, 8))):
        opcode = draw(_OPCODES)
        body = draw(st.binary(max_size=200))
        if opcode == 0x06 and draw(st.booleans()):  # a chunk with a plausible header
            records = draw(st.binary(max_size=150))
            compression = draw(st.sampled_from([b"", b"zstd", b"lz4", b"xz"]))
            body = (
                struct.pack("<QQQI", 0, 10, draw(st.integers(0, 400)), draw(st.integers(0, 3)))
                + struct.pack("<I", len(compression))
                + compression
                + struct.pack("<Q", len(records))
                + records
            )
        length = len(body) if draw(st.integers(0, 9)) else draw(st.integers(0, 2**64 - 1))
        parts.append(struct.pack("<BQ", opcode, length) + body)
    if draw(st.booleans()):
        parts.append(MAGIC)
    return b"".join(parts)


@budget(150)
@given(data=record_streams())
def test_random_record_streams(scratch: Path, data: bytes) -> None:
    survive(data, scratch)


# --------------------------------------------------------------------------- damaged real logs


def _logs() -> dict[str, bytes]:
    logs = {"good": (ROOT / "tests" / "bad_logs" / "good.mcap").read_bytes()}
    for name in ("test_track", "planted"):
        path = ROOT / "sample_logs" / f"{name}.mcap"
        if path.is_file():
            logs[name] = path.read_bytes()
    return logs


LOGS = _logs()


@budget(60)
@given(name=st.sampled_from(sorted(LOGS)), at=st.floats(0.0, 1.0))
def test_truncated_logs(scratch: Path, name: str, at: float) -> None:
    data = LOGS[name]
    survive(data[: int(at * len(data))], scratch)


@budget(100)
@given(
    name=st.sampled_from(sorted(LOGS)),
    flips=st.lists(
        st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 255)),
        min_size=1,
        max_size=6,
    ),
)
def test_flipped_bytes(scratch: Path, name: str, flips: list[tuple[float, int]]) -> None:
    data = bytearray(LOGS[name])
    for where, value in flips:
        data[int(where * len(data))] = value
    survive(bytes(data), scratch)


# --------------------------------------------------------------------------- random content


_JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**30), 10**30)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=6),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4)
    ),
    max_leaves=12,
)
_NUMBER = st.floats(-300, 300) | st.integers(-300, 300) | _JSON
_SAMPLE = st.fixed_dictionaries({name: _NUMBER for name in VEHICLE_FIELDS}) | _JSON


def _payload(value: Any) -> bytes:
    return json.dumps(value, allow_nan=True).encode()


@st.composite
def drive_logs(draw: st.DrawFn) -> bytes:
    """A valid MCAP container with drive-log channels and random content.

    Half are plausible drives (80 ms steps, with the odd gap, standstill or bad
    sample), so that loading, repairing and splitting are exercised, not only refusing.
    """
    plausible = draw(st.booleans())
    n = draw(st.integers(0, 60 if plausible else 12))  # wild samples are costly to draw
    rnd = random.Random(draw(st.integers(0, 2**32)))  # cheap choices for the plausible drives
    times, now, s = [], START_NS, 1.0
    samples: list[Any] = []
    for _ in range(n):
        if plausible:
            now += rnd.randrange(500_000_000, 3_000_000_000) if rnd.random() < 0.03 else 80_000_000
            v = 0.0 if rnd.random() < 0.03 else 12.0
            sample: Any = {"s": s, "v": v, "d": 0.1, "theta": 0.0, "kappa": 0.001}
            s += v * 0.08
            samples.append(draw(_SAMPLE) if rnd.random() < 0.03 else sample)
        else:
            now = max(now + draw(st.integers(-50_000_000, 3_000_000_000)), 0)
            samples.append(draw(_SAMPLE))
        times.append(now)
    points = draw(st.integers(2, 6))
    reference: Any = {
        "s": [1000.0 * i / (points - 1) for i in range(points)],
        "theta": [0.0] * points,
        "kappa": [0.001] * points,
    }
    if not plausible and draw(st.booleans()):
        reference = draw(_JSON)
    encoding = "json" if plausible or draw(st.booleans()) else "cdr"
    options = {
        "compression": draw(st.sampled_from(list(CompressionType))),
        "use_chunking": draw(st.booleans()),
        "chunk_size": draw(st.sampled_from([256, 1 << 20])),
    }
    stream = io.BytesIO()
    writer = Writer(stream, **options)
    writer.start()
    vehicle = writer.register_channel(VEHICLE_TOPIC, encoding, 0)
    ref = writer.register_channel(REFERENCE_TOPIC, "json", 0)
    writer.add_message(ref, times[0] if times else START_NS, _payload(reference), 0)
    for log_time, sample in zip(times, samples, strict=True):
        writer.add_message(vehicle, log_time, _payload(sample), log_time)
    writer.finish()
    return stream.getvalue()


@budget(120)
@given(data=drive_logs())
def test_random_json_in_valid_containers(scratch: Path, data: bytes) -> None:
    survive(data, scratch)

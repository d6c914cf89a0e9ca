"""The one loader: sniffing, inspect(), and the public validated constructor with several paths."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from lattune_core.errors import DriveLogError
from lattune_core.io import (
    drive_from_arrays,
    inspect,
    load,
    load_drive_log,
    load_drive_segments,
    write_drive_log,
)
from lattune_core.io.load import sniff
from lattune_core.reference import ReferencePath


def path(length: float, turn: float) -> ReferencePath:
    s = np.linspace(0.0, length, 11)
    return ReferencePath(s, turn * s / length, np.full(11, turn / length))


def test_several_references_round_trip(tmp_path: Path) -> None:
    t = np.arange(20) * 0.1
    s = 2.0 + 1.5 * t
    index = np.repeat([0, 1], 10)
    drive = drive_from_arrays(
        t, s, np.full(20, 15.0), np.zeros(20), np.zeros(20), np.zeros(20),
        [path(50.0, 0.1), path(60.0, -0.2)], {"track": "two paths"}, reference_index=index,
    )  # fmt: skip
    write_drive_log(tmp_path / "two.mcap", drive)
    loaded = load_drive_log(tmp_path / "two.mcap")
    np.testing.assert_array_equal(loaded.reference_index, index)
    assert [r.length for r in loaded.references] == [50.0, 60.0]
    with pytest.raises(DriveLogError, match=r"reference_index must start at 0 and step by 0 or 1"):
        drive_from_arrays(
            t, s, np.full(20, 15.0), np.zeros(20), np.zeros(20), np.zeros(20),
            [path(50.0, 0.1), path(60.0, -0.2)], reference_index=index[::-1],
        )  # fmt: skip


def test_load_reads_a_lattune_log_as_its_segments(bad_logs: Path, test_track_path: Path) -> None:
    assert sniff(test_track_path) == "lattune"
    gap = bad_logs / "gap.mcap"
    got, want = load(gap), load_drive_segments(gap)
    assert [d.n_samples for d in got] == [d.n_samples for d in want] and len(got) == 2
    assert got[0].sha256 == want[0].sha256 is not None


def test_inspect_a_lattune_log(test_track_path: Path) -> None:
    info = inspect(test_track_path)
    assert info.kind == "lattune" and info.roles == {} and info.problems == ()
    assert [(t.topic, t.type, t.encoding) for t in info.topics] == [
        ("/lattune/vehicle", "lattune.VehicleState", "json"),
        ("/lattune/reference", "lattune.ReferencePath", "json"),
    ]
    assert {t.topic: t.count for t in info.topics}["/lattune/vehicle"] == 940


def test_sniffing_needs_only_the_header(tmp_path: Path) -> None:
    refusals = {
        "empty": "not a valid MCAP file: it ends early",
        "text": "not a valid MCAP file: it does not start (or end) with the MCAP magic bytes",
        "magic": "truncated at byte 8 (no footer; after a whole record): no complete sample",
    }
    contents = {"empty": b"", "text": b"x,y\n1,2\n", "magic": b"\x89MCAP0\r\n"}
    for name, data in contents.items():
        (tmp_path / name).write_bytes(data)
        assert sniff(tmp_path / name) == "lattune"  # left to the lattune reader to refuse
        with pytest.raises(DriveLogError, match=re.escape(refusals[name])):
            load(tmp_path / name)

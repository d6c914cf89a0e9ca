"""Every file in tests/bad_logs/ gets exactly the behaviour docs/bad_logs.md promises.

The corpus is made by scripts/make_bad_logs.py; a refusal is checked by its
message, a recovery by its notes and by comparing the samples it keeps with the
intact log they came from.
"""

from __future__ import annotations

import importlib.util
import json
import re
import sys
import tracemalloc
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from lattune_core.drive import DriveLog
from lattune_core.errors import DamagedLogError, DriveLogError
from lattune_core.io import LoadLimits, load_drive_log, load_drive_segments, write_drive_log
from lattune_core.repair import SplitPlan, plan_segments

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / "tests" / "bad_logs"
DOC = ROOT / "docs" / "bad_logs.md"
VEHICLE = "/lattune/vehicle"
START_NS = 1_700_000_000_000_000_000


def _generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "make_bad_logs", ROOT / "scripts/make_bad_logs.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("make_bad_logs", module)
    spec.loader.exec_module(module)
    return module


make_bad_logs = _generator()


def bad(name: str) -> Path:
    return CORPUS / name


def refusal(name: str, **options: object) -> str:
    """The one-line message load_drive_log gives, checked for the things every message has."""
    path = bad(name)
    with pytest.raises(DriveLogError) as info:
        load_drive_log(path, **options)  # type: ignore[arg-type]
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert "\n" not in message
    return message[len(f"{path}: ") :]


def notes(drive: DriveLog) -> list[str]:
    """The notes without the path every note starts with."""
    prefix = f"{drive.source}: "
    assert all(note.startswith(prefix) for note in drive.notes), drive.notes
    return [note[len(prefix) :] for note in drive.notes]


@pytest.fixture(scope="module")
def good() -> DriveLog:
    return load_drive_log(bad("good.mcap"))


def assert_samples(drive: DriveLog, whole: DriveLog, keep: slice | np.ndarray) -> None:
    """``drive`` holds exactly samples ``keep`` of ``whole``, time-shifted to start at 0."""
    for name in ("s", "v", "d", "theta", "kappa"):
        assert np.array_equal(getattr(drive, name), getattr(whole, name)[keep]), name
    absolute = whole.start_time_ns + np.rint(whole.t[keep] * 1e9).astype(np.int64)
    assert drive.start_time_ns == absolute[0]
    assert np.array_equal(drive.start_time_ns + np.rint(drive.t * 1e9).astype(np.int64), absolute)


def assert_round_trips(drive: DriveLog, tmp_path: Path) -> None:
    """A recovered drive or segment is a valid drive log in its own right."""
    path = tmp_path / "again.mcap"
    write_drive_log(path, drive)
    again = load_drive_log(path)
    assert np.array_equal(again.t, drive.t) and np.array_equal(again.d, drive.d)
    assert again.start_time_ns == drive.start_time_ns


# --------------------------------------------------------------------------- the corpus itself


def test_regenerating_gives_identical_bytes(tmp_path: Path) -> None:
    written = make_bad_logs.write_corpus(tmp_path)
    assert sorted(p.name for p in written) == sorted(p.name for p in CORPUS.glob("*.mcap")), (
        "tests/bad_logs is stale: run scripts/make_bad_logs.py"
    )
    for path in written:
        assert path.read_bytes() == (CORPUS / path.name).read_bytes(), path.name


def test_corpus_files_are_small() -> None:
    assert all(p.stat().st_size < 64 * 1024 for p in CORPUS.glob("*.mcap"))


def test_every_case_is_documented() -> None:
    documented = set(re.findall(r"^\| `([a-z_]+\.mcap)` \|", DOC.read_text(), flags=re.M))
    assert documented == set(make_bad_logs.CASES)


def test_good_control_loads_cleanly(good: DriveLog) -> None:
    assert good.n_samples == 100 and good.notes == ()
    assert good.metadata == {"vehicle": "corpus car"}
    assert load_drive_segments(bad("good.mcap"))[0].notes == ()


# --------------------------------------------------------------------------- refusals


def _at(k: int, ms: int | None = None) -> str:
    ms = 80 * k if ms is None else ms
    return (
        f"channel {VEHICLE}, sample {k} (t={ms / 1000:.3f} s, log_time {START_NS + ms * 10**6} ns)"
    )


REFUSED = {
    "truncated_early.mcap": (
        "truncated at byte 1767 (no footer; inside a chunk record from byte 328): only 9 "
        "complete sample(s), t = 0.00…0.64 s: too little to tune on (a drive needs at least 2 "
        "samples over 1 s)"
    ),
    "gigantic_record.mcap": (
        "the message record at byte 4585 declares 1099511627776 bytes, more than the "
        "67108864 bytes lattune reads in one record (LoadLimits.max_record_bytes): a corrupt "
        "size, or a recording with bigger records, which only Python reads: "
        "load(path, limits=LoadLimits(max_record_bytes=...))"
    ),
    "huge_declared_chunk.mcap": (
        "the chunk at byte 4585 declares 1073872896 bytes once decompressed, more than the "
        "67108864 bytes lattune reads in one record (LoadLimits.max_record_bytes)"
    ),
    "not_mcap.mcap": (
        "not a valid MCAP file: it does not start (or end) with the MCAP magic bytes"
    ),
    "empty.mcap": "not a valid MCAP file: it ends early (truncated, or still being written)",
    "rosbag_like.mcap": (
        f"not a lattune drive log: no channel {VEHICLE} (it has /rosout, /tf, /parameter_events)"
    ),
    "no_reference.mcap": (
        "channel /lattune/reference is missing; a drive log needs its reference path"
    ),
    "wrong_encoding.mcap": f"channel {VEHICLE}: message encoding is 'cdr', expected 'json'",
    "missing_field.mcap": f"{_at(37)}: field 'd' is missing (fields present: kappa, s, theta, v)",
    "null_value.mcap": f"{_at(41)}: field 'kappa' is null",
    "nan_value.mcap": f"{_at(53)}: field 'v' is not finite (nan)",
    "huge_integer.mcap": f"{_at(12)}: payload is not valid JSON (an integer of more than",
    "negative_speed.mcap": f"{_at(61)}: speed v is negative (-0.4 m/s)",
    "absurd_d.mcap": (
        f"{_at(17)}: field 'd' is 250.0 m, beyond ±100 m: not a plausible value (a unit or "
        "encoding error?)"
    ),
    "absurd_kappa.mcap": f"{_at(23)}: field 'kappa' is 5.7 1/m, beyond ±1 1/m",
    "duplicate_timestamps.mcap": (
        f"{_at(44, 43 * 80)}: has the same time as sample 43 (log_time "
        f"{START_NS + 43 * 80 * 10**6} ns); samples must be sorted by strictly increasing log_time"
    ),
    "backwards_timestamps.mcap": (
        f"{_at(71, 70 * 80 - 1)}: has an earlier time than sample 70 (log_time "
        f"{START_NS + 70 * 80 * 10**6} ns)"
    ),
    "reference_not_increasing.mcap": (
        f"channel /lattune/reference, message 0 (log_time {START_NS} ns): s does not strictly "
        "increase at index 7 (60.0 after 60.0)"
    ),
    "reference_too_short.mcap": (
        f"{_at(58)}: s=60.68 m lies outside reference 0, which covers s=0.0..60.0 m: the "
        "reference is shorter than the drive, which goes on to s=100.04 m at sample 99 "
        "(t=7.920 s)"
    ),
    "standstill_only.mcap": (
        f"channel {VEHICLE}: nothing is left to tune on once the log is split: cut out a "
        "standstill (v < 0.1 m/s for 7.920 s) from sample 0 (t=0.000 s) to sample 99 (t=7.920 s)"
    ),
}


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_refused_with_its_message(name: str) -> None:
    message = refusal(name)
    assert message.startswith(REFUSED[name]), message
    # Nothing here is damage, so asking for the intact parts changes nothing.
    with pytest.raises(DriveLogError, match=re.escape(REFUSED[name])):
        load_drive_segments(bad(name), use_intact=True)


# --------------------------------------------------------------------------- damage


CHUNK_2 = (
    f"it held log_time {START_NS + 3_200_000_000}..{START_NS + 4_720_000_000} ns, "
    "t = 3.200…4.720 s, between intact samples 39 (t=3.120 s) and 40 (t=4.800 s)"
)
DAMAGED_CHUNK = {
    "crc_mismatch.mcap": "crc validation failed (stored 0x",
    "undecodable_chunk.mcap": "it does not decompress (zstd: ",
    "decompression_bomb.mcap": "it decompresses to more than its declared 1798 bytes",
}
USE_INTACT = "refusing to tune on a damaged log: use the intact parts with --use-intact"


@pytest.mark.parametrize("name", sorted(DAMAGED_CHUNK))
def test_damaged_chunk_names_its_time_range_and_the_option(name: str) -> None:
    message = refusal(name)
    with pytest.raises(DamagedLogError) as info:  # so that an app can offer the intact parts
        load_drive_log(bad(name))
    assert info.value.damage == str(info.value).removesuffix(
        ": use the intact parts with --use-intact (use_intact=True in Python)"
    )
    assert message.startswith(f"chunk at byte 4585 is damaged: {DAMAGED_CHUNK[name]}"), message
    assert message.endswith(f"; {CHUNK_2}; {USE_INTACT} (use_intact=True in Python)"), message


@pytest.mark.parametrize("name", sorted(DAMAGED_CHUNK))
def test_use_intact_skips_the_chunk_and_splits_at_the_gap(
    name: str, good: DriveLog, tmp_path: Path
) -> None:
    # The hole is a 1.68 s gap, more than 5 × 80 ms: the drive has to be split.
    message = refusal(name, use_intact=True)
    assert "the drive has to be split into 2 segments, at a gap of 1.680 s between sample 39 " in (
        message
    )
    first, second = load_drive_segments(bad(name), use_intact=True)
    assert_samples(first, good, slice(0, 40))
    assert_samples(second, good, slice(60, 100))  # chunk 2 held samples 40..59
    for segment in (first, second):
        said = notes(segment)
        assert said[0].startswith(
            f"use_intact: chunk at byte 4585 is damaged: {DAMAGED_CHUNK[name]}"
        )
        assert said[0].endswith(f"{CHUNK_2}; its samples are left out")
        assert said[1].startswith("split at a gap of 1.680 s between sample 39 (t=3.120 s) and ")
        assert_round_trips(segment, tmp_path)
    assert notes(first)[-1] == "segment 1 of 2: samples 0..39 of the log, t = 0.000…3.120 s"
    assert notes(second)[-1] == "segment 2 of 2: samples 40..79 of the log, t = 4.800…7.920 s"


def test_corrupt_length_in_a_complete_file(good: DriveLog) -> None:
    message = refusal("corrupt_length.mcap")
    assert message.startswith(
        "the file from byte 4585 on is damaged: the chunk record there declares 1000000 bytes, "
        "more than the 5586 left in the file, after intact sample 39 (t=3.120 s); "
    )
    drive = load_drive_log(bad("corrupt_length.mcap"), use_intact=True)
    assert_samples(drive, good, slice(0, 40))
    assert notes(drive)[0].endswith("; its samples are left out")


def test_data_section_crc_cannot_say_where() -> None:
    message = refusal("unchunked_data_crc.mcap")
    assert message.startswith("the data section is damaged: crc validation failed (stored 0x")
    assert "no chunk CRC covers, so which samples it hit is unknown; " + USE_INTACT in message
    drive = load_drive_log(bad("unchunked_data_crc.mcap"), use_intact=True)
    assert drive.n_samples == 100
    assert notes(drive)[0].endswith("so which samples it hit is unknown; tuning on it as is")


# --------------------------------------------------------------------------- truncation


def test_truncated_recovers_the_complete_samples(good: DriveLog, tmp_path: Path) -> None:
    drive = load_drive_log(bad("truncated.mcap"))
    assert notes(drive) == [
        "truncated at byte 7444 (no footer; inside a chunk record from byte 6432): recovered "
        "70 complete samples, t = 0.00…5.52 s"
    ]
    assert_samples(drive, good, slice(0, 70))  # 3 whole chunks and 10 samples of the 4th
    assert_round_trips(drive, tmp_path)


def test_zero_filled_tail_is_a_truncation(good: DriveLog) -> None:
    drive = load_drive_log(bad("zero_tail.mcap"))
    assert notes(drive) == [
        "truncated at byte 6432 (no footer; the remaining 4096 bytes are zeros): recovered 60 "
        "complete samples, t = 0.00…4.72 s"
    ]
    assert_samples(drive, good, slice(0, 60))


def test_missing_footer_after_the_data_section(good: DriveLog) -> None:
    drive = load_drive_log(bad("no_footer.mcap"))
    assert notes(drive) == [
        "the file ends at byte 10143 without the MCAP footer (truncated after the data "
        "section, so every message is intact)"
    ]
    assert_samples(drive, good, slice(None))


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize("where", ["late in the chunk", "after the chunk", "in the summary"])
def test_truncated_sample_log(
    test_track: DriveLog, tmp_path: Path, compression: str, where: str
) -> None:
    """A crash mid-write of the real log: a cut-off chunk still gives its whole blocks."""
    whole = tmp_path / "whole.mcap"
    write_drive_log(whole, test_track, compression=compression)  # type: ignore[arg-type]
    data = whole.read_bytes()
    (chunk,) = make_bad_logs.chunk_offsets(data)
    length = int.from_bytes(data[chunk + 1 : chunk + 9], "little")
    cut = {
        "late in the chunk": chunk + 9 + int(0.97 * length),
        "after the chunk": chunk + 9 + length + 20,  # inside the first message index
        "in the summary": len(data) - 5,
    }[where]
    path = tmp_path / "crashed.mcap"
    path.write_bytes(data[:cut])
    drive = load_drive_log(path)
    n = drive.n_samples
    assert_samples(drive, test_track, slice(0, n))
    (note,) = notes(drive)
    if where == "late in the chunk":  # the last compressed block is cut off, the others whole
        assert 0 < n < test_track.n_samples
        assert note == (
            f"truncated at byte {cut} (no footer; inside a chunk record from byte {chunk}): "
            f"recovered {n} complete samples, t = 0.00…{test_track.t[n - 1]:.2f} s"
        )
    elif where == "after the chunk":
        assert n == test_track.n_samples
        assert note.startswith(f"truncated at byte {cut} (no footer; inside a message index ")
    else:
        assert n == test_track.n_samples
        assert note.startswith(f"the file ends at byte {cut} without the MCAP footer")


def test_truncated_before_any_sample(test_track_path: Path, tmp_path: Path) -> None:
    path = tmp_path / "crashed.mcap"
    data = test_track_path.read_bytes()
    cut = make_bad_logs.chunk_offsets(data)[0] + 2000  # inside the first zstd block
    path.write_bytes(data[:cut])
    with pytest.raises(DriveLogError, match=rf"truncated at byte {cut} .*: no complete sample on "):
        load_drive_log(path)


# --------------------------------------------------------------------------- resource bounds


def test_decompression_bomb_stays_bounded() -> None:
    """The chunk inflates to 1 GiB; the loader stops one byte past the declared 1798."""
    tracemalloc.start()
    try:
        with pytest.raises(DriveLogError, match="decompresses to more than its declared"):
            load_drive_log(bad("decompression_bomb.mcap"))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 * 2**20


def test_raised_record_limit_still_meets_the_total_limit() -> None:
    limits = LoadLimits(max_record_bytes=2 * 2**30)
    with pytest.raises(DriveLogError) as info:
        load_drive_log(bad("huge_declared_chunk.mcap"), limits=limits)
    assert str(info.value).endswith(
        "the chunk at byte 4585 would decompress to 1073872896 more bytes, beyond the "
        "1073741824 bytes lattune decompresses for the whole file "
        "(LoadLimits.max_decompressed_bytes): a decompression bomb, or a recording bigger "
        "than that, which only Python reads: "
        "load(path, limits=LoadLimits(max_decompressed_bytes=...))"
    )


def test_small_limits_refuse_an_ordinary_file(test_track_path: Path) -> None:
    with pytest.raises(DriveLogError, match="max_decompressed_bytes"):
        load_drive_log(test_track_path, limits=LoadLimits(max_decompressed_bytes=100_000))
    with pytest.raises(DriveLogError, match=r"metadata record at byte \d+ declares \d+ bytes"):
        load_drive_log(test_track_path, limits=LoadLimits(max_record_bytes=200))


@pytest.mark.parametrize("value", [0, -1, 1.5, True, None])
def test_limits_must_be_positive_ints(value: object) -> None:
    with pytest.raises(ValueError, match=r"LoadLimits\.max_record_bytes must be a positive int"):
        LoadLimits(max_record_bytes=value)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- segments


def test_gap_splits_the_drive(good: DriveLog, tmp_path: Path) -> None:
    gap = (
        "a gap of 2.080 s between sample 49 (t=3.920 s) and sample 50 (t=6.000 s), more than "
        "5 × the median sample interval (0.080 s)"
    )
    assert refusal("gap.mcap") == (
        f"channel {VEHICLE}: the drive has to be split into 2 segments, at {gap}; "
        "load_drive_segments() gives the segments to tune on"
    )
    first, second = load_drive_segments(bad("gap.mcap"))
    assert notes(first) == [
        f"split at {gap}",
        "segment 1 of 2: samples 0..49 of the log, t = 0.000…3.920 s",
    ]
    assert notes(second)[-1] == "segment 2 of 2: samples 50..99 of the log, t = 6.000…9.920 s"
    for segment, keep in ((first, slice(0, 50)), (second, slice(50, 100))):
        for name in ("s", "v", "d", "theta", "kappa"):
            assert np.array_equal(getattr(segment, name), getattr(good, name)[keep])
        assert segment.t[0] == 0.0 and segment.references[0] is not None
        assert_round_trips(segment, tmp_path)
    assert second.start_time_ns == START_NS + 6_000_000_000


def test_gap_leaving_a_short_tail_is_one_segment(good: DriveLog) -> None:
    drive = load_drive_log(bad("gap_short_tail.mcap"))
    assert notes(drive) == [
        "split at a gap of 2.080 s between sample 95 (t=7.600 s) and sample 96 (t=9.680 s), "
        "more than 5 × the median sample interval (0.080 s)",
        "dropped samples 96..99 (t = 9.680…9.920 s): 4 sample(s) over 0.240 s, less than the "
        "2 samples and 1 s a segment needs",
        "segment 1 of 1: samples 0..95 of the log, t = 0.000…7.600 s",
    ]
    assert_samples(drive, good, slice(0, 96))


def test_standstill_in_the_middle_is_cut_out(tmp_path: Path) -> None:
    still = (
        "a standstill (v < 0.1 m/s for 3.120 s) from sample 40 (t=3.200 s) to sample 79 (t=6.320 s)"
    )
    assert refusal("standstill_middle.mcap").startswith(
        f"channel {VEHICLE}: the drive has to be split into 2 segments, at {still}; "
    )
    first, second = load_drive_segments(bad("standstill_middle.mcap"))
    assert (first.n_samples, second.n_samples) == (40, 20)
    assert notes(first)[0] == f"cut out {still}"
    assert notes(second)[-1] == "segment 2 of 2: samples 80..99 of the log, t = 6.400…7.920 s"
    assert np.all(first.v >= 0.1) and np.all(second.v >= 0.1)
    assert_round_trips(second, tmp_path)


def test_standstill_at_the_start_is_trimmed() -> None:
    drive = load_drive_log(bad("standstill_start.mcap"))
    assert drive.n_samples == 70 and drive.t[0] == 0.0
    assert notes(drive) == [
        "cut out a standstill (v < 0.1 m/s for 2.320 s) from sample 0 (t=0.000 s) to sample 29 "
        "(t=2.320 s)",
        "segment 1 of 1: samples 30..99 of the log, t = 2.400…7.920 s",
    ]
    assert drive.start_time_ns == START_NS + 2_400_000_000


def test_segments_of_an_intact_log_are_the_log(test_track: DriveLog, test_track_path: Path):
    (whole,) = load_drive_segments(test_track_path)
    assert whole.notes == () and whole.n_samples == test_track.n_samples


# ------------------------------------------------------------------- what the loader touches


_WATCHED: list[str] | None = None  # events seen while watching, or None when not watching
_SUSPECT = ("exec", "compile", "pickle.find_class", "marshal.loads", "subprocess.Popen")


def _audit(event: str, args: tuple[object, ...]) -> None:
    if _WATCHED is not None and (event == "open" or event in _SUSPECT):
        _WATCHED.append(f"open {args[0]}" if event == "open" else event)


@pytest.fixture(scope="module")
def audit() -> None:
    sys.addaudithook(_audit)  # hooks cannot be removed; this one only records while watching


@pytest.mark.parametrize("name", ["good.mcap", "truncated.mcap", "crc_mismatch.mcap"])
def test_reads_only_the_named_file_and_evaluates_nothing(audit: None, name: str) -> None:
    global _WATCHED
    path = bad(name)
    load_drive_segments(path, use_intact=True)  # warm up: imports happen before watching
    _WATCHED = []
    try:
        load_drive_segments(path, use_intact=True)
        seen = _WATCHED
    finally:
        _WATCHED = None
    assert seen == [f"open {path}"]


# --------------------------------------------------------------------------- thresholds


def _plan(t: list[float], v: list[float]) -> SplitPlan:
    return plan_segments(np.array(t), np.array(v))


def test_thresholds_are_strict() -> None:
    t = [0.1 * k for k in range(30)]
    # A gap of exactly 5 median intervals is not yet a gap; a little more is.
    assert _plan([*t[:15], *(x + 0.4 for x in t[15:])], [10.0] * 30).cuts == ()
    assert len(_plan([*t[:15], *(x + 0.41 for x in t[15:])], [10.0] * 30).cuts) == 1
    # Standing still for exactly 1 s is kept; a little longer is cut.
    still = [10.0] * 10 + [0.0] * 11 + [10.0] * 9  # samples 10..20: t = 1.0 … 2.0
    assert _plan(t, still).cuts == ()
    plan = _plan(t, [10.0] * 12 + [0.05] * 12 + [10.0] * 6)
    assert [c.removes_samples for c in plan.cuts] == [True]
    assert plan.segments == ((0, 12),)  # 0..11 spans 1.1 s; 24..29 only 0.5 s: dropped
    assert plan.dropped[0].startswith("samples 24..29 (t = 2.400…2.900 s): 6 sample(s) over ")


def test_a_plan_without_cuts_keeps_everything() -> None:
    plan = _plan([0.0, 0.5], [0.0, 0.0])  # too short to be a standstill, and not cut
    assert plan == SplitPlan(((0, 2),), (), ())


# --------------------------------------------------------------------------- text from the file


def _tiny_log(path: Path, vehicle_topic: str, payload: bytes, encoding: str = "json") -> Path:
    from mcap.writer import Writer  # the plain writer: topics and payloads can be anything

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        vehicle = writer.register_channel(vehicle_topic, encoding, 0)
        reference = writer.register_channel("/lattune/reference", "json", 0)
        writer.add_message(reference, START_NS, b'{"s":[0,100],"theta":[0,0],"kappa":[0,0]}', 0)
        for k in range(3):
            writer.add_message(vehicle, START_NS + k * 10**8, payload, 0)
        writer.finish()
    return path


@pytest.mark.parametrize(
    ("topic", "payload", "encoding", "expected"),
    [
        (
            "/lattune/vehicle",
            b'{"\\n": null}',
            "json",
            "field 's' is missing (fields present: '\\n')",
        ),
        (
            "/lattune/vehicle",
            json.dumps({f"k{i}": 0 for i in range(20)}).encode(),
            "json",
            "(fields present: k0, k1, k10, k11, k12, k13, k14, k15 and 12 more)",
        ),
        ("/cam\nera", b"{}", "json", "no channel /lattune/vehicle (it has '/cam\\nera', "),
        ("/x" * 50, b"{}", "json", "(it has '/x/x/x/x/x/x/x/x/x/x/x/x/x/x/x/x/x/x/x/x'…, "),
        ("/lattune/vehicle", b"{}", "c\rdr", "message encoding is 'c\\rdr', expected 'json'"),
    ],
)
def test_text_from_the_file_cannot_break_the_line(
    tmp_path: Path, topic: str, payload: bytes, encoding: str, expected: str
) -> None:
    path = _tiny_log(tmp_path / "text.mcap", topic, payload, encoding)
    with pytest.raises(DriveLogError) as info:
        load_drive_log(path)
    message = str(info.value)
    assert expected in message and "\n" not in message and "\r" not in message, message

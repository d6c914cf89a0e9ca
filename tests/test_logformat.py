"""The drive-log MCAP format: exact round trips, reproducible bytes, and clear refusals."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.records import Channel, Chunk, Header, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from lattune_core.drive import DriveLog
from lattune_core.errors import DriveLogError
from lattune_core.io import drive_from_arrays, file_sha256, load_drive_log, write_drive_log
from lattune_core.io.lattune_layout import REFERENCE_SCHEMA_NAME, VEHICLE_SCHEMA_NAME
from lattune_core.io.validate import REFERENCE_TOPIC, VEHICLE_TOPIC
from lattune_core.io.write import WRITER_LIBRARY
from lattune_core.reference import ReferencePath

ROSBAG_DIR = Path(__file__).parents[1].parent / "shared" / "data" / "rosbag2-mcap"
START_NS = 1_700_000_000_000_000_000
FIELDS = ("t", "s", "v", "d", "theta", "kappa", "reference_index")


def straight(s0: float = 0.0, s1: float = 100.0, points: int = 21) -> ReferencePath:
    s = np.linspace(s0, s1, points)
    return ReferencePath(s=s, theta=0.01 * s, kappa=np.full(points, 0.01))


def make_drive(dt: float = 0.1, n: int = 40, **metadata: str) -> DriveLog:
    t = np.arange(n) * dt
    return drive_from_arrays(
        t,
        s=5.0 + 10.0 * t,
        v=np.full(n, 10.0),
        d=0.3 * np.sin(t) - 0.1,
        theta=0.01 * (5.0 + 10.0 * t) + 0.02 * np.cos(t),
        kappa=0.01 + 1e-3 * np.sin(3 * t),
        reference=straight(0.0, 300.0, 31),
        metadata=metadata,
        start_time_ns=START_NS,
    )


def sample(k: int, **override: Any) -> dict[str, Any]:
    """A valid vehicle payload for sample k of a 10 m/s drive on ``straight()``."""
    fields: dict[str, Any] = {"s": 1.0 + k, "v": 10.0, "d": 0.1, "theta": 0.0, "kappa": 0.0}
    fields.update(override)
    return fields


def ref_payload(ref: ReferencePath) -> dict[str, Any]:
    return {"s": ref.s.tolist(), "theta": ref.theta.tolist(), "kappa": ref.kappa.tolist()}


Payload = dict[str, Any] | list[Any] | bytes


def write_raw(
    path: Path,
    vehicle: list[tuple[int, Payload]] | None,
    reference: list[tuple[int, Payload]] | None,
    *,
    vehicle_encoding: str = "json",
) -> Path:
    """An MCAP written with the plain mcap writer, so payloads can be anything.

    ``None`` leaves the channel out; ``bytes`` payloads are written as they are.
    """
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        channels = {}
        for topic, messages, encoding in (
            (VEHICLE_TOPIC, vehicle, vehicle_encoding),
            (REFERENCE_TOPIC, reference, "json"),
        ):
            if messages is not None:
                schema = writer.register_schema(topic, "jsonschema", b"{}")
                channels[topic] = writer.register_channel(topic, encoding, schema)
        for topic, messages in ((REFERENCE_TOPIC, reference), (VEHICLE_TOPIC, vehicle)):
            for log_time, payload in messages or []:
                data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
                writer.add_message(channels[topic], log_time, data, log_time)
        writer.finish()
    return path


def vehicle_messages(n: int = 10, dt_ns: int = 100_000_000, **bad: Payload) -> list:
    """n valid samples; ``bad={"k3": payload}`` replaces sample 3's payload."""
    return [(START_NS + k * dt_ns, bad.get(f"k{k}", sample(k))) for k in range(n)]


def refuse(path: Path) -> str:
    with pytest.raises(DriveLogError) as info:
        load_drive_log(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert "Traceback" not in message
    return message


def assert_same_drive(a: DriveLog, b: DriveLog) -> None:
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert len(a.references) == len(b.references)
    for ra, rb in zip(a.references, b.references, strict=True):
        for name in ("s", "theta", "kappa"):
            assert np.array_equal(getattr(ra, name), getattr(rb, name)), name
    assert dict(a.metadata) == dict(b.metadata)
    assert a.start_time_ns == b.start_time_ns


# --------------------------------------------------------------------------- round trip


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_is_exact(tmp_path: Path, compression: str) -> None:
    drive = make_drive(vehicle="sim", seed="7", weights="q_d=1.0, q_theta=2.5")
    path = tmp_path / "drive.mcap"
    write_drive_log(path, drive, compression=compression)  # type: ignore[arg-type]
    loaded = load_drive_log(path)
    assert_same_drive(drive, loaded)
    assert loaded.source == str(path)
    assert loaded.t[0] == 0.0 and loaded.t.dtype == np.float64
    assert loaded.metadata == {"seed": "7", "vehicle": "sim", "weights": "q_d=1.0, q_theta=2.5"}


def test_rewrite_is_byte_identical(tmp_path: Path) -> None:
    drive = make_drive(track="oval", driver="a")
    first, second, again = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    write_drive_log(first, drive)
    write_drive_log(second, make_drive(driver="a", track="oval"))  # metadata order irrelevant
    write_drive_log(again, load_drive_log(first))
    assert first.read_bytes() == second.read_bytes() == again.read_bytes()
    assert file_sha256(first) == file_sha256(again)
    assert len(file_sha256(first)) == 64


def test_written_file_declares_schemas_and_fixed_header(tmp_path: Path) -> None:
    path = tmp_path / "drive.mcap"
    write_drive_log(path, make_drive(n=5))
    with open(path, "rb") as stream:
        records = list(StreamReader(stream, validate_crcs=True).records)
    header = next(r for r in records if isinstance(r, Header))
    assert header.library == WRITER_LIBRARY
    schemas = {r.name: r for r in records if isinstance(r, Schema)}
    assert set(schemas) == {VEHICLE_SCHEMA_NAME, REFERENCE_SCHEMA_NAME}
    for schema in schemas.values():
        assert schema.encoding == "jsonschema"
        assert json.loads(schema.data)["type"] == "object"
    channels = {r.topic: r.message_encoding for r in records if isinstance(r, Channel)}
    assert channels == {VEHICLE_TOPIC: "json", REFERENCE_TOPIC: "json"}
    messages = [r for r in records if isinstance(r, Message)]
    assert all(m.publish_time == m.log_time for m in messages)
    assert [m.log_time for m in messages] == sorted(m.log_time for m in messages)


@pytest.mark.parametrize("dt_ns", [80_000_000, 100_000_000])
def test_sample_rates(tmp_path: Path, dt_ns: int) -> None:
    path = write_raw(
        tmp_path / "rate.mcap", vehicle_messages(30, dt_ns), [(START_NS, ref_payload(straight()))]
    )
    drive = load_drive_log(path)
    assert drive.n_samples == 30
    assert drive.start_time_ns == START_NS
    assert np.array_equal(drive.t, np.arange(30) * dt_ns / 1e9)
    assert np.allclose(drive.dt, dt_ns / 1e9, rtol=0, atol=1e-12)
    rewritten = tmp_path / "rewritten.mcap"
    write_drive_log(rewritten, drive)
    assert_same_drive(drive, load_drive_log(rewritten))


@pytest.mark.parametrize("dt", [0.08, 0.1])
def test_generated_rates_round_trip(tmp_path: Path, dt: float) -> None:
    drive = make_drive(dt=dt, n=200)
    path = tmp_path / "gen.mcap"
    write_drive_log(path, drive)
    assert_same_drive(drive, load_drive_log(path))


def test_nanosecond_times_survive_float_seconds() -> None:
    """t = ns / 1e9 must give back the same ns, which is what makes rewrites exact."""
    rng = np.random.default_rng(0)
    offsets = np.sort(rng.integers(0, 10 * 86_400 * 10**9, 20_000))  # ten days of drive
    t = offsets / 1e9
    assert np.array_equal(np.rint(t * 1e9).astype(np.int64), offsets)


def test_foreign_channels_are_ignored_and_summary_channels_not_needed(tmp_path: Path) -> None:
    path = tmp_path / "bigger.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream, repeat_channels=False, repeat_schemas=False)
        writer.start()
        other = writer.register_channel("/camera", "cdr", 0)
        vehicle = writer.register_channel(VEHICLE_TOPIC, "json", 0)
        reference = writer.register_channel(REFERENCE_TOPIC, "json", 0)
        writer.add_message(reference, START_NS, json.dumps(ref_payload(straight())).encode(), 0)
        for k in range(5):
            writer.add_message(other, START_NS + k, b"\x00\xff", 0)
            writer.add_message(vehicle, START_NS + k * 10**8, json.dumps(sample(k)).encode(), 0)
        writer.add_metadata("lattune", {"vehicle": "car"})
        writer.add_metadata("other", {"vehicle": "ignored"})
        writer.finish()
    drive = load_drive_log(path)
    assert drive.n_samples == 5
    assert drive.metadata == {"vehicle": "car"}


# --------------------------------------------------------------------------- references


def test_latest_reference_at_or_before_each_sample(tmp_path: Path) -> None:
    first, second, third = straight(0, 100), straight(0, 120), straight(0, 140)
    reference = [
        (START_NS + 150_000_000, ref_payload(first)),  # after sample 0: sample 0 uses it too
        (START_NS + 300_000_000, ref_payload(second)),  # exactly at sample 3
        (START_NS + 310_000_000, ref_payload(first)),  # superseded before any sample: unused
        (START_NS + 320_000_000, ref_payload(third)),
        (START_NS + 700_000_000, ref_payload(third)),  # republished unchanged
    ]
    path = write_raw(tmp_path / "refs.mcap", vehicle_messages(10), reference)
    drive = load_drive_log(path)
    assert drive.reference_index.tolist() == [0, 0, 0, 1, 2, 2, 2, 2, 2, 2]
    assert [ref.s[-1] for ref in drive.references] == [100.0, 120.0, 140.0]
    assert drive.reference_at(3) is drive.references[1]

    rewritten = tmp_path / "rewritten.mcap"
    write_drive_log(rewritten, drive)
    assert_same_drive(drive, load_drive_log(rewritten))


def test_writer_publishes_each_reference_at_its_first_sample(tmp_path: Path) -> None:
    base = make_drive(n=6)
    drive = DriveLog(
        t=base.t,
        s=base.s,
        v=base.v,
        d=base.d,
        theta=base.theta,
        kappa=base.kappa,
        references=(straight(0, 100), straight(0, 110)),
        reference_index=np.array([0, 0, 1, 1, 1, 1]),
        start_time_ns=START_NS,
    )
    path = tmp_path / "two.mcap"
    write_drive_log(path, drive)
    with open(path, "rb") as stream:
        records = list(StreamReader(stream).records)
    topics = {r.id: r.topic for r in records if isinstance(r, Channel)}
    published = [
        r.log_time
        for r in records
        if isinstance(r, Message) and (topics[r.channel_id] == REFERENCE_TOPIC)
    ]
    assert published == [START_NS, START_NS + 200_000_000]
    assert_same_drive(drive, load_drive_log(path))


# --------------------------------------------------------------------------- refusals

NAN_SAMPLE = b'{"s": 4.0, "v": NaN, "d": 0.1, "theta": 0.0, "kappa": 0.0}'
HUGE_SAMPLE = b'{"s": 4.0, "v": 10.0, "d": 1e999, "theta": 0.0, "kappa": 0.0}'


@pytest.mark.parametrize(
    ("k", "payload", "expected"),
    [
        (3, {"s": 4.0, "v": 10.0, "theta": 0.0, "kappa": 0.0}, "field 'd' is missing"),
        (2, sample(2, v="fast"), "field 'v' is not a number"),
        (4, sample(4, theta=True), "field 'theta' is not a number"),
        (5, sample(5, kappa=None), "field 'kappa' is null"),
        (3, NAN_SAMPLE, "field 'v' is not finite"),
        (3, HUGE_SAMPLE, "field 'd' is not finite"),
        (6, sample(6, v=-0.5), "speed v is negative"),
        (1, sample(1, s=-0.25), "outside reference 0"),
        (7, sample(7, s=100.5), "outside reference 0"),
        (2, b'{"s": 3.0, "v": ', "not valid JSON"),
        (2, [1.0, 10.0, 0.0, 0.0, 0.0], "expected a JSON object"),
        (8, b"\xff\xfe{}", "not UTF-8"),
    ],
)
def test_bad_vehicle_sample_is_named(tmp_path: Path, k: int, payload: Payload, expected: str):
    path = write_raw(
        tmp_path / "bad_sample.mcap",
        vehicle_messages(10, **{f"k{k}": payload}),
        [(START_NS, ref_payload(straight()))],
    )
    message = refuse(path)
    assert "bad_sample.mcap" in message
    assert f"channel {VEHICLE_TOPIC}, sample {k} " in message
    assert f"log_time {START_NS + k * 100_000_000} ns" in message
    assert expected in message


def test_s_is_checked_against_the_reference_that_applies(tmp_path: Path) -> None:
    reference = [
        (START_NS, ref_payload(straight(0, 100))),
        (START_NS + 5 * 10**8, ref_payload(straight(0, 7.5))),
    ]
    path = write_raw(tmp_path / "short.mcap", vehicle_messages(10), reference)
    message = refuse(path)
    assert f"channel {VEHICLE_TOPIC}, sample 7 " in message
    assert "s=8.0 m lies outside reference 1, which covers s=0.0..7.5 m" in message


@pytest.mark.parametrize(
    ("k", "step_ns", "expected"), [(4, 0, "the same time as sample 3"), (6, -1, "an earlier time")]
)
def test_unsorted_sample_times(tmp_path: Path, k: int, step_ns: int, expected: str) -> None:
    vehicle = vehicle_messages(10)
    vehicle[k] = (vehicle[k - 1][0] + step_ns, vehicle[k][1])
    path = write_raw(tmp_path / "unsorted.mcap", vehicle, [(START_NS, ref_payload(straight()))])
    message = refuse(path)
    assert f"channel {VEHICLE_TOPIC}, sample {k} " in message
    assert expected in message


def test_fewer_than_two_samples(tmp_path: Path) -> None:
    path = write_raw(
        tmp_path / "one.mcap", vehicle_messages(1), [(START_NS, ref_payload(straight()))]
    )
    message = refuse(path)
    assert f"channel {VEHICLE_TOPIC}: 1 sample(s); a drive log needs at least 2" in message


GOOD_REF = ref_payload(straight())


@pytest.mark.parametrize(
    ("payload", "expected"),
    [
        (
            {**GOOD_REF, "s": [0.0, 5.0, 5.0, *GOOD_REF["s"][3:]]},
            "s does not strictly increase at index 2",
        ),
        (
            {**GOOD_REF, "s": [0.0, 5.0, 4.0, *GOOD_REF["s"][3:]]},
            "s does not strictly increase at index 2",
        ),
        ({**GOOD_REF, "kappa": GOOD_REF["kappa"][:-1]}, "arrays differ in length"),
        ({"s": [0.0], "theta": [0.0], "kappa": [0.0]}, "has 1 point(s)"),
        ({"s": [0.0, 1.0], "theta": [0.0, None], "kappa": [0.0, 0.0]}, "theta[1] is null"),
        ({"s": [0.0, 1.0], "theta": [0.0, 0.0], "kappa": [0.0, False]}, "kappa[1] is not a number"),
        ({"s": [0.0, 1.0], "theta": 0.0, "kappa": [0.0, 0.0]}, "expected an array"),
        ({"s": [0.0, 1.0], "theta": [0.0, 0.0]}, "field 'kappa' is missing"),
        (b'{"s": [0, 1], "theta": [0, Infinity], "kappa": [0, 0]}', "theta[1] is not finite"),
        (b"[", "not valid JSON"),
    ],
)
def test_bad_reference_message_is_named(tmp_path: Path, payload: Payload, expected: str) -> None:
    reference = [(START_NS, GOOD_REF), (START_NS + 200_000_000, payload)]
    path = write_raw(tmp_path / "bad_ref.mcap", vehicle_messages(10), reference)
    message = refuse(path)
    assert f"channel {REFERENCE_TOPIC}, message 1 (log_time {START_NS + 200_000_000} ns)" in message
    assert expected in message


def test_reference_messages_out_of_order(tmp_path: Path) -> None:
    reference = [(START_NS + 10**8, GOOD_REF), (START_NS, GOOD_REF)]
    message = refuse(write_raw(tmp_path / "refs.mcap", vehicle_messages(5), reference))
    assert f"channel {REFERENCE_TOPIC}, message 1 (log_time {START_NS} ns)" in message
    assert "earlier than message 0" in message


def test_missing_reference_channel_or_messages(tmp_path: Path) -> None:
    message = refuse(write_raw(tmp_path / "noref.mcap", vehicle_messages(5), None))
    assert f"channel {REFERENCE_TOPIC} is missing" in message
    message = refuse(write_raw(tmp_path / "empty_ref.mcap", vehicle_messages(5), []))
    assert f"channel {REFERENCE_TOPIC} has no messages" in message


def test_missing_vehicle_channel_names_the_channels_present(tmp_path: Path) -> None:
    message = refuse(write_raw(tmp_path / "novehicle.mcap", None, [(START_NS, GOOD_REF)]))
    assert f"not a lattune drive log: no channel {VEHICLE_TOPIC}" in message
    assert REFERENCE_TOPIC in message


def test_wrong_message_encoding(tmp_path: Path) -> None:
    path = write_raw(
        tmp_path / "cdr.mcap", vehicle_messages(5), [(START_NS, GOOD_REF)], vehicle_encoding="cdr"
    )
    message = refuse(path)
    assert f"channel {VEHICLE_TOPIC}: message encoding is 'cdr', expected 'json'" in message


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (
            b"s,v,d\n1,2,3\n",
            "not a valid MCAP file: it does not start (or end) with the MCAP magic",
        ),
        (b"", "not a valid MCAP file: it ends early"),
    ],
)
def test_not_mcap(tmp_path: Path, content: bytes, expected: str) -> None:
    path = tmp_path / "drive.csv"
    path.write_bytes(content)
    assert expected in refuse(path)


def test_truncated_and_corrupt_files(tmp_path: Path) -> None:
    good = tmp_path / "good.mcap"
    write_drive_log(good, make_drive(), compression="none")
    data = good.read_bytes()

    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(data[: len(data) // 2])
    recovered = load_drive_log(truncated)  # the complete samples before the end (bad_logs.md)
    assert 10 < recovered.n_samples < 40
    assert recovered.notes[0].startswith(f"{truncated}: truncated at byte {len(data) // 2} ")
    early = tmp_path / "early.mcap"
    early.write_bytes(data[: data.index(b'"theta"') + 300])  # inside the first samples
    assert "truncated" in refuse(early)

    corrupt = tmp_path / "corrupt.mcap"
    at = data.index(b'"theta"')  # inside the uncompressed chunk: its CRC no longer matches
    corrupt.write_bytes(data[:at] + b"'" + data[at + 1 :])
    assert "crc validation failed" in refuse(corrupt)


def test_rosbag2_mcap_is_not_a_drive_log(shared_data: Path) -> None:
    paths = sorted(ROSBAG_DIR.glob("*.mcap"))
    assert paths
    for path in paths:
        message = refuse(path)
        assert f"not a lattune drive log: no channel {VEHICLE_TOPIC} (it has " in message


def test_missing_file(tmp_path: Path) -> None:
    assert "cannot read" in refuse(tmp_path / "absent.mcap")


# --------------------------------------------------------------------------- in memory


def test_drive_from_arrays_uses_the_loader_rules() -> None:
    n = 5
    t = np.arange(n) * 0.1
    ok = {
        "s": 1.0 + t,
        "v": np.ones(n),
        "d": np.zeros(n),
        "theta": np.zeros(n),
        "kappa": np.zeros(n),
    }
    with pytest.raises(
        DriveLogError,
        match=r"^<memory>: channel /lattune/vehicle, sample 2 .*"
        r"speed v is negative",
    ):
        drive_from_arrays(
            t, **{**ok, "v": np.array([1.0, 1.0, -1.0, 1.0, 1.0])}, reference=straight()
        )
    with pytest.raises(DriveLogError, match=r"^<memory>: .*sample 3 .*same time as sample 2"):
        drive_from_arrays(np.array([0.0, 0.1, 0.2, 0.2, 0.3]), **ok, reference=straight())
    with pytest.raises(DriveLogError, match=r"^<memory>: channel /lattune/vehicle: 'v' must be"):
        drive_from_arrays(t, **{**ok, "v": np.ones(n, dtype=bool)}, reference=straight())
    with pytest.raises(DriveLogError, match=r"^<memory>: channel /lattune/reference, reference 0"):
        drive_from_arrays(t, **ok, reference=ReferencePath(np.zeros(2), np.zeros(2), np.zeros(2)))
    with pytest.raises(DriveLogError, match=r"^<memory>: metadata 'lattune': entry 'seed'"):
        drive_from_arrays(t, **ok, reference=straight(), metadata={"seed": 3})  # type: ignore[dict-item]


def test_drive_from_arrays_quantizes_time_to_nanoseconds() -> None:
    drive = drive_from_arrays(
        [2.0, 2.1, 2.3], [1.0, 2.0, 3.0], [1.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3, straight()
    )
    assert drive.start_time_ns == 2_000_000_000
    assert drive.t.tolist() == [0.0, 0.1, 0.3]
    assert drive.source == "<memory>"


def test_writer_refuses_an_invalid_drive_and_leaves_no_file(tmp_path: Path) -> None:
    base = make_drive(n=4)
    bad = DriveLog(
        t=base.t,
        s=base.s,
        v=np.array([1.0, np.nan, 1.0, 1.0]),
        d=base.d,
        theta=base.theta,
        kappa=base.kappa,
        references=base.references,
        reference_index=base.reference_index,
    )
    target = tmp_path / "out.mcap"
    with pytest.raises(DriveLogError, match=r"out\.mcap: not written: <memory>: .*sample 1 "):
        write_drive_log(target, bad)
    assert list(tmp_path.iterdir()) == []


def test_write_replaces_atomically(tmp_path: Path) -> None:
    target = tmp_path / "drive.mcap"
    target.write_bytes(b"old")
    write_drive_log(target, make_drive(n=3))
    assert load_drive_log(target).n_samples == 3
    assert [p.name for p in tmp_path.iterdir()] == ["drive.mcap"]


def test_many_small_chunks(tmp_path: Path) -> None:
    """Channels are declared in the first chunk only; later chunks must still resolve."""
    drive = make_drive(n=120, driver="b")
    path = tmp_path / "chunks.mcap"
    write_drive_log(path, drive, compression="lz4", chunk_size=512)
    with open(path, "rb") as stream:
        chunks = sum(
            1 for r in StreamReader(stream, emit_chunks=True).records if isinstance(r, Chunk)
        )
    assert chunks > 10
    assert_same_drive(drive, load_drive_log(path))


def test_a_steering_report_survives_a_write_and_a_load(tmp_path: Path) -> None:
    """--convert writes the drive's steering angle, so its steering cost channel stays (the
    Autoware sample's J did change when it was dropped); without one the bytes are as before."""
    plain = load_drive_log(Path(__file__).parents[1] / "sample_logs" / "test_track.mcap")
    steer = 0.05 * np.sin(plain.t)
    steered = DriveLog(**{**plain.__dict__, "steer": steer})
    write_drive_log(tmp_path / "steered.mcap", steered)
    back = load_drive_log(tmp_path / "steered.mcap")
    np.testing.assert_array_equal(back.steer, steer)
    write_drive_log(tmp_path / "plain.mcap", plain)
    assert load_drive_log(tmp_path / "plain.mcap").steer is None
    original = Path(__file__).parents[1] / "sample_logs" / "test_track.mcap"
    assert (tmp_path / "plain.mcap").read_bytes() == original.read_bytes()


def test_a_steering_angle_in_some_samples_only_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "half.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        vehicle = writer.register_channel(
            VEHICLE_TOPIC, "json", writer.register_schema(VEHICLE_SCHEMA_NAME, "jsonschema", b"{}")
        )
        reference = writer.register_channel(
            REFERENCE_TOPIC, "json",
            writer.register_schema(REFERENCE_SCHEMA_NAME, "jsonschema", b"{}"),
        )  # fmt: skip
        path_msg = {"s": [0.0, 100.0], "theta": [0.0, 0.0], "kappa": [0.0, 0.0]}
        writer.add_message(reference, 0, json.dumps(path_msg).encode(), 0)
        for k in range(5):
            sample = {"s": float(k), "v": 1.0, "d": 0.0, "theta": 0.0, "kappa": 0.0}
            if k < 3:
                sample["steer"] = 0.01
            t = k * 100_000_000
            writer.add_message(vehicle, t, json.dumps(sample).encode(), t)
        writer.finish()
    with pytest.raises(DriveLogError, match="sample 3 has no field 'steer' where others have one"):
        load_drive_log(path)

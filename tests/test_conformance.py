"""Third-party MCAP files are read correctly and refused clearly; every writer variant loads.

The loader reads MCAP with its own record reader (see docs/bad_logs.md), so it is
held to the MCAP conformance suite: on each of the suite's files it must see
exactly the channels and messages the suite's JSON lists, and refuse the file as
"not a lattune drive log" (none of them holds drive data). The real rosbag2 files
get the same message. A drive log written with every option of the mcap writer
loads to the same drive.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from lattune_core.drive import DriveLog
from lattune_core.errors import DriveLogError
from lattune_core.io import load_drive_log, load_drive_segments
from lattune_core.io.mcap_container import scan_file
from lattune_core.io.validate import REFERENCE_TOPIC, VEHICLE_FIELDS, VEHICLE_TOPIC

NOT_A_DRIVE_LOG = f"not a lattune drive log: no channel {VEHICLE_TOPIC} (it has "


def conformance_files(shared: Path) -> list[Path]:
    files = sorted((shared / "mcap-conformance").glob("*/*.mcap"))
    assert len(files) == 416
    return files


def rosbag_files(shared: Path) -> list[Path]:
    files = sorted((shared / "rosbag2-mcap").glob("*.mcap"))
    assert files
    return files


def _fields(record: dict[str, Any]) -> dict[str, Any]:
    return dict(record["fields"])


def expected_data_section(path: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, bytes]]]:
    """Channels (id → topic, encoding) and messages (log_time, data) before DataEnd, as listed."""
    records = json.loads(path.with_suffix(".json").read_text())["records"]
    types = [r["type"] for r in records]
    data = records[: types.index("DataEnd")] if "DataEnd" in types else records
    channels = {
        int(f["id"]): (f["topic"], f["message_encoding"])
        for f in (_fields(r) for r in data if r["type"] == "Channel")
    }
    messages = [
        (int(f["log_time"]), bytes(int(b) for b in f["data"]))
        for f in (_fields(r) for r in data if r["type"] == "Message")
    ]
    return channels, messages


class _EveryTopic(Mapping[str, Callable[[int, bytes], None]]):
    """A topic → sink mapping that routes every topic to one sink."""

    def __init__(self, sink: Callable[[int, bytes], None]) -> None:
        self._sink = sink

    def __getitem__(self, topic: str) -> Callable[[int, bytes], None]:
        return self._sink

    def __iter__(self) -> Iterator[str]:
        return iter(())

    def __len__(self) -> int:
        return 0


def test_reader_sees_what_the_conformance_suite_lists(shared_data: Path) -> None:
    for path in conformance_files(shared_data):
        channels, messages = expected_data_section(path)
        seen: list[tuple[int, bytes]] = []
        scan = scan_file(path, _EveryTopic(lambda t, data, seen=seen: seen.append((t, data))))
        read = {i: (c.topic, c.message_encoding) for i, c in scan.channels.items()}
        assert read == channels, path.name
        assert seen == messages, path.name
        assert not scan.damage and scan.truncation is None and not scan.unterminated, path.name


def _refusal(path: Path, **options: Any) -> str:
    for load in (load_drive_log, load_drive_segments):
        with pytest.raises(DriveLogError) as info:
            load(path, **options)
        message = str(info.value)
        assert message.startswith(f"{path}: ") and "\n" not in message, message
    return message[len(f"{path}: ") :]


@pytest.mark.parametrize("use_intact", [False, True])
def test_conformance_files_are_not_drive_logs(shared_data: Path, use_intact: bool) -> None:
    for path in conformance_files(shared_data):
        channels, _ = expected_data_section(path)
        topics = list(dict.fromkeys(topic for topic, _ in channels.values()))
        has = ", ".join(topics) if topics else "no channels"
        assert _refusal(path, use_intact=use_intact) == f"{NOT_A_DRIVE_LOG}{has})", path.name


@pytest.mark.parametrize("use_intact", [False, True])
def test_rosbag2_files_are_not_drive_logs(shared_data: Path, use_intact: bool) -> None:
    for path in rosbag_files(shared_data):
        message = _refusal(path, use_intact=use_intact)
        assert message.startswith(NOT_A_DRIVE_LOG), message
        assert message.endswith(")"), message  # the list of what it has, nothing unreadable


def test_talker_names_its_topics(shared_data: Path) -> None:
    message = _refusal(shared_data / "rosbag2-mcap" / "talker.mcap")
    assert message == f"{NOT_A_DRIVE_LOG}/rosout, /parameter_events, /topic)"


# --------------------------------------------------------------------------- writer variants


def _drive_payloads() -> tuple[list[tuple[int, bytes]], bytes]:
    start, n = 1_700_000_000_000_000_000, 300
    samples = [
        (
            start + k * 80_000_000,
            json.dumps(
                {"s": 5.0 + 0.96 * k, "v": 12.0, "d": 0.001 * k, "theta": 0.0, "kappa": 0.001}
            ).encode(),
        )
        for k in range(n)
    ]
    s = [10.0 * i for i in range(31)]
    reference = json.dumps({"s": s, "theta": [0.0] * 31, "kappa": [0.001] * 31}).encode()
    return samples, reference


VARIANTS = [
    {
        "compression": compression,
        "use_chunking": chunking,
        "chunk_size": chunk_size,
        "repeat_channels": repeat,
        "repeat_schemas": repeat,
        "use_statistics": summary,
        "use_summary_offsets": summary,
        "enable_crcs": crcs,
        "enable_data_crcs": crcs,
    }
    for compression, chunking, chunk_size, repeat, summary, crcs in itertools.product(
        [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE],
        [True, False],
        [600, 1 << 20],
        [True, False],
        [True, False],
        [True, False],
    )
    if chunking or (compression == CompressionType.NONE and chunk_size == 600)
]


def _write(path: Path, options: dict[str, Any]) -> Path:
    samples, reference = _drive_payloads()
    with open(path, "wb") as stream:
        writer = Writer(stream, **options)
        writer.start(profile="", library="variant")
        vehicle = writer.register_channel(VEHICLE_TOPIC, "json", 0)
        ref = writer.register_channel(REFERENCE_TOPIC, "json", 0)
        writer.add_metadata("lattune", {"variant": "yes"})
        writer.add_message(ref, samples[0][0], reference, samples[0][0])
        for log_time, data in samples:
            writer.add_message(vehicle, log_time, data, log_time)
        writer.finish()
    return path


@pytest.fixture(scope="module")
def reference_drive(tmp_path_factory: pytest.TempPathFactory) -> DriveLog:
    path = tmp_path_factory.mktemp("variants") / "plain.mcap"
    return load_drive_log(_write(path, {"compression": CompressionType.NONE}))


@pytest.mark.parametrize("options", VARIANTS, ids=lambda o: "-".join(str(v) for v in o.values()))
def test_every_writer_variant_loads_the_same_drive(
    tmp_path: Path, options: dict[str, Any], reference_drive: DriveLog
) -> None:
    drive = load_drive_log(_write(tmp_path / "variant.mcap", options))
    assert drive.notes == ()
    assert drive.metadata == {"variant": "yes"}
    assert drive.start_time_ns == reference_drive.start_time_ns
    for name in ("t", *VEHICLE_FIELDS, "reference_index"):
        assert np.array_equal(getattr(drive, name), getattr(reference_drive, name)), name
    assert np.array_equal(drive.references[0].s, reference_drive.references[0].s)

"""The history file: two app instances at once, an unreadable file, a newer schema."""

from __future__ import annotations

import fcntl
import json
import subprocess
import sys
import time
from pathlib import Path

from lattune_core.config import TuningConfig
from lattune_tui.history import SCHEMA, History, RunRecord

SHA = "ab" * 32


def record(number: int) -> RunRecord:
    """A run as the app keeps it (its numbers made up: the file's handling is under test)."""
    return RunRecord(
        number=number, started="2026-12-21T10:00:00+00:00", log="drive.mcap", sha256=SHA,
        tuner="lm", config=TuningConfig().to_dict(), max_iter=None,
        initial_weights=(3.443, 0.535, 0.535, 0.03, 2.26e-6),
        weights=(3.0, 0.5, 0.5, 0.03, 2.26e-6), cost_initial=2.0, cost_final=1.0,
        deviations_initial={"d": 2.0}, deviations_final={"d": 1.0}, iterations=3,
        evaluations=9, wall_s=0.5, interrupted=False, message="done",
    )  # fmt: skip


ADD_ONE = """
import sys
sys.path.insert(0, {tests!r})
from test_history import record
from lattune_tui.history import History
from pathlib import Path
print("ready", flush=True)
print(History(Path({state!r})).add(record(2)))
"""


def test_a_second_instance_waits_for_the_first_ones_addition(tmp_path) -> None:
    history = History(tmp_path)
    assert history.add(record(1)) is None
    lock = history.directory / f"{SHA}.lock"
    with open(lock, "a+b") as held:  # as the first instance holds it mid-addition
        fcntl.flock(held, fcntl.LOCK_EX)
        other = subprocess.Popen(
            [sys.executable, "-c", ADD_ONE.format(tests=str(Path(__file__).parent),
                                                  state=str(tmp_path))],
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert other.stdout is not None and other.stdout.readline() == "ready\n"
        time.sleep(1.0)  # ample for one addition, which must wait here
        assert other.poll() is None and len(history.load(SHA)) == 1  # it waits for the lock
        fcntl.flock(held, fcntl.LOCK_UN)
    assert other.wait(timeout=120) == 0
    assert [r.number for r in history.load(SHA)] == [1, 2]


def test_an_unreadable_file_is_kept_aside_and_said(tmp_path) -> None:
    history = History(tmp_path)
    history.directory.mkdir(parents=True)
    damaged = history.directory / f"{SHA}.json"
    damaged.write_text('{"runs": [{"number": 1, ')  # cut off mid-write by another tool
    note = history.add(record(7))
    assert note is not None and "kept aside" in note
    (aside,) = history.directory.glob(f"{SHA}.json.unreadable-*")
    assert aside.read_text() == '{"runs": [{"number": 1, '
    assert [r.number for r in history.load(SHA)] == [7]
    assert json.loads(damaged.read_text())["schema"] == SCHEMA


def test_a_file_of_a_newer_schema_is_left_alone(tmp_path) -> None:
    history = History(tmp_path)
    history.directory.mkdir(parents=True)
    newer = history.directory / f"{SHA}.json"
    text = json.dumps({"schema": SCHEMA + 1, "runs": [{"whatever": "comes next"}]})
    newer.write_text(text)
    note = history.add(record(1))
    assert note is not None and "newer lattune" in note
    assert newer.read_text() == text

"""The bags shipped in sample_logs/ open and run, and are what their scripts make."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from lattune_core import TuningProblem
from lattune_core.io import load

from conftest import ROOT, SAMPLES

AUTOWARE = SAMPLES / "autoware_mpc"
NAV2 = SAMPLES / "nav2_twin"


def test_the_autoware_bag_opens_and_runs_autowares_mpc() -> None:
    (drive,) = load(AUTOWARE)
    assert drive.steer is not None  # the steering report: δ is a cost channel
    assert drive.duration_s == pytest.approx(15.0, abs=0.2)
    problem = TuningProblem((drive,), component="autoware_mpc")
    (run,) = problem.evaluate(problem.bounds.p0)
    assert np.isfinite(run.cost) and run.cost > 0 and len(run.states) == drive.n_samples


def test_the_nav2_bag_opens_and_runs_the_paper_planner() -> None:
    (drive,) = load(NAV2)
    assert drive.metadata["import_pose_topic"].startswith("/odom")
    assert drive.duration_s == pytest.approx(30.0, abs=0.2)
    problem = TuningProblem((drive,))
    (run,) = problem.evaluate(problem.bounds.p0)
    assert np.isfinite(run.cost) and run.cost > 0 and len(run.states) == drive.n_samples


def test_the_bags_are_small() -> None:
    for bag in (AUTOWARE, NAV2):
        size = sum(f.stat().st_size for f in bag.iterdir())
        assert size < 600_000, f"{bag}: {size} bytes"


def _values(x: object, out: list) -> list:
    """A decoded message's fields in order, nested messages and arrays flattened."""
    if dataclasses.is_dataclass(x):
        for field in dataclasses.fields(x):
            _values(getattr(x, field.name), out)
    elif isinstance(x, np.ndarray) and x.dtype.kind != "O":
        out.extend(x.ravel().tolist())
    elif isinstance(x, list | tuple | np.ndarray):
        for item in x:
            _values(item, out)
    else:
        out.append(x)
    return out


def _messages(path: Path) -> list[tuple[str, int, list]]:
    """(topic, log time, field values) of every message, decoded from the bag's schemas."""
    store, known = get_typestore(Stores.EMPTY), set()
    with path.open("rb") as f:
        decoded = []
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if schema.name not in known:
                store.register(get_types_from_msg(schema.data.decode(), schema.name))
                known.add(schema.name)
            fields = _values(store.deserialize_cdr(message.data, schema.name), [])
            decoded.append((channel.topic, message.log_time, fields))
    return decoded


@pytest.mark.slow
@pytest.mark.parametrize(
    ("script", "bag"),
    [("make_autoware_sample.py", AUTOWARE), ("make_ros2_bags.py", NAV2)],
)
def test_the_bags_are_what_their_scripts_make(
    tmp_path: Path, script: str, bag: Path, shared_data: Path
) -> None:
    """Each script's --sample writes into sample_logs/: run on a copy of the repository's
    sample_logs and scripts, so the committed files are compared, not overwritten.

    The same messages, topics and times, every integer and string equal and every float
    to 1e-12: not the same bytes, since NumPy's sin, cos and arctan2 take other SIMD
    paths on other CPUs (AVX-512 or AVX2) and differ there in the last bit (2e-15 on the
    Nav2 bag's poses), which then compresses to chunks of other sizes.
    """
    copy = tmp_path / "repo"
    (copy / "scripts").mkdir(parents=True)
    (copy / "scripts" / script).write_bytes((ROOT / "scripts" / script).read_bytes())
    args = [sys.executable, str(copy / "scripts" / script), "--sample"]
    if script == "make_ros2_bags.py":
        args += ["--tracks", str(shared_data / "racetracks" / "tracks")]
    subprocess.run(args, check=True, capture_output=True, cwd=tmp_path)
    made = copy / "sample_logs" / bag.name
    stale = f"sample_logs/{bag.name} is stale: run scripts/{script} --sample"
    assert (made / "metadata.yaml").read_bytes() == (bag / "metadata.yaml").read_bytes(), stale
    ours, shipped = _messages(made / f"{bag.name}.mcap"), _messages(bag / f"{bag.name}.mcap")
    assert [m[:2] for m in ours] == [m[:2] for m in shipped], stale
    for (topic, time, values), (_, _, expected) in zip(ours, shipped, strict=True):
        assert len(values) == len(expected), f"{stale} ({topic} at {time})"
        for value, want in zip(values, expected, strict=True):
            if isinstance(value, float):
                assert value == pytest.approx(want, rel=1e-12, abs=1e-12), f"{stale} ({topic})"
            else:
                assert value == want, f"{stale} ({topic} at {time})"

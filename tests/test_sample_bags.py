"""The bags shipped in sample_logs/ open and run, and are what their scripts make."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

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


@pytest.mark.slow
@pytest.mark.parametrize(
    ("script", "bag"),
    [("make_autoware_sample.py", AUTOWARE), ("make_ros2_bags.py", NAV2)],
)
def test_the_bags_are_what_their_scripts_make(
    tmp_path: Path, script: str, bag: Path, shared_data: Path
) -> None:
    """Each script's --sample writes into sample_logs/: run on a copy of the repository's
    sample_logs and scripts, so the committed files are compared, not overwritten."""
    copy = tmp_path / "repo"
    (copy / "scripts").mkdir(parents=True)
    (copy / "scripts" / script).write_bytes((ROOT / "scripts" / script).read_bytes())
    args = [sys.executable, str(copy / "scripts" / script), "--sample"]
    if script == "make_ros2_bags.py":
        args += ["--tracks", str(shared_data / "racetracks" / "tracks")]
    subprocess.run(args, check=True, capture_output=True, cwd=tmp_path)
    made = copy / "sample_logs" / bag.name
    for name in ("metadata.yaml", f"{bag.name}.mcap"):
        assert (made / name).read_bytes() == (bag / name).read_bytes(), (
            f"sample_logs/{bag.name}/{name} is stale: run scripts/{script} --sample"
        )

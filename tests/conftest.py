"""Shared fixtures: the sample logs, the third-party corpora, the fastest available backend."""

from __future__ import annotations

from pathlib import Path

import pytest

from lattune_core.io import load_drive_log

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
SHARED = ROOT.parent / "shared" / "data"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The app's journeys first, each file's tests still in their order.

    They are the suite's long tests (5 to 50 s each, against well under a second for most
    others): pytest-xdist hands tests out in this order, so started first they are
    shared between the workers and the short tests fill the end, where a long test
    started last would leave the other worker idle.
    """
    items.sort(key=lambda item: not item.path.name.startswith("test_app_"))


def fastest_backend() -> str:
    from lattune_core.closed_loop import BACKENDS

    return "fast" if "fast" in BACKENDS else "casadi"


@pytest.fixture(scope="session")
def test_track_path() -> Path:
    return SAMPLES / "test_track.mcap"


@pytest.fixture(scope="session")
def planted_path() -> Path:
    return SAMPLES / "planted.mcap"


@pytest.fixture(scope="session")
def test_track(test_track_path: Path):
    return load_drive_log(test_track_path)


@pytest.fixture(scope="session")
def planted(planted_path: Path):
    return load_drive_log(planted_path)


@pytest.fixture(scope="session")
def test_track_lm(test_track):
    """lm from p₀ on the test track, explained: read by several files, tuned once."""
    from lattune_core import TuningProblem, tune

    return tune(TuningProblem(test_track, backend=fastest_backend()), "lm")


@pytest.fixture(scope="session")
def planted_lm(planted):
    """lm from p₀ on the planted log, explained: read by several files, tuned once."""
    from lattune_core import TuningProblem, tune

    return tune(TuningProblem(planted, backend=fastest_backend()), "lm")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"third-party corpora not found at {SHARED} (../shared is absent)")
    return SHARED


@pytest.fixture(scope="session")
def bad_logs() -> Path:
    return ROOT / "tests" / "bad_logs"

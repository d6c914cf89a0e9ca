"""Shared fixtures: the sample logs, the third-party corpora, the fastest available backend."""

from __future__ import annotations

import fcntl
import os
import pickle
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import pytest

import lattune_tui  # noqa: F401  (first: one BLAS thread per process, as the app runs)
from lattune_core.io import load_drive_log

if TYPE_CHECKING:
    from lattune_bench.samples_autoware import AutowareDrive

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_logs"
SHARED = ROOT.parent / "shared" / "data"
# files whose tests share a costly module fixture, run together on one xdist worker
TOGETHER = ("test_dask.py", "test_packaging.py", "test_stanley_plugin.py")


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto``: a worker more than the cores. The app's journeys spend a fifth of their
    time waiting for Pilot's idle polls, which a third worker on two cores fills: the
    suite took 4 min 24 s and 4 min 25 s with 3 workers against 5 min 6 s and 5 min 1 s
    with 2, run in turn on the idle 2-core machine."""
    return len(os.sched_getaffinity(0)) + 1


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config: pytest.Config, log: object) -> object | None:
    """Under pytest-xdist (``-n``), the Dask tests go to one worker, as do the packaging
    tests and the Stanley plugin's; the others one by one.

    Each file's tests share their module's fixtures, which cost the same on every worker
    that runs one of its tests: the Dask tests' clusters (one is four processes, each
    loading the engine; spread over both workers, 18 s of CPU more), and the root wheel,
    which two workers also built at once in the same ``build/`` folder, and one of them
    failed; the Stanley plugin's pip install and first tuning (14 s).
    """
    if config.getvalue("dist") != "load":  # a --dist the user chose is kept
        return None
    from xdist.scheduler import LoadScopeScheduling

    class CostlyModulesTogether(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            file = nodeid.split("::", 1)[0]
            return file if file.endswith(TOGETHER) else nodeid

    return CostlyModulesTogether(config, log)


def pytest_sessionstart(session: pytest.Session) -> None:
    """Under pytest-xdist, compile every installed component's kernels once, before the
    workers start, one process per component, so that the workers load them from numba's
    cache.

    From a clean clone (CI) the kernels are not compiled yet: 64 s of CPU for the paper
    planner's, 49 s for Autoware's, 37 s for Apollo's. Each worker that reached a kernel
    first compiled it on its own, three workers at once, the same kernels up to three
    times over. With the cache filled, each process here only loads it (about 2 s).
    """
    config = session.config
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", None):
        return
    from lattune_core.components import names

    warm = "import sys; from lattune_core.components import get_component; "
    warm += "get_component(sys.argv[1]).warm()"
    procs = [subprocess.Popen([sys.executable, "-c", warm, name]) for name in names()]
    for proc in procs:
        proc.wait()  # a component that fails to warm up fails its own tests, with the reason


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The Dask and packaging tests, then the app's journeys, first; each file's tests
    still in order.

    They are the suite's long tests (the Dask tests a minute on one worker, the packaging
    tests 13 s, the app's journeys 3 to 15 s each, against well under a second for most
    others): pytest-xdist hands tests out in this order, so started first they are shared
    between the workers and the short tests fill the end, where a long test started last
    would leave the other worker idle.
    """
    items.sort(
        key=lambda item: (
            item.path.name not in TOGETHER,
            not item.path.name.startswith("test_app_"),
        )
    )


T = TypeVar("T")


def made_once(tmp_path_factory: pytest.TempPathFactory, name: str, make: Callable[[Path], T]) -> T:
    """What ``make(folder)`` returns, made by the first worker of the run to ask for it.

    Under pytest-xdist each worker runs its share of a module's tests and so sets up the
    module's fixtures again: a few seconds of simulation each. The first worker to come
    makes the value in a folder beside the workers' own temporary folders, under a lock,
    and pickles it there; the others wait for the lock and read it. The value and its
    folder are the tests' to read, not to change.
    """
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # shared by the run's workers
    folder, made = root / name, root / f"{name}.pickle"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if made.exists():
            return pickle.loads(made.read_bytes())
        shutil.rmtree(folder, ignore_errors=True)  # left by a worker whose make failed
        folder.mkdir()
        value = make(folder)
        made.write_bytes(pickle.dumps(value))
        return value


@pytest.fixture(scope="session")
def autoware_sample(
    tmp_path_factory: pytest.TempPathFactory,
) -> Callable[[float], tuple[AutowareDrive, Path]]:
    """The Autoware sample drive of ``duration_s`` and its bag (the .mcap's path), each
    length simulated once for the run: five files read it, the loop takes 2 s per 15 s."""
    import numpy as np

    from lattune_bench.samples import clothoid_road
    from lattune_bench.samples_autoware import (
        AUTOWARE_ROAD,
        road_points,
        simulate_autoware,
        write_autoware_mpc_bag,
    )
    from lattune_bench.samples_ros2 import UTM_ORIGIN

    def sample(duration_s: float) -> tuple[AutowareDrive, Path]:
        def make(folder: Path) -> tuple[AutowareDrive, Path]:
            points = road_points(clothoid_road(AUTOWARE_ROAD)) + np.asarray(UTM_ORIGIN)
            drive = simulate_autoware(points, duration_s=duration_s)
            return drive, write_autoware_mpc_bag(folder / "autoware_mpc", drive)

        return made_once(tmp_path_factory, f"autoware_{duration_s:g}s", make)

    return sample


def fastest_backend() -> str:
    from lattune_core.components import DEFAULT_COMPONENT, get_component

    BACKENDS = get_component(DEFAULT_COMPONENT).backends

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
    """``../shared``'s third-party files: skipped where absent, but a failure in CI (``CI``
    set, as .ci/run and CI services do), so a green CI never means they were not run."""
    if not SHARED.is_dir():
        message = f"third-party corpora not found at {SHARED} (../shared is absent)"
        if os.environ.get("CI"):
            pytest.fail(f"{message}; CI needs them")
        pytest.skip(message)
    return SHARED


@pytest.fixture(scope="session")
def bad_logs() -> Path:
    return ROOT / "tests" / "bad_logs"

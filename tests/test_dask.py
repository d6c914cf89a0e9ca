"""Dask: the --dask setting, real clusters on 127.0.0.1, and no Dask import unless asked for.

Two clusters, both started and stopped here: a ``dask scheduler`` with two ``dask
worker`` processes (the ``--dask tcp://…`` and scheduler-file paths), and the
``local:2`` LocalCluster that the engine starts itself. Every process a test starts
is stopped by it, within a bounded time, and checked gone with psutil.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from lattune_core.compute import ClusterUnreachable, DaskTarget, parse_dask
from lattune_core.config import config_from_dict
from lattune_core.errors import ConfigError

CORE = Path(__file__).resolve().parents[1] / "core"
START_S = 60.0  # bound on a cluster's start on a loaded 2-core machine


def stop_all(procs: list[psutil.Process], timeout: float = 20.0) -> None:
    """Terminate, then kill what is left; fail if anything still runs after that."""
    for proc in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            proc.terminate()
    _, alive = psutil.wait_procs(procs, timeout=timeout)
    for proc in alive:
        with contextlib.suppress(psutil.NoSuchProcess):
            proc.kill()
    _, alive = psutil.wait_procs(alive, timeout=5)
    assert not alive, f"processes left running: {alive}"


def descendants() -> set[psutil.Process]:
    """This process's children, less multiprocessing's resource tracker: one per interpreter,
    started with the first worker process and ended with this interpreter, not a cluster's."""
    return {
        p
        for p in psutil.Process().children(recursive=True)
        if "multiprocessing.resource_tracker" not in " ".join(_cmdline(p))
    }


def _cmdline(proc: psutil.Process) -> list[str]:
    try:
        return proc.cmdline()
    except psutil.Error:
        return []


def assert_no_new_processes(before: set[psutil.Process], timeout: float = 15.0) -> None:
    new = [p for p in descendants() - before if p.is_running()]
    _, alive = psutil.wait_procs(new, timeout=timeout)
    assert not alive, f"processes left running: {alive}"


# ---------------------------------------------------------------------------- the setting


@pytest.mark.parametrize(
    ("text", "target"),
    [
        ("local:2", DaskTarget("local", "local:2", 2)),
        (" local:12 ", DaskTarget("local", "local:12", 12)),
        ("tcp://127.0.0.1:8786", DaskTarget("address", "tcp://127.0.0.1:8786")),
        ("tls://scheduler.example:8786/", DaskTarget("address", "tls://scheduler.example:8786")),
        ("tcp://[::1]:8786", DaskTarget("address", "tcp://[::1]:8786")),
        ("/shared/scheduler.json", DaskTarget("scheduler_file", "/shared/scheduler.json")),
    ],
)
def test_dask_setting_is_read(text: str, target: DaskTarget) -> None:
    assert parse_dask(text) == target


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("local:0", "N ≥ 1"),
        ("local:two", "N ≥ 1"),
        ("local", "N ≥ 1"),
        ("tcp://127.0.0.1", "SCHEME://HOST:PORT"),
        ("http://127.0.0.1:8786", "SCHEME://HOST:PORT"),
        ("tcp://127.0.0.1:99999", "out of range"),
        ("  ", "local:N"),
    ],
)
def test_malformed_dask_setting_is_one_clear_error(text: str, words: str) -> None:
    with pytest.raises(ConfigError, match="--dask") as err:
        parse_dask(text)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_config_carries_the_dask_setting() -> None:
    config = config_from_dict({"dask": "local:3"})
    assert config.dask == "local:3"
    assert config_from_dict(config.to_dict()).dask == "local:3"
    assert "dask" not in config_from_dict({}).to_dict()
    with pytest.raises(ConfigError, match="dask"):
        config_from_dict({"dask": "local:none"})


# ---------------------------------------------------------------------------- no import


def loaded_modules(code: str) -> set[str]:
    script = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=300
    )
    return {m.split(".")[0] for m in json.loads(out.stdout.strip().splitlines()[-1])}


def test_nothing_about_dask_is_imported_unless_asked_for(tmp_path: Path, test_track_path) -> None:
    out = tmp_path / "r.json"
    code = (
        "import lattune_core, lattune_core.config, lattune_core.compute, lattune_core.tuners\n"
        "from lattune_tui.cli import main\n"
        f"rc = main(['--batch', {str(test_track_path)!r}, '--out', {str(out)!r}, "
        "'--tuner', 'lm', '--max-iter', '1'])\n"
        "assert rc == 0, rc"
    )
    modules = loaded_modules(code)
    assert out.is_file() and "lattune_core" in modules
    assert not modules & {"dask", "distributed"}


# ---------------------------------------------------------------------------- clusters


def _wait_for(predicate, what: str, timeout: float = START_S) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} did not happen within {timeout:.0f} s")
        time.sleep(0.1)


@pytest.fixture(scope="module")
def dask_processes(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, free ports (port 0,
    the bound address read back from the scheduler file), workers importing this tree."""
    work = tmp_path_factory.mktemp("dask")
    scheduler_file = work / "scheduler.json"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(CORE), os.environ.get("PYTHONPATH")])),
    }
    dask = [sys.executable, "-m", "dask"]
    common = ["--scheduler-file", str(scheduler_file), "--host", "127.0.0.1", "--no-dashboard"]
    procs: list[psutil.Process] = []
    logs = []

    def start(args: list[str], name: str) -> None:
        log = open(work / f"{name}.log", "w")  # noqa: SIM115  (closed below)
        logs.append(log)
        popen = subprocess.Popen(
            args, env=env, cwd=work, stdin=subprocess.DEVNULL, stdout=log, stderr=log
        )
        procs.append(psutil.Process(popen.pid))

    try:
        start([*dask, "scheduler", "--port", "0", *common], "scheduler")
        _wait_for(scheduler_file.is_file, "the scheduler's start")
        for i in range(2):
            start(
                [*dask, "worker", *common, "--nthreads", "1", "--memory-limit", "1GiB",
                 "--no-nanny", "--name", f"w{i}", "--local-directory", str(work)],
                f"worker{i}",
            )  # fmt: skip
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        yield {"address": address, "scheduler_file": str(scheduler_file)}
    finally:
        # workers first, while their scheduler still answers their goodbye
        workers, scheduler = procs[1:], procs[:1]
        stop_all([p for proc in workers for p in [proc, *_children(proc)]])
        stop_all([p for proc in scheduler for p in [proc, *_children(proc)]])
        for log in logs:
            log.close()


def _children(proc: psutil.Process) -> list[psutil.Process]:
    try:
        return proc.children(recursive=True)
    except psutil.NoSuchProcess:
        return []


@pytest.fixture(scope="module")
def local_cluster() -> Iterator[object]:
    """``local:2``: LocalCluster(processes=True, n_workers=2, threads_per_worker=1), started
    by the engine on 127.0.0.1, warmed up; its processes checked gone afterwards."""
    from lattune_core.evaluate_dask import DaskCompute

    before = descendants()
    with DaskCompute(parse_dask("local:2")) as compute:
        yield compute
    assert_no_new_processes(before)


def test_a_local_cluster_is_started_warmed_up_and_described(local_cluster) -> None:
    info = local_cluster.describe()
    assert info["kind"] == "dask" and info["local_cluster"] is True
    assert info["address"].startswith("tcp://127.0.0.1:")
    assert info["workers"] == 2 and info["threads"] == 2
    assert info["warm_up_s"] > 0


@pytest.mark.parametrize("how", ["address", "scheduler_file"])
def test_a_running_scheduler_is_joined(dask_processes, how: str) -> None:
    from lattune_core.evaluate_dask import DaskCompute

    with DaskCompute(parse_dask(dask_processes[how])) as compute:
        compute.client.wait_for_workers(2, timeout=START_S)
        info = compute.describe()
        paths = compute.client.run(_lattune_core_path)
    assert info["address"] == dask_processes[how] and info["local_cluster"] is False
    assert info["workers"] == 2 and info["threads"] == 2 and info["warm_up_s"] > 0
    assert set(paths.values()) == {str(CORE / "lattune_core")}


def _lattune_core_path() -> str:
    import lattune_core

    return str(Path(lattune_core.__file__).parent)


# the workers cannot import this test module: ship its one worker function by value
__import__("cloudpickle").register_pickle_by_value(sys.modules[__name__])


def test_an_unreachable_scheduler_is_one_clear_error(tmp_path: Path) -> None:
    from lattune_core.evaluate_dask import DaskCompute

    with pytest.raises(ClusterUnreachable, match="no such scheduler file"):
        DaskCompute(parse_dask(str(tmp_path / "missing.json"))).open()

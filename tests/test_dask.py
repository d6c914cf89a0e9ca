"""Dask: the --dask setting, real clusters on 127.0.0.1, and no Dask import unless asked for.

Two clusters, both started and stopped here: a ``dask scheduler`` with two ``dask
worker`` processes (the ``--dask tcp://…`` and scheduler-file paths), and the
``local:2`` LocalCluster that the engine starts itself. Every process a test starts
is stopped by it, within a bounded time, and checked gone with psutil.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest

from lattune_core import DriveLog, TuningProblem, tune
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.config import config_from_dict
from lattune_core.errors import ConfigError
from lattune_core.evaluate.compute import ClusterUnreachable, DaskTarget, parse_dask
from lattune_core.evaluate.evaluator import (
    GRADIENT,
    JACOBIAN,
    RUNS,
    SerialEvaluator,
    ThreadedEvaluator,
)
from lattune_core.sim import Stopped
from lattune_core.tuning import TuningSession

dask_eval = pytest.importorskip("lattune_core.evaluate.cluster")
DaskEvaluator, shard_bounds = dask_eval.DaskEvaluator, dask_eval.shard_bounds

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
        "import lattune_core, lattune_core.config, lattune_core.evaluate.compute\n"
        "import lattune_core.tuners\n"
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


@contextlib.contextmanager
def dask_processes_cluster(work: Path, n_workers: int) -> Iterator[dict[str, object]]:
    """``dask scheduler`` and ``n_workers`` ``dask worker`` processes (no nanny) on 127.0.0.1,
    free ports (port 0, the bound address read back from the scheduler file), the workers
    importing this tree; all stopped and checked gone at the end."""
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

    def written() -> bool:  # the scheduler writes its file in place: seen empty at first
        try:
            return "address" in json.loads(scheduler_file.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return False

    try:
        start([*dask, "scheduler", "--port", "0", *common], "scheduler")
        _wait_for(written, "the scheduler's start")
        for i in range(n_workers):
            start(
                [*dask, "worker", *common, "--nthreads", "1", "--memory-limit", "1GiB",
                 "--no-nanny", "--name", f"w{i}", "--local-directory", str(work)],
                f"worker{i}",
            )  # fmt: skip
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        _wait_for_workers(address, n_workers)
        yield {"address": address, "scheduler_file": str(scheduler_file), "workers": procs[1:]}
    finally:
        # workers first, while their scheduler still answers their goodbye
        workers, scheduler = procs[1:], procs[:1]
        stop_all([p for proc in workers for p in [proc, *_children(proc)]])
        stop_all([p for proc in scheduler for p in [proc, *_children(proc)]])
        for log in logs:
            log.close()


@pytest.fixture(scope="module")
def dask_processes(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    with dask_processes_cluster(tmp_path_factory.mktemp("dask"), n_workers=2) as cluster:
        yield cluster


def _wait_for_workers(address: str, n_workers: int) -> None:
    """Yield the cluster only once every worker has joined: a test that counts them
    must not race their start."""
    from distributed import Client

    with Client(address, timeout=START_S) as client:
        client.wait_for_workers(n_workers, timeout=START_S)


def _children(proc: psutil.Process) -> list[psutil.Process]:
    try:
        return proc.children(recursive=True)
    except psutil.NoSuchProcess:
        return []


@pytest.fixture(scope="module")
def local_cluster() -> Iterator[object]:
    """``local:2``: LocalCluster(processes=True, n_workers=2, threads_per_worker=1), started
    by the engine on 127.0.0.1, warmed up; its processes checked gone afterwards."""
    from lattune_core.evaluate.cluster import DaskCompute

    before = descendants()
    with DaskCompute(parse_dask("local:2")) as compute:
        yield compute
    assert_no_new_processes(before)


def test_a_local_cluster_is_started_warmed_up_and_described(local_cluster) -> None:
    info = local_cluster.describe()
    assert info["kind"] == "dask" and info["local_cluster"] is True
    assert info["address"].startswith("tcp://127.0.0.1:")
    assert info["workers"] == 2 and info["threads"] == 2
    local_cluster.warm("paper_mpc", None)  # the component's kernels, on each worker
    assert local_cluster.describe()["warm_up_s"] > 0 and local_cluster.step_s > 0


@pytest.mark.parametrize("how", ["address", "scheduler_file"])
def test_a_running_scheduler_is_joined(dask_processes, how: str) -> None:
    from lattune_core.evaluate.cluster import DaskCompute

    with DaskCompute(parse_dask(dask_processes[how])) as compute:
        compute.client.wait_for_workers(2, timeout=START_S)
        compute.warm("paper_mpc", None)  # found there by its entry point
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
    from lattune_core.evaluate.cluster import DaskCompute

    with pytest.raises(ClusterUnreachable, match="no such scheduler file"):
        DaskCompute(parse_dask(str(tmp_path / "missing.json"))).open()


# ---------------------------------------------------------------------------- evaluation
# (tunings here skip the report and diagnosis after the run: equality is about the tuning)

SETTINGS = PlannerSettings()


@pytest.fixture(scope="module")
def campaign(planted, test_track) -> tuple[DriveLog, ...]:
    """Four drives of three lengths: enough for several shards, small enough to be quick."""
    return (planted, test_track, first_samples(planted, 200), planted)


def first_samples(drive: DriveLog, n: int) -> DriveLog:
    return dataclasses.replace(
        drive,
        **{k: getattr(drive, k)[:n] for k in ("t", "s", "v", "d", "theta", "kappa")},
        reference_index=drive.reference_index[:n],
    )


def test_shards_balance_samples_and_never_split_a_drive() -> None:
    assert shard_bounds([100] * 10, threads=2, step_s=1e-3, target_s=0.25) == [0, 3, 5, 8, 10]
    assert shard_bounds([100] * 10, threads=2, step_s=1e-6, target_s=0.3) == [0, 5, 10]
    # 2.1 s of work at 0.3 s a shard: 8 shards, not 7, so both threads get 4 rounds
    assert len(shard_bounds([600] * 200, threads=2, step_s=1.75e-5, target_s=0.3)) - 1 == 8
    assert shard_bounds([100] * 3, threads=8, step_s=1e-6, target_s=0.3) == [0, 1, 2, 3]
    assert shard_bounds([1000, 10, 10, 10], threads=2, step_s=1e-6, target_s=1.0) == [0, 1, 4]


def test_serial_threaded_and_dask_give_identical_costs_and_gradients(
    local_cluster, campaign
) -> None:
    weights = P0 * np.exp(np.random.default_rng(3).normal(0.0, 0.5, size=(4, 5)))
    out = {}
    for evaluator in (SerialEvaluator(), ThreadedEvaluator(threads=2), _dask(local_cluster)):
        evaluator.prepare(campaign, SETTINGS, "fast")
        plain = evaluator.evaluate(weights, want=RUNS)
        sens = evaluator.evaluate(weights[:2], want=JACOBIAN | GRADIENT)
        session = TuningSession(TuningProblem(campaign), evaluator=evaluator)
        q = session.q0 + 0.1
        out[evaluator.name] = (plain, sens, session.gradient(q), session.residual_jacobian(q))
    assert len(out["dask"][0][0].per_drive) == len(campaign)
    for name in ("threads", "dask"):
        (p1, s1, g1, j1), (p2, s2, g2, j2) = out["serial"], out[name]
        assert [e.cost for e in p1 + s1] == [e.cost for e in p2 + s2], name
        for a, b in zip(p1 + s1, p2 + s2, strict=True):
            np.testing.assert_array_equal(a.costs, b.costs)
            np.testing.assert_array_equal(a.residuals, b.residuals)
        for a, b in zip(s1, s2, strict=True):
            np.testing.assert_array_equal(a.jacobian, b.jacobian)
            np.testing.assert_array_equal(a.gradient, b.gradient)
        np.testing.assert_array_equal(g1, g2)
        np.testing.assert_array_equal(j1, j2)


def test_finite_differences_go_to_the_workers_and_give_the_serial_numbers(
    local_cluster, planted
) -> None:
    """A backend without sensitivities (the CasADi reference): a Jacobian's 2P points and
    its centre go to the workers as one population, the Jacobian formed here bit for bit
    as the serial evaluator forms it."""
    drive = first_samples(planted, 40)  # eleven reference runs: a short stretch
    theta = P0 * np.array([1.5, 0.7, 1.2, 1.0, 1.0])
    serial = SerialEvaluator()
    serial.prepare([drive], SETTINGS, "casadi")
    (here,) = serial.evaluate(theta, want=JACOBIAN)
    with _dask(local_cluster) as evaluator:
        evaluator.prepare([drive], SETTINGS, "casadi")
        (there,) = evaluator.evaluate(theta, want=JACOBIAN)
    assert there.numerical and there.closed_loops == here.closed_loops == 1 + 2 * len(theta)
    np.testing.assert_array_equal(there.jacobian, here.jacobian)
    np.testing.assert_array_equal(there.residuals, here.residuals)


def test_a_schedule_and_a_delay_plant_evaluate_alike_on_the_cluster(
    local_cluster, campaign
) -> None:
    """The Simulation travels with the drives: a scheduled, delayed model's costs and
    Jacobians on the workers equal the serial ones bit for bit."""
    from lattune_core.parameters import Schedule
    from lattune_core.plants import Plant
    from lattune_core.sim import Simulation

    sim = Simulation(SETTINGS, Plant("delay_lag", 0.03, 0.02), Schedule((15.0, 20.0)))
    theta = sim.schedule.expand(P0, 5) * np.exp(
        np.random.default_rng(5).normal(0.0, 0.3, size=(3, 10))
    )
    out = {}
    for evaluator in (SerialEvaluator(), _dask(local_cluster)):
        evaluator.prepare(campaign, sim, "fast")
        out[evaluator.name] = (
            evaluator.evaluate(theta, want=RUNS),
            evaluator.evaluate(theta[:1], want=JACOBIAN | GRADIENT),
        )
    (p1, s1), (p2, s2) = out["serial"], out["dask"]
    assert [e.cost for e in p1 + s1] == [e.cost for e in p2 + s2]
    np.testing.assert_array_equal(s1[0].jacobian, s2[0].jacobian)
    np.testing.assert_array_equal(s1[0].gradient, s2[0].gradient)
    assert s1[0].gradient.shape == (10,)


def _dask(compute) -> DaskEvaluator:
    """A DaskEvaluator on the module's running local cluster (joined by its address)."""
    return DaskEvaluator(compute.describe()["address"], lost_s=5.0)


def test_workers_keep_their_drives_and_find_their_data_by_content(local_cluster, campaign):
    evaluator = _dask(local_cluster)
    evaluator.prepare(campaign, SETTINGS, "fast")
    shards = list(evaluator._shards)
    evaluator.evaluate(P0)
    evaluator.prepare(campaign, SETTINGS, "fast")  # the same drives again: nothing re-sent
    assert evaluator._shards == shards
    evaluator.evaluate(2 * P0)
    hits = evaluator.client.run(_shards_hit_their_cache)
    found = [hit for per_worker in hits.values() for hit in per_worker]
    assert found and all(found)
    evaluator.close()


def test_a_busy_worker_keeps_its_shards_tasks(local_cluster, campaign) -> None:
    """A shard's task waits for the worker holding its drives rather than run on an idle
    one, which would fetch a copy and prepare its data again (seconds for a shard)."""
    evaluator = _dask(local_cluster)
    evaluator.prepare(campaign, SETTINGS, "fast")
    client = evaluator.client
    where = {f.key: set(client.who_has([f])[f.key]) for f in evaluator._shards}
    assert all(len(workers) == 1 for workers in where.values())
    busy = next(iter(where[evaluator._shards[0].key]))
    sleeping = client.submit(time.sleep, 1.0, workers=[busy], pure=False)
    time.sleep(0.2)  # the sleep is running when the evaluation's tasks arrive
    evaluator.evaluate(P0)
    sleeping.result()
    assert {f.key: set(client.who_has([f])[f.key]) for f in evaluator._shards} == where
    evaluator.close()


def _shards_hit_their_cache(dask_worker) -> list[bool]:
    """On a worker: does a pickled copy of each held drive find the data prepared for it?"""
    import pickle

    from lattune_core.components.paper_mpc import fast

    hits = []
    for value in list(dask_worker.data.values()):
        if type(value).__name__ == "_Shard" and value._prepared is not None:
            for drive, data in zip(value.drives, value._prepared, strict=True):
                copy = pickle.loads(pickle.dumps(drive))
                # prepare keeps the drive's data and its plant's maps (None: ideal)
                hits.append(fast.drive_data(copy, value.sim) is data[0])
    return hits


def test_a_stop_cancels_the_tasks_and_the_next_evaluation_runs(local_cluster, campaign) -> None:
    evaluator = _dask(local_cluster)
    evaluator.prepare(campaign, SETTINGS, "fast")
    weights = P0 * np.exp(np.random.default_rng(5).normal(0.0, 0.5, size=(20, 5)))
    asked = []

    def should_stop() -> bool:
        # at the first look, while the tasks run: a stop asked for later could come after
        # they have all finished (20 weight sets take a few polls), and nothing would stop
        asked.append(1)
        return True

    with pytest.raises(Stopped):
        evaluator.evaluate(weights, should_stop=should_stop)
    assert len(asked) == 1
    _wait_for(lambda: not any(evaluator.client.processing().values()), "the tasks' end", 30)
    assert evaluator.evaluate(P0)[0].cost == serial_cost(campaign, P0)
    evaluator.close()


def serial_cost(drives: tuple[DriveLog, ...], weights: np.ndarray) -> float:
    evaluator = SerialEvaluator()
    evaluator.prepare(drives, SETTINGS, "fast")
    return evaluator.evaluate(weights)[0].cost


# case -> (tuner, options, starts)
TUNE_CASES = {
    "lm": ("lm", {"max_nfev": 8}, 0),
    "gd": ("gd", {"max_iter": 3}, 0),
    "ml": ("ml", {"max_iter": 2}, 0),
    # five generations of 10, then a short lm polish
    "de": ("de", {"max_evaluations": 200, "popsize": 2, "polish_max_nfev": 2}, 0),
    # a population of 8 per generation, each generation one batch of tasks
    "cmaes": ("cmaes", {"max_evaluations": 120, "polish_max_nfev": 3}, 0),
    # three starts at once, their evaluations in the same tasks
    "lm-starts": ("lm", {"max_nfev": 4}, 2),
    # the filter's stretches of samples on the workers that hold the drives
    "ukf": ("ukf", {"checkpoints": 2}, 0),
}


# The UKF filters the samples one after another, a closed-loop step per sigma point each
# (10 s for the whole campaign here): its case takes the first 200 samples of each drive.
FILTERED_SAMPLES = {"ukf": 200}


def _tuned(campaign, case: str, evaluator) -> object:
    method, options, starts = TUNE_CASES[case]
    if case in FILTERED_SAMPLES:
        campaign = tuple(first_samples(drive, FILTERED_SAMPLES[case]) for drive in campaign)
    problem = TuningProblem(campaign)
    return tune(problem, method, options, evaluator=evaluator, explain=False, starts=starts)


class SerialResults(dict):
    """Each case's tuning on threads in this process, made when a test first asks for it:
    pytest-xdist gives the cases' tests to both workers, and each built all six (16 s) for
    its half."""

    def __init__(self, campaign: tuple[DriveLog, ...]) -> None:
        super().__init__()
        self.campaign = campaign

    def __missing__(self, case: str) -> object:
        self[case] = result = _tuned(self.campaign, case, ThreadedEvaluator())
        return result


@pytest.fixture(scope="module")
def threaded_results(campaign) -> SerialResults:
    return SerialResults(campaign)


@pytest.mark.parametrize("case", sorted(TUNE_CASES))
def test_tuned_on_a_local_cluster_equals_the_threaded_result(
    local_cluster, campaign, threaded_results, case: str, monkeypatch
) -> None:
    """Each tuner's result on the cluster, bit for bit the one on threads here (the same
    steps: as many runs and sensitivities), and worked out there: no drive's closed loop
    runs here, nor (the UKF) a stretch of its samples."""
    from lattune_core.evaluate import evaluator as evaluate

    def here(*_args, **_kwargs):
        raise AssertionError("a stretch of samples was filtered on this machine")

    expected = threaded_results[case]  # made here, before the cluster's run is watched
    monkeypatch.setattr(evaluate.Evaluator, "run_on", here)
    with _dask(local_cluster) as evaluator:
        result = _tuned(campaign, case, evaluator)
    np.testing.assert_array_equal(result.weights, expected.weights)
    assert (result.cost_final, result.nit, result.nfev, result.njev) == (
        expected.cost_final,
        expected.nit,
        expected.nfev,
        expected.njev,
    )
    assert result.compute["kind"] == "dask" and result.compute["workers"] == 2
    assert expected.compute["kind"] == "threads"


@pytest.fixture(scope="module")
def circuits() -> tuple[DriveLog, ...]:
    """Three circuits driven by the planner with hidden weights, 10 s each: the issue's
    campaign, short."""
    from lattune_bench.samples import build_planted_campaign

    return tuple(build_planted_campaign(3, duration_s=10.0))


def test_lm_gives_the_same_weights_on_threads_a_local_and_a_tcp_cluster(
    local_cluster, dask_processes, circuits
) -> None:
    """The same steps wherever lm runs: it once stepped from r and ∂r/∂q here and from the
    normal equations on a cluster, the same cost to 6e-12 but weights up to 6 % apart, in
    72 runs against 48. The weights now agree to 1e-9, with as many runs and Jacobians."""

    def tuned(evaluator):
        options = {"max_nfev": 4}
        return tune(TuningProblem(circuits), "lm", options, evaluator=evaluator, explain=False)

    threads = tuned(ThreadedEvaluator())
    with _dask(local_cluster) as evaluator:
        local = tuned(evaluator)
    with DaskEvaluator(dask_processes["address"], lost_s=5.0) as evaluator:
        tcp = tuned(evaluator)
    assert threads.cost_final < threads.cost_initial
    assert not np.allclose(threads.weights, P0, rtol=1e-3)
    for there in (local, tcp):
        np.testing.assert_allclose(there.weights, threads.weights, rtol=1e-9, atol=0)
        assert there.cost_final == pytest.approx(threads.cost_final, rel=1e-12)
        assert (there.nfev, there.njev, there.nit) == (threads.nfev, threads.njev, threads.nit)
        assert there.compute["kind"] == "dask"
    assert threads.extra["normal_equations"] and tcp.extra["normal_equations"]


def test_a_drive_sends_back_its_normal_equations_not_its_residuals(local_cluster, campaign) -> None:
    """Each drive sends back JᵀJ, Jᵀr and J (31 floats for five weights, whatever its
    length), not its residuals and Jacobian: the products of those, summed where it ran."""
    from lattune_core.evaluate.evaluator import NORMAL

    with _dask(local_cluster) as evaluator:
        evaluator.prepare(campaign, SETTINGS, "fast")
        lean = evaluator.evaluate(P0, want=NORMAL)[0].per_drive
        full = evaluator.evaluate(P0, want=JACOBIAN)[0].per_drive
    for drive, small, big in zip(campaign, lean, full, strict=True):
        assert small.residuals is None and small.jacobian is None
        assert small.normal.jtj.shape == (5, 5) and small.normal.rows == 4 * drive.n_samples
        jtj, jtr = big.jacobian.T @ big.jacobian, big.jacobian.T @ big.residuals
        np.testing.assert_allclose(small.normal.jtj, jtj, rtol=1e-10, atol=1e-12 * abs(jtj).max())
        np.testing.assert_allclose(small.normal.jtr, jtr, rtol=1e-10, atol=1e-12 * abs(jtr).max())


def _sigint_disposition() -> str:
    return "ignored" if signal.getsignal(signal.SIGINT) == signal.SIG_IGN else "handled"


def test_local_workers_ignore_sigint_a_restarted_one_too(local_cluster) -> None:
    """So that a terminal's Ctrl-C, sent to the whole process group, reaches only the tuner."""
    client = local_cluster.client
    assert set(client.run(_sigint_disposition).values()) == {"ignored"}
    victim, pid = sorted(client.run(os.getpid).items())[0]
    psutil.Process(pid).kill()

    def replaced() -> bool:  # its nanny started a new one, which the scheduler knows
        workers = client.scheduler_info()["workers"]
        return len(workers) == 2 and victim not in workers

    _wait_for(replaced, "the worker's restart")
    assert set(client.run(_sigint_disposition).values()) == {"ignored"}


def test_killing_a_worker_mid_tuning_gives_the_same_weights(
    local_cluster, campaign, threaded_results
) -> None:
    """One worker process is killed while an iteration's tasks run: its task and the drives
    it held are computed elsewhere, and the tuning ends where the serial one does."""
    with _dask(local_cluster) as evaluator:
        pids = evaluator.client.run(os.getpid)
        victim = psutil.Process(sorted(pids.values())[0])
        killed = []
        timers: list[threading.Timer] = []

        def kill_during_the_next_iteration(info) -> None:
            if info.iteration == 2:
                timers.append(threading.Timer(0.02, lambda: killed.append(victim.kill())))
                timers[0].start()
            elif timers:  # however late the timer runs on a loaded machine, it kills in the run
                timers[0].join()

        result = tune(
            TuningProblem(campaign),
            "lm",
            TUNE_CASES["lm"][1],
            evaluator=evaluator,
            callback=kill_during_the_next_iteration,
            explain=False,
        )
    assert killed

    def reaped() -> bool:  # killed, and gone or a zombie its nanny has yet to reap
        try:
            return victim.status() == psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return True

    _wait_for(reaped, "the killed worker's end")
    expected = threaded_results["lm"]
    assert result.status == expected.status, result.message  # not a lost cluster, say
    np.testing.assert_array_equal(result.weights, expected.weights)
    assert (result.cost_final, result.nfev) == (expected.cost_final, expected.nfev)
    local_cluster.client.wait_for_workers(2, timeout=START_S)  # the nanny's new worker


# ---------------------------------------------------------------------------- the command


def lattune(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "lattune_tui", *args],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
        env={**os.environ, **(env or {})},
    )


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_an_unreachable_scheduler_is_one_line_exit_2_nothing_written(
    tmp_path: Path, planted_path
) -> None:
    out = tmp_path / "r.json"
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    proc = lattune(
        "--batch", str(planted_path), "--out", str(out), "--tuner", "lm", "--dask", address,
        env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"},
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("lattune-tui:")]
    assert len(errors) == 1 and f"--dask {address}: cannot reach the Dask scheduler" in errors[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_the_command_tunes_on_a_running_scheduler(
    dask_processes, tmp_path: Path, planted_path, planted
) -> None:
    out = tmp_path / "r.json"
    address = dask_processes["address"]
    proc = lattune(
        "--batch", str(planted_path), "--out", str(out), "--tuner", "lm", "--max-iter", "2",
        "--dask", address,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["compute"]["kind"] == "dask" and doc["compute"]["address"] == address
    assert doc["compute"]["workers"] == 2 and doc["compute"]["warm_up_s"] > 0
    assert doc["config"]["dask"] == address
    serial = tune(TuningProblem(planted), "lm", max_iter=2, evaluator=SerialEvaluator())
    assert list(doc["weights"].values()) == serial.weights.tolist()
    assert doc["cost_final"] == serial.cost_final


def test_ctrl_c_during_a_dask_run_writes_the_best_weights_and_releases_the_cluster(
    tmp_path: Path, test_track_path
) -> None:
    """SIGINT to the whole process group, as a terminal's Ctrl-C sends it."""
    out = tmp_path / "r.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "lattune_tui", "--batch", str(test_track_path), "--out", str(out),
         "--tuner", "gd", "--max-iter", "400", "--dask", "local:2"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        tree = [psutil.Process(proc.pid)]
        for line in proc.stderr:
            if line.startswith("iteration 1"):
                break
        else:
            pytest.fail("the run ended before its first iteration")
        tree += psutil.Process(proc.pid).children(recursive=True)
        assert len(tree) >= 3  # the command and its two worker processes at least
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    assert proc.returncode == 130, stderr
    assert "KeyboardInterrupt" not in stderr and "Traceback" not in stderr, stderr
    doc = json.loads(out.read_text())
    assert doc["interrupted"] is True and doc["compute"]["kind"] == "dask"
    assert doc["cost_final"] <= doc["cost_initial"]
    assert "cost J" in stdout
    _, alive = psutil.wait_procs(tree, timeout=15)
    assert not alive, f"processes left running: {alive}"


def test_a_cluster_that_loses_all_its_workers_ends_the_run_with_exit_1(
    tmp_path: Path, test_track_path
) -> None:
    """The only worker is killed mid-run: the best weights so far are written, interrupted,
    with a message that says so, and the command exits 1."""
    out = tmp_path / "r.json"
    with dask_processes_cluster(tmp_path, n_workers=1) as cluster:
        proc = subprocess.Popen(
            [sys.executable, "-m", "lattune_tui", "--batch", str(test_track_path), "--out",
             str(out), "--tuner", "gd", "--max-iter", "400", "--dask", cluster["address"]],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "DASK_DISTRIBUTED__SCHEDULER__NO_WORKERS_TIMEOUT": "1s"},
        )  # fmt: skip
        try:
            for line in proc.stderr:
                if line.startswith("iteration 1"):
                    break
            cluster["workers"][0].kill()
            _, stderr = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    assert proc.returncode == 1, stderr
    assert "lost all its workers" in stderr and "Traceback" not in stderr
    doc = json.loads(out.read_text())
    assert doc["interrupted"] is True and "lost all its workers" in doc["message"]
    assert doc["cost_final"] <= doc["cost_initial"]

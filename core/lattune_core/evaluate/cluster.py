"""Closed-loop evaluation on a Dask distributed cluster (``--dask``); imported only when asked for.

:class:`DaskEvaluator` is the :class:`~.evaluate.Evaluator` that every tuner
already uses, with its closed loops on a cluster: the drives go to the workers once
per tuning (scattered in shards), each evaluation sends only the weight sets, one
task per shard with the whole batch, and the per-drive results, reduced on the
workers to what the caller asked for (costs, residuals, gradients), come back to be
summed here in the drives' order, so serial, threaded and Dask runs agree bit for
bit. The UKF's stretches of samples run on the worker that holds their drive
(:meth:`Evaluator.run_on`), so only the filter's state travels.

:class:`DaskCompute` joins a running scheduler (an address or a scheduler file) or
starts a ``LocalCluster`` of single-threaded worker processes on 127.0.0.1, waits
for workers, and warms the compiled planner up on every one of them before the
first iteration (numba compiles, or loads its on-disk cache, once per worker
process), reporting the time that takes. A local cluster's workers ignore
SIGINT (:func:`dask_setup`), so that Ctrl-C in a terminal (which signals the
whole process group) reaches only the tuner, which stops and keeps its best
weights, and not the workers it still needs to finish cleanly.
"""

from __future__ import annotations

import contextlib
import math
import signal
import statistics
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import CancelledError
from pathlib import Path
from typing import Any

import dask.config
import numpy as np
from dask.utils import parse_timedelta
from distributed import Client, Event, Future, KilledWorker, LocalCluster, wait
from distributed.scheduler import NoValidWorkerError, NoWorkerError

from ..backends import Backend, get_backend
from ..components import get_component, installed
from ..drive import DriveLog, straight_drive
from ..errors import ConfigError
from ..sim import Simulation, Stopped, content_id
from .compute import ClusterLost, ClusterUnreachable, DaskTarget, parse_dask
from .evaluator import (
    COST,
    DriveResult,
    Evaluation,
    Evaluator,
    StopCheck,
    T,
    Want,
    assemble,
    evaluate_drive,
)

WORKER_WAIT_S = 60.0  # how long a joined scheduler may take to show its first worker


def warm_up(component: str, backend: str | None) -> dict[str, float]:
    """Run on each worker: compile (or load from cache) the component's kernels.

    The component is found by entry point in the worker's own process. Returns the
    seconds that took and the seconds per closed-loop step measured afterwards on a
    small drive, which sizes the shards of drives.
    """
    start = time.perf_counter()
    spec = get_component(component)
    spec.warm()
    compiled = time.perf_counter() - start
    drive = straight_drive()
    sim = Simulation(component=component)
    impl = spec.backend(backend)
    impl.run(drive, sim, spec.p0, None)  # the per-drive set-up, out of the timing below
    start = time.perf_counter()
    impl.run(drive, sim, spec.p0, None)
    step_s = (time.perf_counter() - start) / (drive.n_samples - 1)
    return {"warm_up_s": compiled, "step_s": step_s}


def _ready() -> bool:
    """Run on each worker: lattune imports there."""
    return True


def dask_setup(worker: object) -> None:
    """Run by each worker of a local cluster as it starts (it preloads this module), a
    worker that its nanny restarts too: ignore SIGINT, which a terminal's Ctrl-C sends to
    the whole process group, so that only the tuner hears it, stops and keeps its best
    weights, while the workers it still needs stay up until it releases them."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


class DaskCompute:
    """One tuning's use of a Dask cluster: joined or started, warmed up, released at the end."""

    def __init__(self, target: DaskTarget, *, worker_wait_s: float = WORKER_WAIT_S) -> None:
        self.target = target
        self.worker_wait_s = worker_wait_s
        self.cluster: LocalCluster | None = None
        self.client: Client | None = None
        self.warm_up_s = 0.0
        self.step_s = 0.0
        self.info: dict[str, Any] = {}
        self._warmed: set[tuple[str, str | None]] = set()

    def __enter__(self) -> DaskCompute:
        try:
            self.open()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def open(self) -> None:
        target = self.target
        where = f"--dask {target.address}"
        if target.kind == "local":
            self.cluster = LocalCluster(
                n_workers=target.n_workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                preload=[__name__],  # dask_setup: the workers ignore SIGINT
            )
            self.client = Client(self.cluster)
        else:
            if target.kind == "scheduler_file" and not Path(target.address).is_file():
                raise ClusterUnreachable(f"{where}: no such scheduler file")
            try:
                self.client = (
                    Client(target.address)
                    if target.kind == "address"
                    else Client(scheduler_file=target.address)
                )
            except (OSError, TimeoutError, ValueError) as exc:
                raise ClusterUnreachable(
                    f"{where}: cannot reach the Dask scheduler: {_one_line(exc)}"
                ) from None
        try:
            self.client.wait_for_workers(1, timeout=self.worker_wait_s)
        except TimeoutError:
            raise ClusterUnreachable(
                f"{where}: the scheduler has no workers (waited {self.worker_wait_s:.0f} s)"
            ) from None
        self._run_on_workers(_ready)
        threads = self.nthreads()
        self.info = {
            "kind": "dask",
            "address": target.address if target.kind != "local" else self.client.scheduler.address,
            "local_cluster": target.kind == "local",
            "workers": len(threads),
            "threads": sum(threads.values()),
            "warm_up_s": None,  # set once the component is known (warm)
        }

    def _run_on_workers(self, task: Callable[..., Any], *args: Any) -> list[Any]:
        try:
            return list(self.client.run(task, *args).values())  # type: ignore[union-attr]
        except (ImportError, AttributeError, ConfigError) as exc:
            raise ClusterUnreachable(
                f"--dask {self.target.address}: the workers cannot run lattune "
                f"({_one_line(exc)}); install lattune's Dask extra and the component's "
                "package where they run"
            ) from None

    def warm(self, component: str, backend: str | None) -> None:
        """Compile ``component``'s kernels on every worker (once per component and backend)
        and measure its step time there, which sizes the shards."""
        if (component, backend) in self._warmed:
            return
        if not installed(component):
            raise ConfigError(
                f"component {component!r} was registered in this process only; Dask workers "
                "find components by entry point: install its package where they run"
            )
        reports = self._run_on_workers(warm_up, component, backend)
        self.warm_up_s = max(r["warm_up_s"] for r in reports)
        self.step_s = statistics.median(r["step_s"] for r in reports)
        threads = self.nthreads()  # workers that joined since open() are warmed too
        self.info.update(
            workers=len(threads), threads=sum(threads.values()), warm_up_s=self.warm_up_s
        )
        self._warmed.add((component, backend))

    def close(self) -> None:
        """Release the client, and the local cluster if this run started it."""
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    def nthreads(self) -> dict[str, int]:
        """Threads per live worker, by worker address."""
        assert self.client is not None, "DaskCompute is not open"
        return dict(self.client.nthreads())

    def describe(self) -> dict[str, Any]:
        """Where the run ran, as it was when warmed up: the JSON result's ``compute``."""
        return dict(self.info)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


# ---------------------------------------------------------------------------- the evaluator

SHARD_S = 0.3  # work per task for one weight set: the scheduler's few ms per task stay small
POLL_S = 0.05  # how often the client looks at a stop request while tasks run
STOP_CHECK_S = 0.05  # how often a worker asks whether the run was stopped, between drives
WORKER_CHECK_S = 1.0  # how often the client asks the scheduler whether any worker is left
MAX_RESUBMITS = 3  # per shard and evaluation, after its worker or its drives were lost


def shard_bounds(samples: Sequence[int], threads: int, step_s: float, target_s: float) -> list[int]:
    """Edges of contiguous shards of drives (drives i with edges[j] ≤ i < edges[j+1]).

    As many shards as the work of one weight set needs at ``target_s`` each (at
    ``step_s`` per sample), rounded up to a whole number per worker thread so that
    no thread is left with an extra round (7 shards on 2 threads take 4 rounds, 8
    take 4 of shorter ones), while drives last; drives are never split, and shards
    balance their samples.
    """
    n_drives = len(samples)
    work = float(sum(samples)) * step_s
    threads = max(threads, 1)
    count = threads * max(math.ceil(work / target_s / threads), 1)
    count = min(count, n_drives)
    cum = np.cumsum(samples)
    edges = [0]
    for k in range(1, count):
        edge = int(np.searchsorted(cum, cum[-1] * k / count, side="left")) + 1
        edges.append(min(max(edge, edges[-1] + 1), n_drives - (count - k)))
    edges.append(n_drives)
    return edges


class _Shard:
    """Drives that one task evaluates, as they live on a worker.

    Pickled, it carries only the drives, simulation and backend name; on the worker
    the backend's per-drive data is prepared at first use and held here, so it stays
    in the backend's cache (keyed by content) for as long as the shard is kept.
    """

    def __init__(self, drives: tuple[DriveLog, ...], sim: Simulation, backend: str) -> None:
        self.drives, self.sim, self.backend_name = drives, sim, backend
        self._prepared: list[Any] | None = None
        self._lock = threading.Lock()

    def __reduce__(self) -> tuple[Any, ...]:
        return (_Shard, (self.drives, self.sim, self.backend_name))

    def backend(self) -> Backend:
        backend = get_backend(self.backend_name, self.sim.component)
        with self._lock:
            if self._prepared is None:
                prep = backend.prepare
                self._prepared = [prep(d, self.sim) for d in self.drives] if prep else []
        return backend


def prepare_shard(shard: _Shard) -> int:
    """A task: prepare the backend's per-drive data of the shard where it lives."""
    shard.backend()
    return len(shard.drives)


class _StopRequested:
    """The worker's stop check: the run's Dask event, asked at most every STOP_CHECK_S."""

    def __init__(self, event: str) -> None:
        self.event = Event(event)
        self.asked = time.monotonic()

    def __call__(self) -> bool:
        now = time.monotonic()
        if now - self.asked < STOP_CHECK_S:
            return False
        self.asked = now
        return self.event.is_set()


def evaluate_shard(
    shard: _Shard, weights: np.ndarray, want: Want, stop_event: str
) -> tuple[list[list[DriveResult]], float]:
    """The task: every weight set (m×5) on every drive of the shard, drive after drive,
    each reduced on the worker to what ``want`` asks for; with the seconds that took."""
    start = time.perf_counter()
    backend = shard.backend()
    should_stop = _StopRequested(stop_event)
    results = [
        evaluate_drive(
            backend,
            drive,
            shard.sim,
            weights,
            want=want,
            should_stop=should_stop,
        )
        for drive in shard.drives
    ]
    return results, time.perf_counter() - start


def run_on_shard(
    shard: _Shard, index: int, task: Callable[..., Any], args: tuple[Any, ...], stop_event: str
) -> Any:
    """The task of :meth:`DaskEvaluator.run_on`: ``task`` on drive ``index`` of the shard."""
    return task(
        shard.backend(),
        shard.drives[index],
        shard.sim,
        *args,
        should_stop=_StopRequested(stop_event),
    )


class DaskEvaluator(Evaluator):
    """Evaluations on a Dask cluster (``address``: a ``--dask`` value), behind :class:`Evaluator`.

    :meth:`prepare` cuts the drives into shards of about ``shard_s`` seconds of work
    and scatters each shard to the workers once; :meth:`evaluate` then sends only
    the weight sets: one task per shard with the whole batch, the per-drive results
    assembled here in the drives' order, so costs and gradients equal the serial
    evaluator's bit for bit. A task whose worker dies is run again elsewhere by the
    scheduler; a shard whose drives were lost with a worker is scattered again from
    here and its task resubmitted. With no worker left for ``lost_s`` seconds (default:
    Dask's ``distributed.scheduler.no-workers-timeout``, else 30 s) the evaluation ends
    with :class:`ClusterLost`. A stop request cancels the tasks and sets an event that
    the workers check between drives.
    """

    name = "dask"
    runs_are_local = False

    def __init__(
        self,
        address: str,
        *,
        shard_s: float = SHARD_S,
        lost_s: float | None = None,
        worker_wait_s: float = WORKER_WAIT_S,
    ) -> None:
        super().__init__()
        self.shard_s, self.lost_s = shard_s, lost_s or _no_workers_timeout()
        self.compute = DaskCompute(parse_dask(address), worker_wait_s=worker_wait_s)
        self.compute.__enter__()
        self.client: Client = self.compute.client  # type: ignore[assignment]
        self._new_stop_event()
        self._key: tuple[Any, ...] | None = None
        self.edges: list[int] = [0]
        self.prepare_s = 0.0  # the last prepare(): scattering the drives and their set-up
        self.task_s = 0.0  # the last evaluation: seconds its tasks ran on the workers, summed
        self._shards: list[Future] = []
        self._holders: list[list[str]] = []  # the workers holding each shard

    def prepare(
        self, drives: Sequence[DriveLog], sim: Simulation | Any, backend: str | None
    ) -> None:
        super().prepare(drives, sim, backend)
        key = (tuple(content_id(d) for d in self.drives), self.sim, backend)
        if key == self._key:
            return
        self.compute.warm(self.sim.component, backend)
        threads = sum(self.compute.nthreads().values())
        self.edges = shard_bounds(
            [d.n_samples for d in self.drives], threads, self.compute.step_s, self.shard_s
        )
        self._release_shards()
        start = time.perf_counter()
        count = len(self.edges) - 1
        self._holders = [[] for _ in range(count)]
        self._shards = [self._scatter(j) for j in range(count)]
        # the per-drive data, on the workers that hold the drives, before the first iteration
        self.client.gather(
            [
                self.client.submit(prepare_shard, self._shards[j], pure=False, **self._pinned(j))
                for j in range(count)
            ]
        )
        self.prepare_s = time.perf_counter() - start
        self._key = key

    def _scatter(self, j: int) -> Future:
        lo, hi = self.edges[j], self.edges[j + 1]
        shard = _Shard(self.drives[lo:hi], self.sim, self.backend.name)
        future = self.client.scatter(shard, hash=False)
        self._holders[j] = sorted(self.client.who_has([future])[future.key])
        return future

    def _pinned(self, j: int) -> dict[str, Any]:
        """Where shard j's tasks may run: only on the workers holding its drives.

        Its per-drive data are prepared there (seconds for a shard); Dask balances by
        the shard's bytes alone, so an idle worker would otherwise fetch a copy and
        prepare it again (a 7.6 s evaluation in place of 0.3 s on the bench's fleet).
        A holder that dies takes the shard with it: it is scattered again elsewhere.
        """
        return {"workers": self._holders[j], "allow_other_workers": False}

    def _submit(self, j: int, weights: np.ndarray, want: Want) -> Future:
        return self.client.submit(
            evaluate_shard,
            self._shards[j],
            weights,
            want,
            self.stop_event,
            key=f"lattune-shard-{j}-{uuid.uuid4().hex}",
            **self._pinned(j),
        )

    def _evaluate(
        self, weights: np.ndarray, *, want: Want = COST, should_stop: StopCheck = None
    ) -> list[Evaluation]:
        weights = np.atleast_2d(np.asarray(weights, dtype=float))
        self.task_s = 0.0
        shards = range(len(self._shards))
        results = self._gather(shards, lambda j: self._submit(j, weights, want), should_stop)
        per_drive = []
        for j in shards:
            drives, seconds = results[j]
            per_drive.extend(drives)
            self.task_s += seconds
        return assemble(weights, per_drive, want)

    def run_on(
        self, drive: int, task: Callable[..., T], *args: Any, should_stop: StopCheck = None
    ) -> T:
        j = int(np.searchsorted(self.edges, drive, side="right")) - 1
        index = drive - self.edges[j]

        def submit(j: int) -> Future:
            return self.client.submit(
                run_on_shard,
                self._shards[j],
                index,
                task,
                args,
                self.stop_event,
                key=f"lattune-run-on-{j}-{uuid.uuid4().hex}",
                **self._pinned(j),
            )

        return self._gather([j], submit, should_stop)[j]

    def _gather(
        self, shards: Sequence[int], submit: Callable[[int], Future], should_stop: StopCheck
    ) -> dict[int, Any]:
        """Each shard's task's value, by shard: submitted, watched, resubmitted if lost."""
        try:
            return self._watch(shards, submit, should_stop)
        except (OSError, TimeoutError) as exc:  # the scheduler itself is gone
            raise ClusterLost(
                f"lost contact with the Dask scheduler at {self.compute.target.address}: "
                f"{_one_line(exc)}"
            ) from None

    def _watch(
        self, shards: Sequence[int], submit: Callable[[int], Future], should_stop: StopCheck
    ) -> dict[int, Any]:
        pending = {j: submit(j) for j in shards}
        lost: set[int] = set()  # shards whose task and drives went with a worker
        results: dict[int, Any] = {}
        resubmits = dict.fromkeys(pending, 0)
        workerless_since: float | None = None
        looked = time.monotonic()
        try:
            while pending or lost:
                if pending:
                    # a cancelled future (its drives lost with a worker) is handled below
                    with contextlib.suppress(TimeoutError, CancelledError):
                        wait(list(pending.values()), timeout=POLL_S, return_when="FIRST_COMPLETED")
                else:
                    time.sleep(POLL_S)
                for j, future in list(pending.items()):
                    if future.status == "pending":
                        continue
                    del pending[j]
                    if future.status == "finished":
                        # a worker that dies between finishing the task and sending its
                        # value loses it: the scheduler forgets the key (its shard went
                        # too) and the future is cancelled; that shard is lost like any
                        with contextlib.suppress(CancelledError):
                            results[j] = future.result()
                            continue
                    self._raise_if_genuine(future)
                    resubmits[j] += 1
                    if resubmits[j] > MAX_RESUBMITS:
                        raise ClusterLost(
                            f"the Dask cluster keeps losing the drives of shard {j} "
                            f"({_one_line(_failure(future))})"
                        )
                    lost.add(j)
                if should_stop is not None and should_stop():
                    self._stop_tasks()
                    raise Stopped
                now = time.monotonic()
                if lost or now - looked >= WORKER_CHECK_S:
                    looked = now
                    if self.client.scheduler_info(n_workers=1)["workers"]:
                        workerless_since = None
                        for j in sorted(lost):
                            self._shards[j] = self._scatter(j)
                            pending[j] = submit(j)
                        lost.clear()
                    elif workerless_since is None:
                        workerless_since = now
                    elif now - workerless_since > self.lost_s:
                        raise ClusterLost(
                            f"the Dask cluster at {self.compute.target.address} "
                            f"lost all its workers (none for {self.lost_s:.0f} s)"
                        )
        finally:
            if pending:
                self.client.cancel(list(pending.values()))
        return results

    def _new_stop_event(self) -> None:
        self.stop_event = f"lattune-stop-{uuid.uuid4().hex}"
        self._event = Event(self.stop_event, client=self.client)

    def _stop_tasks(self) -> None:
        """Tell the running tasks to stop (they check between drives); the next evaluation's
        tasks get an event of their own, so this one stays set for the tasks still running."""
        self._event.set()
        self._new_stop_event()

    def _raise_if_genuine(self, future: Future) -> None:
        """Re-raise what the evaluation itself raised; a lost worker or lost data is not that,
        and a scheduler that gave up waiting for workers has lost them all."""
        if future.status == "error":
            exc = future.exception()
            if isinstance(exc, NoWorkerError | NoValidWorkerError):
                raise ClusterLost(
                    f"the Dask cluster at {self.compute.target.address} lost all its workers "
                    "(its scheduler's no-workers-timeout passed)"
                )
            if not isinstance(exc, KilledWorker):
                raise exc

    def _release_shards(self) -> None:
        if self._shards:
            self.client.cancel(self._shards)
            self._shards = []

    def describe(self) -> dict[str, Any]:
        return self.compute.describe()

    def close(self) -> None:
        if self.compute.client is not None:
            with contextlib.suppress(Exception):
                self._release_shards()
        self.compute.close()


def _no_workers_timeout() -> float:
    """How long an evaluation waits with no worker left: Dask's own setting for that,
    ``distributed.scheduler.no-workers-timeout``, where it is set, else 30 s."""
    value = dask.config.get("distributed.scheduler.no-workers-timeout", None)
    return parse_timedelta(value) if value is not None else 30.0


def _failure(future: Future) -> BaseException | str:
    return future.exception() if future.status == "error" else future.status

"""Closed-loop evaluation on a Dask distributed cluster (``--dask``); imported only when asked for.

:class:`DaskCompute` joins a running scheduler (an address or a scheduler file) or
starts a ``LocalCluster`` of single-threaded worker processes on 127.0.0.1, waits
for workers, and warms the compiled planner up on every one of them before the
first iteration (numba compiles, or loads its on-disk cache, once per worker
process), reporting the time that takes. A local cluster's processes ignore
SIGINT, so that Ctrl-C in a terminal (which signals the whole process group)
reaches only the tuner, which stops and keeps its best weights, and not the
workers it still needs to finish cleanly.
"""

from __future__ import annotations

import contextlib
import signal
import statistics
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from distributed import Client, LocalCluster

from .compute import ClusterUnreachable, DaskTarget
from .drive import DriveLog
from .reference import ReferencePath
from .settings import P0, PlannerSettings

WORKER_WAIT_S = 60.0  # how long a joined scheduler may take to show its first worker


def _warm_up_drive(n: int = 200) -> DriveLog:
    """A small straight drive that starts off the line: every compiled path runs on it."""
    t = 0.1 * np.arange(n)
    v = np.full(n, 10.0)
    s = v * t
    road = ReferencePath(np.array([0.0, s[-1] + 100.0]), np.zeros(2), np.zeros(2))
    return DriveLog(
        t=t,
        s=s,
        v=v,
        d=0.5 * np.exp(-t / 3.0),
        theta=np.zeros(n),
        kappa=np.zeros(n),
        references=(road,),
        reference_index=np.zeros(n, dtype=int),
    )


def warm_up() -> dict[str, float]:
    """Run on each worker: compile (or load numba's cache for) the fast planner's kernels.

    Returns the seconds that took and the seconds per closed-loop step measured
    afterwards on the same drive, which sizes the shards of drives.
    """
    start = time.perf_counter()
    from . import fast

    drive, settings = _warm_up_drive(), PlannerSettings()
    fast.run_with_sensitivities(drive, settings, P0)
    fast.run_many(drive, settings, np.array([P0, 2.0 * P0]), threads=1)
    compiled = time.perf_counter() - start
    start = time.perf_counter()
    fast.run(drive, settings, P0)
    step_s = (time.perf_counter() - start) / (drive.n_samples - 1)
    return {"warm_up_s": compiled, "step_s": step_s}


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Child processes started inside inherit SIGINT ignored (it survives exec)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class DaskCompute:
    """One tuning's use of a Dask cluster: joined or started, warmed up, released at the end."""

    def __init__(self, target: DaskTarget, *, worker_wait_s: float = WORKER_WAIT_S) -> None:
        self.target = target
        self.worker_wait_s = worker_wait_s
        self.cluster: LocalCluster | None = None
        self.client: Client | None = None
        self.warm_up_s = 0.0
        self.step_s = 0.0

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
            with _sigint_ignored():
                self.cluster = LocalCluster(
                    n_workers=target.n_workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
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
        try:
            reports = list(self.client.run(warm_up).values())
        except (ImportError, AttributeError) as exc:
            raise ClusterUnreachable(
                f"{where}: the workers cannot run lattune ({_one_line(exc)}); "
                "install lattune-core[dask] where they run"
            ) from None
        self.warm_up_s = max(r["warm_up_s"] for r in reports)
        self.step_s = statistics.median(r["step_s"] for r in reports)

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
        """Where the run ran: the JSON result's ``compute``."""
        threads = self.nthreads()
        scheduler = self.client.scheduler.address if self.client is not None else None
        return {
            "kind": "dask",
            "address": self.target.address if self.target.kind != "local" else scheduler,
            "local_cluster": self.target.kind == "local",
            "workers": len(threads),
            "threads": sum(threads.values()),
            "warm_up_s": self.warm_up_s,
        }


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__

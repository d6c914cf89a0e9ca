"""Where the closed loops run on a cluster: the ``--dask`` setting, read without importing Dask.

``local:N`` starts a ``LocalCluster`` of N single-threaded worker processes on this
machine and closes it at the end; an address with a scheme (``tcp://host:8786``,
``tls://host:8786``) connects to a running scheduler; anything else names a
scheduler file, the JSON that ``dask scheduler --scheduler-file FILE`` writes.
Dask itself is imported only by :mod:`lattune_core.evaluate.cluster`, when a run asks
for it.
"""

from __future__ import annotations

import json
import re
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from ..errors import ConfigError, LattuneError
from ..extras import install_hint

if TYPE_CHECKING:
    from .evaluator import Evaluator

SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
DASK_PACKAGES = ("dask", "distributed")
# Where no installed distribution says which extra brings it (a copy of the code on its own).
INSTALL_HINT = "pip install 'dask>=2024.8' 'distributed>=2024.8'"
PROBE_S = 2.0  # a scheduler's host that answers at all answers a TCP connect in far less
_ADDRESS = re.compile(r"^(?P<scheme>[a-z]+)://(?P<host>\[[^\]]+\]|[^:/\[\]]+):(?P<port>\d+)/?$")


class ClusterUnreachable(LattuneError):
    """The cluster cannot be reached or used at the start: one line, exit 2, nothing written."""


class ClusterLost(LattuneError):
    """The cluster lost every worker during a run: the best weights so far are kept, exit 1."""


@dataclass(frozen=True)
class DaskTarget:
    """A parsed ``--dask`` value: ``address`` is the scheduler address or file path as given
    (``local:N`` for a local cluster, with ``n_workers`` = N)."""

    kind: Literal["local", "address", "scheduler_file"]
    address: str
    n_workers: int | None = None


def parse_dask(text: str, where: str = "--dask") -> DaskTarget:
    """Read ``local:N``, ``SCHEME://HOST:PORT`` or a scheduler file; ConfigError if malformed."""
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(
            f"{where}: give local:N, a scheduler address such as tcp://host:8786, "
            "or a scheduler file"
        )
    text = text.strip()
    if text.startswith("local:") or text == "local":
        count = text.removeprefix("local").removeprefix(":")
        if not count.isdigit() or int(count) < 1:
            raise ConfigError(f"{where} {text}: local:N needs a number of workers N ≥ 1")
        return DaskTarget("local", f"local:{int(count)}", int(count))
    if "://" in text:
        match = _ADDRESS.match(text)
        if match is None or match["scheme"] not in SCHEMES:
            raise ConfigError(
                f"{where} {text}: a scheduler address is SCHEME://HOST:PORT with SCHEME one of "
                f"{', '.join(SCHEMES)}, e.g. tcp://127.0.0.1:8786"
            )
        if not 0 < int(match["port"]) < 65536:
            raise ConfigError(f"{where} {text}: port {match['port']} is out of range")
        return DaskTarget("address", text.rstrip("/"))
    return DaskTarget("scheduler_file", text)


def dask_evaluator(address: str) -> Evaluator:
    """The Dask evaluator on ``address``; ClusterUnreachable, in one line, when it cannot be.

    Two refusals come first, before Dask would take its time: Dask itself not
    installed (the extra is optional), and a scheduler address where nothing
    listens, which Dask retries until its connect timeout (30 s) although the
    host said no at once. A host that does not answer is still left to Dask.
    """
    target = parse_dask(address)
    try:
        from .cluster import DaskEvaluator
    except ModuleNotFoundError as exc:
        if (exc.name or "").partition(".")[0] not in DASK_PACKAGES:
            raise
        hint = install_hint(__name__, exc.name or "distributed") or INSTALL_HINT
        raise ClusterUnreachable(
            f"--dask {address}: Dask is not installed here (no module {exc.name!r}); install "
            f"the Dask extra where lattune runs: {hint}"
        ) from None
    refused = _refused(target)
    if refused:
        raise ClusterUnreachable(
            f"--dask {address}: cannot reach the Dask scheduler: connection refused at "
            f"{refused} (no scheduler listens there)"
        )
    return DaskEvaluator(address=address)


def _refused(target: DaskTarget) -> str | None:
    """``host:port`` of a TCP scheduler address that refuses connections, else None."""
    address = target.address
    if target.kind == "scheduler_file":
        try:
            address = json.loads(Path(address).read_text(encoding="utf-8"))["address"]
        except (OSError, ValueError, KeyError, TypeError):
            return None  # Dask says what is wrong with the file
    elif target.kind != "address":
        return None
    match = _ADDRESS.match(str(address))
    if match is None or match["scheme"] not in ("tcp", "tls"):
        return None
    host, port = match["host"].strip("[]"), int(match["port"])
    try:
        socket.create_connection((host, port), timeout=PROBE_S).close()
    except ConnectionRefusedError:
        return f"{host}:{port}"
    except OSError:
        return None
    return None

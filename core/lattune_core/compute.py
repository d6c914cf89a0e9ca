"""Where the closed loops run on a cluster: the ``--dask`` setting, read without importing Dask.

``local:N`` starts a ``LocalCluster`` of N single-threaded worker processes on this
machine and closes it at the end; an address with a scheme (``tcp://host:8786``,
``tls://host:8786``) connects to a running scheduler; anything else names a
scheduler file, the JSON that ``dask scheduler --scheduler-file FILE`` writes.
Dask itself is imported only by :mod:`lattune_core.evaluate_dask`, when a run asks
for it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from .errors import ConfigError, LattuneError

SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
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

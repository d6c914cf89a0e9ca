"""Every finished or stopped run, kept per drive log in the state directory across restarts.

A log is known by the SHA-256 of its bytes, so a renamed or moved file keeps its
runs and a changed one starts afresh. Each log's runs are one JSON file,
``history/<sha256>.json``, rewritten atomically when a run is added. A run keeps
what a comparison needs without the engine's objects: the whole config (planner
settings, bounds, held weights, backend, tuner options), both weight vectors,
costs, deviations and the cost per iteration. A closed-loop run is a pure function
of drive, settings and weights, so its curves are recomputed from these when shown.
Like the recent list, history is state: an unreadable file is ignored, not fatal.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lattune_core import TuningResult
from lattune_core.atomic import atomic_write
from lattune_core.components import DEFAULT_COMPONENT, get_component
from lattune_core.config import TuningConfig, config_from_dict

from .recent import state_dir

if TYPE_CHECKING:
    from .messages import RunRequest

DIRECTORY = "history"
SCHEMA = 1  # the file's layout; a file without one is of schema 1


@dataclass(frozen=True)
class RunRecord:
    """One run as kept: enough to list it, compare it, and start again from its weights."""

    number: int
    started: str  # ISO 8601, UTC, to the second
    log: str
    sha256: str
    tuner: str
    config: Mapping[str, Any]  # TuningConfig.to_dict() of the run
    max_iter: int | None
    initial_weights: tuple[float, ...]
    weights: tuple[float, ...]
    cost_initial: float
    cost_final: float
    deviations_initial: Mapping[str, float]
    deviations_final: Mapping[str, float]
    iterations: int
    evaluations: int
    wall_s: float
    interrupted: bool
    message: str
    options: Mapping[str, Any] = field(default_factory=dict)
    history: tuple[tuple[int, float, float], ...] = ()
    warnings: tuple[str, ...] = ()
    explanations: tuple[str, ...] = ()
    # θ's entry names; records written before parameters had names hold the component's
    # weights, each once
    names: tuple[str, ...] = ()

    @property
    def component(self) -> str:
        """The component the run tuned (records from before components: the paper's)."""
        return str(self.config.get("component", DEFAULT_COMPONENT))

    @classmethod
    def of(
        cls,
        result: TuningResult,
        request: RunRequest,
        *,
        log: str,
        sha256: str,
        number: int,
        started: datetime,
    ) -> RunRecord:
        return cls(
            number=number,
            started=started.isoformat(timespec="seconds"),
            log=log,
            sha256=sha256,
            tuner=result.method,
            config={**request.config.to_dict(), "tuner": result.method},
            max_iter=request.config.max_iter,
            initial_weights=tuple(float(w) for w in result.initial_weights),
            weights=tuple(float(w) for w in result.weights),
            cost_initial=float(result.cost_initial),
            cost_final=float(result.cost_final),
            deviations_initial={k: float(v) for k, v in result.deviations_initial.items()},
            deviations_final={k: float(v) for k, v in result.deviations_final.items()},
            iterations=int(result.iterations),
            evaluations=int(result.evaluations),
            wall_s=float(result.wall_s),
            interrupted=bool(result.interrupted),
            message=result.message,
            options=dict(result.options),
            history=tuple((int(i), float(c), float(b)) for i, c, b in result.history),
            warnings=result.diagnosis.warnings if result.diagnosis else (),
            explanations=result.diagnosis.explanations if result.diagnosis else (),
            names=tuple(result.names),
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunRecord:
        """The record as saved; KeyError/TypeError/ValueError for one that is not."""
        values = dict(data)
        for key in ("initial_weights", "weights", "warnings", "explanations"):
            values[key] = tuple(values.get(key, ()))
        component = dict(values.get("config", {})).get("component", DEFAULT_COMPONENT)
        values["names"] = tuple(values.get("names") or get_component(component).weight_names)
        values["history"] = tuple(tuple(h) for h in values.get("history", ()))
        record = cls(**values)
        n = len(record.names)
        if len(record.weights) != n or len(record.initial_weights) != n:
            raise ValueError(f"a run needs one value per parameter ({n})")
        return record

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def tuning_config(self) -> TuningConfig:
        """The run's settings as a config (LattuneError if this version cannot read them)."""
        return config_from_dict(self.config)

    @property
    def weights_array(self) -> np.ndarray:
        return np.array(self.weights)

    @property
    def change(self) -> float:
        """Relative change of the cost, −1…0 for a run that lowered it."""
        if not (self.cost_initial > 0 and math.isfinite(self.cost_final)):
            return float("nan")
        return self.cost_final / self.cost_initial - 1.0


class History:
    """The runs of each log, oldest first, in ``<state dir>/history``.

    Two app instances may add runs of the same log at once: each addition reads,
    appends and rewrites the file under an exclusive lock (``<sha256>.lock``), so
    neither loses the other's run. A file that cannot be read is moved aside, not
    overwritten, and a file of a newer ``SCHEMA`` is left alone.
    """

    def __init__(self, directory: Path | None = None) -> None:
        self.directory = (directory or state_dir()) / DIRECTORY

    def _file(self, sha256: str) -> Path:
        return self.directory / f"{sha256}.json"

    def load(self, sha256: str) -> list[RunRecord]:
        """The log's runs; entries this version cannot read are left out (and kept on disk)."""
        try:
            data = json.loads(self._file(sha256).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return []
        entries = data.get("runs") if isinstance(data, dict) else None
        records = []
        for entry in entries if isinstance(entries, list) else []:
            with contextlib.suppress(KeyError, TypeError, ValueError):
                records.append(RunRecord.from_dict(entry))
        return records

    def add(self, record: RunRecord) -> str | None:
        """Append ``record`` to its log's file; what the user should know, if anything
        (the run not kept and why, or an unreadable file moved aside)."""
        path = self._file(record.sha256)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            with _locked(path.with_suffix(".lock")):
                runs, note = self._runs_to_extend(path)
                if runs is None:
                    return note
                text = json.dumps(
                    {
                        "schema": SCHEMA,
                        "log": record.log,
                        "sha256": record.sha256,
                        "runs": [*runs, record.to_dict()],
                    },
                    indent=1,
                )
                atomic_write(path, lambda stream: stream.write(text.encode() + b"\n"))
        except OSError as exc:
            return f"run not kept in the history: {path}: {exc.strerror or exc}"
        return note

    @staticmethod
    def _runs_to_extend(path: Path) -> tuple[list[Any] | None, str | None]:
        """The runs already in ``path`` (None: leave the file alone), and a note for the user."""
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return [], None
        try:
            data = json.loads(text)
            if not isinstance(data, dict) or not isinstance(data.get("runs"), list):
                raise ValueError("no list of runs")
        except ValueError:
            aside = path.with_name(f"{path.name}.unreadable-{datetime.now():%Y%m%d-%H%M%S}")
            path.replace(aside)
            return [], f"the history file {path} could not be read: kept aside as {aside.name}"
        schema = data.get("schema", 1)
        if not isinstance(schema, int) or schema > SCHEMA:
            return None, (
                f"run not kept in the history: {path} was written by a newer lattune "
                f"(schema {schema}, this one reads {SCHEMA})"
            )
        return data["runs"], None


@contextlib.contextmanager
def _locked(lock: Path) -> Iterator[None]:
    """An exclusive lock on ``lock`` (created if need be) for the ``with`` block."""
    with open(lock, "a+b") as stream:
        fcntl.flock(stream, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(stream, fcntl.LOCK_UN)

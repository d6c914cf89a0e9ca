"""Messages between the engine's worker threads and the screens, as small dataclasses."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from textual.message import Message

from lattune_core import ClosedLoopRun, DriveLog, IterationInfo, TuningProblem, TuningResult
from lattune_core.config import TuningConfig


@dataclass
class LogChosen(Message):
    """The user picked a file to open; ``use_intact`` after agreeing to skip its damaged parts."""

    path: Path
    use_intact: bool = False


@dataclass
class DriveLoaded(Message):
    """A drive log was read and validated: its segments, one unless it had to be split."""

    path: Path
    drives: tuple[DriveLog, ...]


@dataclass
class DriveLoadFailed(Message):
    """A drive log could not be used; ``error`` is the loader's message, ready to show.

    ``damaged``: the file is damaged in places and its intact parts could be used.
    """

    path: Path
    error: str
    damaged: bool = False


@dataclass(frozen=True, eq=False)
class RunRequest:
    """What to tune: the drive's segments, a validated config, and the run's iteration limit."""

    drives: tuple[DriveLog, ...]
    config: TuningConfig
    max_iter: int | None

    def problem(self) -> TuningProblem:
        config = self.config
        return TuningProblem(
            drives=self.drives,
            settings=config.planner,
            bounds=config.bounds,
            backend=config.backend,
            held=config.held,
        )

    def iteration_limit(self) -> int | None:
        """The lower of the run's limit and the tuner's own ``max_iter`` option, if any."""
        own = getattr(self.config.options_for(self.config.tuner), "max_iter", None)
        limits = [n for n in (self.max_iter, own) if isinstance(n, int)]
        return min(limits) if limits else None


@dataclass
class RunRequested(Message):
    """The set-up screen has a valid request and wants it tuned."""

    request: RunRequest


@dataclass
class StartRunReady(Message):
    """The closed loop with the start weights on each segment, for the 'start' curves."""

    runs: tuple[ClosedLoopRun, ...]


@dataclass
class TuningProgress(Message):
    """One iteration of the tuner (sent from the worker thread)."""

    info: IterationInfo


@dataclass
class TuningFinished(Message):
    """The tuner returned: converged, at its limit, or stopped with the best weights so far."""

    result: TuningResult


@dataclass
class TuningCancelled(Message):
    """Stopped before the tuner began, so there is no result to show."""

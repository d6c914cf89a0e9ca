"""Messages between the engine's worker threads, the screens and the app, as small dataclasses.

Screens change the session only by posting one of these to the app (they bubble
up from the screen); the app's handlers are the only writers of the session.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

from textual.message import Message

from lattune_core import ClosedLoopRun, DriveLog, IterationInfo, TuningProblem, TuningResult
from lattune_core.campaign import CampaignDrive, LogEntry, costed
from lattune_core.components import get_component
from lattune_core.config import TuningConfig

from .history import RunRecord


@dataclass
class LogChosen(Message):
    """The user picked a file to open; ``use_intact`` after agreeing to skip its damaged parts."""

    path: Path
    use_intact: bool = False


@dataclass
class DriveLoaded(Message):
    """A drive log was read and validated: its segments, one unless it had to be split.

    The loader hashed what it read (``DriveLog.sha256``): the key of the log's run history.
    """

    path: Path
    drives: tuple[DriveLog, ...]


@dataclass
class CampaignChosen(Message):
    """The user picked several logs at once: files, a directory of logs or a manifest;
    ``entries``, if given, are the logs with the roles and groups chosen for them."""

    paths: tuple[Path, ...]
    entries: tuple[LogEntry, ...] = ()


@dataclass
class CampaignRegrouped(Message):
    """The open campaign's drives with the roles and groups the user changed after it opened."""

    campaign: tuple[CampaignDrive, ...]


@dataclass
class CampaignLoaded(Message):
    """Every log of a campaign was read: its drives (segments) with their group and role.

    ``source`` names what was opened (the directory, the manifest, or the first file).
    """

    source: Path
    drives: tuple[CampaignDrive, ...]


@dataclass
class BagChosen(Message):
    """The chosen file is a ROS 2 bag: its topics' roles are chosen before it is imported."""

    path: Path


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
    """What to tune: the campaign's drives and a validated config (its ``max_iter`` caps the run).

    The tuner sees the training drives; the validation drives are scored after the run,
    and with ``folds`` = K the training drives are cross-validated in K folds.
    """

    campaign: tuple[CampaignDrive, ...]
    config: TuningConfig
    folds: int | None = None

    @cached_property
    def costed(self) -> tuple[CampaignDrive, ...]:
        """The campaign's drives as J counts them: the config's ``[cost]`` (weighting,
        scales) and each drive's weight, as ``--batch`` counts them."""
        channels = get_component(self.config.component).channels
        return tuple(costed(self.campaign, self.config.cost, channels))

    @property
    def train(self) -> tuple[CampaignDrive, ...]:
        return tuple(d for d in self.costed if d.role == "train")

    @property
    def validation(self) -> tuple[CampaignDrive, ...]:
        return tuple(d for d in self.costed if d.role == "validation")

    @property
    def drives(self) -> tuple[DriveLog, ...]:
        """The training drives, as the tuner gets them."""
        return tuple(d.drive for d in self.train)

    def problem(self) -> TuningProblem:
        config = self.config
        return config.problem(self.drives)

    def iteration_limit(self) -> int | None:
        """The lower of the run's limit and the tuner's own ``max_iter`` option, if any."""
        own = getattr(self.config.options_for(self.config.tuner), "max_iter", None)
        limits = [n for n in (self.config.max_iter, own) if isinstance(n, int)]
        return min(limits) if limits else None

    def iteration_budget(self) -> int | None:
        """The most iterations the run can take: its limit, else the tuner's own budget of
        evaluations (``max_nfev``: each iteration evaluates the cost at least once)."""
        limit = self.iteration_limit()
        if limit is not None:
            return limit
        own = getattr(self.config.options_for(self.config.tuner), "max_nfev", None)
        return own if isinstance(own, int) else None


@dataclass
class DraftEdited(Message):
    """The set-up's fields changed: the config they make, or what is wrong with them.

    ``config`` is None while ``problems`` is not empty; the session keeps the last
    valid draft and the problems, so nothing is lost or taken silently.
    """

    config: TuningConfig | None
    problems: tuple[str, ...] = ()
    folds: int | None = None  # K-fold cross-validation after the run (None: none)


@dataclass
class ProposalUndone(Message):
    """The set-up took back one part (``part``: component, params or plant) of what the open
    log's drives proposed."""

    part: str


@dataclass
class DraftReset(Message):
    """The set-up went back to the component's defaults (``config``): nothing carried over."""

    config: TuningConfig


@dataclass
class RunRequested(Message):
    """Tune the session's draft on the session's drives."""


@dataclass
class StartFrom(Message):
    """Make a stored run's weights (and its settings) the draft, and go to the set-up."""

    record: RunRecord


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
    """The tuner returned: converged, at its limit, or stopped with the best weights so far.

    ``sections``: the campaign's keys of the result document (``drives``, ``validation``).
    """

    result: TuningResult
    sections: dict[str, Any]


@dataclass
class TuningFailed(Message):
    """The run could not start or go on (the cluster unreachable or lost): shown in place."""

    error: str


@dataclass
class TuningStage(Message):
    """What the run does after the tuner's last iteration (explaining, validating), in words."""

    doing: str


@dataclass
class KernelsCompiling(Message):
    """The run's component compiles its kernels (or loads them) before its first closed
    loop; ``component`` None: done."""

    component: str | None


@dataclass
class ComputeReady(Message):
    """Where the closed loops run (``Evaluator.describe()``), once the evaluator is up."""

    compute: dict[str, Any]


@dataclass
class TuningCancelled(Message):
    """Stopped before the tuner began, so there is no result to show."""


@dataclass
class RunEnded(Message):
    """A run's result is ready to be kept in the history (posted as soon as the tuner returns)."""

    request: RunRequest
    result: TuningResult
    sections: dict[str, Any]


@dataclass
class ResultsReady(Message):
    """The ended run's screen is on top, no dialog over it: it gives way to the results."""

    request: RunRequest
    result: TuningResult
    sections: dict[str, Any]


@dataclass
class Exported(Message):
    """``result`` was written to ``path``."""

    path: Path
    result: TuningResult


@dataclass
class RunsReplayed(Message):
    """The closed loop of a stored run's weights on each segment, for the comparison's plots."""

    index: int
    runs: tuple[ClosedLoopRun, ...]

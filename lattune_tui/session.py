"""The app's state: the open log(s), the draft config of the next run, and their runs.

A single log is a campaign of one log (its segments, all for training); a
campaign opened from several files, a directory or a manifest keeps each drive's
group and role, and its runs are kept under one key made from its logs' hashes.

One object, owned by the app, is the single source of truth. Screens read it to
draw themselves and post messages (:mod:`.messages`) to change it; only the
app's handlers call the methods here, so no screen ever reads another screen's
widgets and a screen that was never shown cannot lose or hide an edit.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lattune_core import DriveLog, TuningResult
from lattune_core.campaign import CampaignDrive
from lattune_core.components.propose import Proposal
from lattune_core.config import TuningConfig
from lattune_core.errors import LattuneError
from lattune_core.io import ImportSettings

from .history import RunRecord
from .messages import RunRequest
from .places import user_folder
from .proposal import apply_proposal, carried, run_name, undo_part


@dataclass
class Session:
    """What the user has chosen and done so far; kept across screens, logs and runs.

    ``config`` is the last valid draft (its ``max_iter`` caps the run), ``folds`` its
    cross-validation (None: none); ``problems`` says what is wrong with the fields as they
    are now (empty when they match the draft).
    ``log`` names what was opened (a log, a directory of logs or a manifest), ``campaign``
    its drives with their roles. ``runs`` are the open log's (or campaign's), oldest first;
    ``unexported`` counts the runs of this app session whose result was not exported
    (each export takes its own off), ``export_dir`` is where the last export went and
    ``export_format`` its format.
    ``proposed`` says what the open log's drives (their ``proposal``) changed in the draft, a
    (part, line) each, which ``undo_proposal`` takes back one part at a time (``undone``),
    the draft made again from the draft as it was (``unproposed``) with the parts left;
    ``carried``: the draft came from another log (``unmatched``: with a component the open
    log's drives do not ask for); ``start`` whose tuned weights the draft starts from.
    """

    config: TuningConfig = field(default_factory=TuningConfig)
    problems: tuple[str, ...] = ()
    folds: int | None = None
    log: Path | None = None
    sha256: str | None = None
    campaign: tuple[CampaignDrive, ...] = ()
    runs: list[RunRecord] = field(default_factory=list)
    _unexported: list[TuningResult] = field(default_factory=list)
    export_dir: Path | None = None
    export_format: str = "json"  # the last export's (json, yaml or param), kept across restarts
    proposed: tuple[tuple[str, str], ...] = ()
    proposal: Proposal | None = None
    unproposed: TuningConfig | None = None
    undone: frozenset[str] = frozenset()
    carried: bool = False
    unmatched: bool = False
    start: str | None = None

    @property
    def drives(self) -> tuple[DriveLog, ...]:
        """The training drives: what a run tunes on."""
        return tuple(d.drive for d in self.campaign if d.role == "train")

    def open(
        self,
        path: Path,
        campaign: tuple[CampaignDrive, ...],
        sha256: str | None,
        runs: list[RunRecord],
        proposal: Proposal | None = None,
    ) -> None:
        """A new log or campaign is open: its drives and stored runs; the draft carries over,
        with what ``proposal`` proposes for its drives taken (and said, to be undone).

        Another log's last export folder does not: its exports go beside it.
        """
        if path != self.log:
            self.export_dir = None
            self.carried = self.log is not None
        self.log, self.campaign, self.sha256, self.runs = path, campaign, sha256, runs
        self.proposed, self.proposal, self.unproposed, self.undone = (), None, None, frozenset()
        # a component no drive of this log asks for, kept from the last one: said
        self.unmatched = proposal is not None and not (proposal.matched or proposal.component)
        if proposal is not None:
            config, lines = apply_proposal(self.config, proposal)
            if lines:
                self.proposed, self.proposal, self.unproposed = tuple(lines), proposal, self.config
                self.config, self.problems = config, ()

    def regroup(
        self, campaign: tuple[CampaignDrive, ...], sha256: str | None, runs: list[RunRecord]
    ) -> None:
        """The open campaign's drives with other roles or groups: its runs are those kept
        under its new key (:func:`campaign_key` counts the roles)."""
        self.campaign, self.sha256, self.runs = campaign, sha256, runs

    def undo_proposal(self, part: str) -> None:
        """The draft with ``part`` of the open log's proposal undone, made again from the
        draft as it was before it, the edits made since kept (:func:`.proposal.undo_part`)."""
        if self.proposal is None or self.unproposed is None:
            return
        self.undone |= {part}
        config, lines = undo_part(self.unproposed, self.proposal, self.undone, part, self.config)
        self.config, self.problems, self.proposed = config, (), tuple(lines)

    def reset(self, config: TuningConfig) -> None:
        """The draft is the component's defaults (``config``): nothing carried or proposed."""
        self.config, self.problems = config, ()
        self.proposed, self.proposal, self.unproposed, self.undone = (), None, None, frozenset()
        self.carried, self.start = False, None
        self.unmatched = False

    def origin(self) -> list[str]:
        """What the set-up says of where the draft comes from: the proposal's lines, then
        what it carries from the last log."""
        lines = [line for _, line in self.proposed]
        if self.carried and self.unmatched:
            lines.append(f"component {self.config.component} from the last log")
        if self.carried:
            lines += carried(self.config, self.start, {part for part, _ in self.proposed})
        elif self.start is not None:  # a run of this log's: only where the start is from
            lines += [x for x in carried(self.config, self.start) if x.startswith("start:")]
        return lines

    @property
    def log_folder(self) -> Path | None:
        """The folder of the log or manifest opened, or the folder opened."""
        if self.log is None:
            return None
        return self.log if self.log.is_dir() else self.log.parent

    @property
    def export_folder(self) -> Path:
        """Where an export goes by default: where this log's last one went, else beside the
        log (or in the folder) opened, else the working directory, but never into lattune's
        own folders (its clone's top, its sample logs: :mod:`.places`), whose place the home
        directory takes."""
        if self.export_dir is not None:
            return self.export_dir
        return user_folder((self.log_folder, Path.cwd()))

    @property
    def config_file(self) -> Path:
        """Where the set-up saves its config by default: ``lattune.toml`` in the working
        directory, else beside the log, in a folder not lattune's own as an export is."""
        return user_folder((Path.cwd(), self.log_folder)) / "lattune.toml"

    def edit(
        self, config: TuningConfig | None, problems: tuple[str, ...], folds: int | None = None
    ) -> None:
        """The set-up's fields as they are: a valid draft replaces the last one."""
        self.problems = problems
        if config is not None and not problems:
            self.config, self.folds = config, folds

    def choose_import(self, settings: ImportSettings) -> None:
        """How ROS 2 bags are imported (the bag screen's choice), kept in the config."""
        self.config = dataclasses.replace(self.config, import_settings=settings)

    def request(self) -> RunRequest:
        """The next run, or ValueError saying what stops it."""
        if not self.drives:
            raise ValueError("no drive log is open")
        if self.problems:
            raise ValueError(self.problems[0])
        return RunRequest(self.campaign, self.config, self.folds)

    def next_number(self) -> int:
        return max((run.number for run in self.runs), default=0) + 1

    def add_run(self, record: RunRecord, result: TuningResult) -> None:
        """A finished run, kept, and its result not exported yet."""
        self.runs.append(record)
        self._unexported.append(result)

    @property
    def unexported(self) -> int:
        """The runs of this app session whose result was never exported."""
        return len(self._unexported)

    def exported(self, path: Path, result: TuningResult, fmt: str) -> None:
        """``result`` was written to ``path`` in format ``fmt``: it no longer counts as
        unexported, and the next export starts in that folder and format."""
        self.export_dir = path.expanduser().absolute().parent
        self.export_format = fmt
        self._unexported = [r for r in self._unexported if r is not result]

    def start_from(self, record: RunRecord) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The draft starts where the run ended: at its tuned parameters (per knot, with the
        run's speed knots, when it was scheduled; its tuned dead time and lag), within the
        run's bounds, with its held set and its tuner and tuner options. A run of another
        component brings that component's settings too; how the log is read, where the runs
        are computed and the iteration cap stay the draft's.

        Returns what was taken, in words, and the parameters left at their old start because
        the run's value is not a start its bounds allow. A run whose settings this version
        cannot read gives its weights alone, within the draft's bounds.
        """
        draft = self.config
        try:
            model = record.tuning_config()
        except LattuneError:
            model, taken = None, ("its tuned weights (its settings cannot be read)",)
        if model is None:
            base = draft
        elif model.component == draft.component:
            base = dataclasses.replace(
                draft,
                bounds=model.bounds,
                held=model.held,
                tuner=model.tuner,
                tuner_options=model.tuner_options,
            )
            taken = ("its tuned weights", "bounds and held weights", f"tuner {model.tuner}")
        else:
            base = dataclasses.replace(
                model,
                import_settings=draft.import_settings,
                dask=draft.dask,
                max_iter=draft.max_iter,
            )
            taken = (f"its component {model.component} with all its settings",)
        bounds = base.bounds
        schedule = base.schedule if model is None else model.schedule
        plant = base.plant if model is None else model.plant
        tuned = dict(zip(record.names, record.weights, strict=True))
        knots = [f"@{v:g}" for v in schedule.speeds] or [""]
        outside: list[str] = []
        starts: dict[str, tuple[float, ...]] = {}
        for i, name in enumerate(bounds.names):
            lo, hi = bounds.p_min[i], bounds.p_max[i]
            values = []
            for knot in knots:
                value = tuned.get(name + knot, tuned.get(name))
                if value is None or not allowed_start(value, lo, hi, bool(bounds.log[i])):
                    outside.append(name + knot)
                    value = float(bounds.p0[i])
                values.append(float(value))
            starts[name] = tuple(values)
        p0 = np.array([starts[n][0] for n in bounds.names])
        plant_values = {n: tuned[n] for n in plant.tuned if n in tuned}
        self.start = run_name(record.log, record.number)
        self.config = dataclasses.replace(
            base,
            bounds=dataclasses.replace(bounds, p0=p0),
            schedule=schedule,
            schedule_start=starts if schedule.speeds else {},
            plant=plant.with_values(plant_values) if plant_values else plant,
        )
        self.problems = ()
        return taken, tuple(outside)


def allowed_start(value: float, lo: float, hi: float, log: bool) -> bool:
    """A start the bounds allow (as :class:`~lattune_core.bounds.WeightBounds` checks it):
    strictly inside them for a parameter searched in log space, on them too otherwise."""
    return lo < value < hi if log else lo <= value <= hi


def single_log(path: Path, drives: Sequence[DriveLog]) -> tuple[CampaignDrive, ...]:
    """One log's segments as a campaign: all for training, one group."""
    return tuple(
        CampaignDrive(drive=d, path=str(path), group=str(path), role="train", segment=j)
        for j, d in enumerate(drives)
    )


def campaign_key(campaign: Sequence[CampaignDrive]) -> str | None:
    """The key of a campaign's run history: its logs' hashes with their roles (and weights),
    in any order; a log listed twice counts twice in J, so it is in the key twice.

    A single log keeps its own SHA-256 (its runs are found whichever way it was opened);
    None when a log has no hash. A log's segments share its hash and count once.
    """
    # one entry per listing of a log (its segments share its hash), with its weight in J
    entries = [(d.drive.sha256, d.role, d.weight) for d in campaign if d.segment == 0]
    if any(sha is None for sha, _, _ in entries):
        return None
    if len(entries) == 1:
        return entries[0][0]
    text = "\n".join(
        sorted(f"{role} {sha}" + ("" if w == 1.0 else f" ×{w!r}") for sha, role, w in entries)
    )
    return hashlib.sha256(text.encode()).hexdigest()

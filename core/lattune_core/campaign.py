"""Campaigns: one weight set tuned on many drives and proved on drives it never saw.

A campaign is a list of drives, each with a group (vehicle, route, day; by
default its log file, so the segments of one log stay together) and a role,
``train`` or ``validation``. The tuning cost is the sum of J over the training
drives, as the paper's J is a sum over samples; every drive's J is also reported
per sample, so drives of different length and noise compare.

- :func:`read_manifest`, :func:`expand_logs`: logs from files, directories (every
  ``.mcap``; a rosbag2 folder, with its ``metadata.yaml``, is one bag; a folder's own
  manifest, :func:`folder_manifest`, is for the caller to prefer) and
  manifests (TOML ``[[drive]]`` tables or CSV with a ``path`` column, optional
  ``group``, ``role`` and ``weight``: J = Σ wᵢ Jᵢ);
- :func:`validation_report`: J at the start and tuned weights on the validation
  drives, and the generalisation gap (validation J per sample over train J per
  sample, both at the tuned weights);
- :func:`fold_splits`, :func:`cross_validate`: group-aware K-fold, each fold tuned
  from the same start, with the spread of the tuned log-weights across folds;
- :func:`read_weights`, :func:`evaluate_weights`: a weight set from a result or
  a ROS 2 parameter file, scored per drive without tuning;
- :func:`run_campaign`: tune, explain, validate and cross-validate, as a
  :class:`CampaignResult`: the one runner of the CLI's ``--batch`` and the app.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import threading
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import yaml

from .bounds import WeightBounds, weights_dict
from .components import get_component
from .cost import Channels, CostScales, channel_shares, weighted, with_cost_scales
from .drive import DriveLog
from .errors import ConfigError
from .evaluate.evaluator import RUNS, Evaluation, Evaluator
from .explain.kpis import KpiReport, drive_reports, worst_drives
from .io.mcap_container import bag_folder_files
from .sim import ClosedLoopRun, Simulation

if TYPE_CHECKING:
    from .problem import TuningProblem
    from .tuning import Callback, TuningResult

Role = Literal["train", "validation"]
ROLES: tuple[Role, ...] = ("train", "validation")
MANIFEST_SUFFIXES = (".toml", ".csv")
FOLDER_MANIFESTS = ("manifest.toml", "manifest.csv")  # a folder's own, read in its place


@dataclass(frozen=True)
class LogEntry:
    """One log of a campaign as named on the command line or in a manifest."""

    path: Path
    group: str | None = None
    role: Role = "train"
    weight: float = 1.0  # J counts this log's drives this many times


@dataclass(frozen=True, eq=False)
class CampaignDrive:
    """One drive (a log, or one segment of it) with its place in the campaign."""

    drive: DriveLog
    path: str
    group: str
    role: Role
    segment: int = 0
    weight: float = 1.0


def _entry(row: dict[str, Any], base: Path, where: str, role: Role) -> LogEntry:
    if not isinstance(row.get("path"), str) or not row["path"]:
        raise ConfigError(f"{where}: every drive needs a path")
    path = Path(row["path"])
    path = path if path.is_absolute() else base / path
    if not path.is_file() and bag_folder_files(path) is None:
        raise ConfigError(f"{where}: names {path}, which does not exist")
    given = row.get("role") or role
    if given not in ROLES:
        raise ConfigError(f"{where}: role {given!r} of {path}: choose train or validation")
    group = row.get("group")
    weight = row.get("weight")
    if weight in (None, ""):
        weight = 1.0
    try:
        weight = float(weight)
    except (TypeError, ValueError):
        weight = float("nan")
    if isinstance(row.get("weight"), bool) or not (np.isfinite(weight) and weight > 0):
        raise ConfigError(f"{where}: weight {row.get('weight')!r} of {path}: a positive number")
    return LogEntry(path, str(group) if group not in (None, "") else None, given, weight)


def read_manifest(path: Path, role: Role = "train") -> list[LogEntry]:
    """The logs a manifest names, relative paths taken from the manifest's directory."""
    base = path.parent
    try:
        if path.suffix.lower() == ".toml":
            with open(path, "rb") as stream:
                rows = tomllib.load(stream).get("drive", [])
            if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
                raise ConfigError(f"{path}: a manifest lists its drives as [[drive]] tables")
        else:
            with open(path, newline="") as stream:
                rows = list(csv.DictReader(stream))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read manifest: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    if not rows:
        raise ConfigError(f"{path}: the manifest names no drives")
    return [_entry(dict(r), base, f"{path} drive {i + 1}", role) for i, r in enumerate(rows)]


def folder_manifest(path: Path) -> Path | None:
    """The manifest a folder of logs carries (:data:`FOLDER_MANIFESTS`, the first found),
    which names its drives with their groups, roles and weights; None for anything else."""
    if not path.is_dir() or bag_folder_files(path) is not None:
        return None
    return next((path / n for n in FOLDER_MANIFESTS if (path / n).is_file()), None)


def expand_logs(paths: Sequence[Path], role: Role = "train") -> list[LogEntry]:
    """Logs from files, directories (every ``.mcap`` in it, sorted) and manifests.

    A folder's Apollo records are not among its logs: ``sample_logs`` holds one beside
    its MCAP logs, and a campaign of that folder took it as one more drive (refused where
    the Apollo extra is not installed); a record is opened or marked on its own."""
    out: list[LogEntry] = []
    for path in paths:
        if bag_folder_files(path) is not None:  # a rosbag2 folder: one bag, however split
            out.append(LogEntry(path, None, role))
        elif path.is_dir():
            found = sorted(path.glob("*.mcap"))
            if not found:
                raise ConfigError(f"{path}: the directory holds no .mcap log")
            out += [LogEntry(p, None, role) for p in found]
        elif path.suffix.lower() in MANIFEST_SUFFIXES:
            out += read_manifest(path, role)
        elif path.is_file():
            out.append(LogEntry(path, None, role))
        else:
            raise ConfigError(f"{path}: no such log")
    return out


def check_entries(entries: Sequence[LogEntry]) -> list[LogEntry]:
    """Refuse a log named twice with different roles; keep repeats, which count again in J
    (listing a drive more often weighs it more, as a ``weight`` does)."""
    roles: dict[Path, Role] = {}
    for entry in entries:
        key = entry.path.resolve()
        if roles.setdefault(key, entry.role) != entry.role:
            raise ConfigError(f"{entry.path}: given both for training and for validation")
    if not any(e.role == "train" for e in entries):
        raise ConfigError("the campaign has no training drive")
    return list(entries)


def load_campaign(
    entries: Sequence[LogEntry], load: Callable[[Path], list[DriveLog]]
) -> list[CampaignDrive]:
    """Every log's segments as campaign drives, in the order given (a repeated log read once),
    each with its log's weight; :func:`costed` makes them what J counts."""
    drives = []
    loaded: dict[Path, list[DriveLog]] = {}
    for entry in check_entries(entries):
        key = entry.path.resolve()
        if key not in loaded:
            loaded[key] = load(entry.path)
        for j, drive in enumerate(loaded[key]):
            drives.append(
                CampaignDrive(
                    drive=drive,
                    path=str(entry.path),
                    group=entry.group or str(entry.path),
                    role=entry.role,
                    segment=j,
                    weight=entry.weight,
                )
            )
    return drives


def costed(
    drives: Sequence[CampaignDrive], cost: CostScales, channels: Channels
) -> list[CampaignDrive]:
    """The campaign's drives as J counts them, for ``--batch`` and the app alike: each
    drive's channels scaled as ``[cost]`` says, and its weight folded into those scales.

    With ``weighting = "time"`` a drive's weight is also scaled by its mean sample interval
    over the campaign's (``drives``, training and validation together), so that J counts
    a drive by its duration, not its samples (a 50 Hz drive otherwise weighs five 10 Hz
    ones).
    """
    drives = list(drives)
    if cost.weighting == "time":
        mean = sum(d.drive.duration_s for d in drives) / sum(d.drive.n_samples for d in drives)
        drives = [
            dataclasses.replace(d, weight=d.weight * d.drive.duration_s / d.drive.n_samples / mean)
            for d in drives
        ]
    scaled = with_cost_scales([d.drive for d in drives], cost, channels)
    return [
        dataclasses.replace(d, drive=weighted(s, d.weight, channels))
        for d, s in zip(drives, scaled, strict=True)
    ]


def _identity(d: CampaignDrive) -> dict[str, Any]:
    """Which drive an entry is about: file, segment, hash, size, group and role."""
    return {
        "path": d.path,
        "segment": d.segment,
        "sha256": d.drive.sha256,
        "samples": d.drive.n_samples,
        "duration_s": d.drive.duration_s,
        "group": d.group,
        "role": d.role,
        "weight": d.weight,
    }


def pooled_kpis(
    pooled: KpiReport, kpis: Sequence[KpiReport], drives: Sequence[CampaignDrive]
) -> dict[str, Any]:
    """The pooled ``kpis`` section, with ``worst_drive``: per KPI the drive where it rose
    most from start to tuned outside the noise (its path, segment and %), or None."""
    worst = {
        name: None if w is None else {**_where(drives[int(w["drive"])]), "percent": w["percent"]}
        for name, w in worst_drives(kpis).items()
    }
    return {**pooled.to_dict(), "worst_drive": worst}


def _where(d: CampaignDrive) -> dict[str, Any]:
    return {"path": d.path, "segment": d.segment}


def drive_entries(
    drives: Sequence[CampaignDrive],
    runs_initial: Sequence[ClosedLoopRun],
    runs_final: Sequence[ClosedLoopRun],
    kpis: Sequence[KpiReport] = (),
) -> list[dict[str, Any]]:
    """The ``drives`` section: one entry per drive with its J at the start and tuned
    weights, and its ``kpis`` (docs/kpis.md) where given."""
    entries = [
        {
            **_identity(d),
            "cost_initial": start.cost,
            "cost_final": tuned.cost,
            "cost_per_sample": tuned.cost / d.drive.n_samples,
            "deviations": tuned.deviations,
        }
        for d, start, tuned in zip(drives, runs_initial, runs_final, strict=True)
    ]
    if kpis:
        for entry, report in zip(entries, kpis, strict=True):
            entry["kpis"] = report.to_dict()
    return entries


def evaluate_on(
    evaluator: Evaluator,
    drives: Sequence[CampaignDrive],
    sim: Simulation | Any,
    backend: str,
    weights: np.ndarray,
) -> list[Evaluation]:
    """Parameter sets (m×P) on ``drives`` through ``evaluator`` (prepared for them here)."""
    evaluator.prepare([d.drive for d in drives], sim, backend)
    return evaluator.evaluate(np.atleast_2d(weights), want=RUNS)


def _per_sample(cost: float, drives: Sequence[CampaignDrive]) -> float:
    return cost / sum(d.drive.n_samples for d in drives)


def validation_report(
    evaluator: Evaluator,
    train: Sequence[CampaignDrive],
    validation: Sequence[CampaignDrive],
    sim: Simulation | Any,
    backend: str,
    start: np.ndarray,
    tuned: np.ndarray,
    train_cost_final: float,
) -> dict[str, Any]:
    """J of the start and tuned weights on the validation drives, and the generalisation gap.

    The gap compares the validation with the training at the tuned weights, so it
    reads fine when both got worse; ``change`` compares the validation with its own
    start, and ``warning`` says so when the tuned weights do worse there than the start.
    """
    at_start, at_tuned = evaluate_on(evaluator, validation, sim, backend, [start, tuned])
    simulation = Simulation.of(sim)
    kpis, pooled = drive_reports(
        [d.drive for d in validation],
        at_start.runs,
        at_tuned.runs,
        simulation.component,
        settings=simulation.planner,
    )
    val_per_sample = _per_sample(at_tuned.cost, validation)
    train_per_sample = _per_sample(train_cost_final, train)
    change = at_tuned.cost / at_start.cost - 1.0 if at_start.cost > 0 else float("nan")
    report: dict[str, Any] = {
        "cost_initial": at_start.cost,
        "cost_final": at_tuned.cost,
        "change": change,
        "cost_per_sample_final": val_per_sample,
        "train_cost_per_sample_final": train_per_sample,
        "gap": val_per_sample / train_per_sample if train_per_sample > 0 else float("inf"),
        "kpis": pooled_kpis(pooled, kpis, validation),
        "drives": drive_entries(validation, at_start.runs, at_tuned.runs, kpis),
    }
    if not at_tuned.cost <= at_start.cost:
        report["warning"] = validation_warning(at_start.cost, at_tuned.cost)
    return report


def validation_warning(cost_initial: float, cost_final: float) -> str:
    """The sentence for tuned weights that do worse on the validation drives than the start."""
    times = cost_final / cost_initial if cost_initial > 0 else float("inf")
    return (
        f"the tuned weights do worse than the start on the validation drives: J "
        f"{cost_initial:.4g} → {cost_final:.4g} ({times:.3g}× the start); they fit the "
        "training drives without carrying over: keep the start, or tune on more varied drives"
    )


def fold_splits(
    groups: Sequence[str], samples: Sequence[int], k: int, seed: int
) -> list[list[int]]:
    """K folds of drive indices, whole groups each, for validation in turn.

    Groups are shuffled with ``seed`` and placed in that order into the fold with
    the fewest samples so far, so folds stay near balanced in samples, differ
    between seeds and are the same for the same seed.
    """
    names = list(dict.fromkeys(groups))
    if k < 2:
        raise ConfigError(f"--folds needs K ≥ 2, got {k}")
    if k > len(names):
        raise ConfigError(
            f"--folds {k}: the training drives form only {len(names)} group(s); "
            "a fold needs at least one whole group"
        )
    size = {g: sum(n for gg, n in zip(groups, samples, strict=True) if gg == g) for g in names}
    order = [names[i] for i in np.random.default_rng(seed).permutation(len(names))]
    load = [0] * k
    member: dict[str, int] = {}
    for g in order:
        fold = int(np.argmin(load))
        member[g] = fold
        load[fold] += size[g]
    return [[i for i, g in enumerate(groups) if member[g] == f] for f in range(k)]


def log_weight_spread(weights: Sequence[np.ndarray], names: tuple[str, ...]) -> dict[str, Any]:
    """How far the folds' tuned weights scatter: per parameter, std and range of log₁₀ w."""
    logs = np.log10(np.array(weights))
    return {
        "std_log10": weights_dict(logs.std(axis=0), names),
        "range_log10": weights_dict(logs.max(axis=0) - logs.min(axis=0), names),
    }


@dataclass(frozen=True)
class FoldOutcome:
    """What :func:`cross_validate` needs from tuning one fold."""

    weights: np.ndarray
    cost_initial: float
    cost_final: float


def cross_validate(
    train: Sequence[CampaignDrive],
    k: int,
    seed: int,
    tune_on: Callable[[Sequence[CampaignDrive]], FoldOutcome],
    evaluator: Evaluator,
    sim: Simulation | Any,
    backend: str,
    start: np.ndarray,
) -> dict[str, Any]:
    """Tune on K−1 folds, validate on the one left out, for each fold; the ``folds`` section."""
    splits = fold_splits([d.group for d in train], [d.drive.n_samples for d in train], k, seed)
    folds, tuned = [], []
    for f, held_out in enumerate(splits):
        fit = [d for i, d in enumerate(train) if i not in held_out]
        val = [train[i] for i in held_out]
        outcome = tune_on(fit)
        tuned.append(outcome.weights)
        report = validation_report(
            evaluator, fit, val, sim, backend, start, outcome.weights, outcome.cost_final
        )
        folds.append(
            {
                "fold": f + 1,
                "train": sorted({d.path for d in fit}),
                "validation": sorted({d.path for d in val}),
                "groups_validation": sorted({d.group for d in val}),
                "weights": weights_dict(outcome.weights, Simulation.of(sim).parameter_names),
                "train_cost_initial": outcome.cost_initial,
                "train_cost_final": outcome.cost_final,
                "validation_cost_initial": report["cost_initial"],
                "validation_cost_final": report["cost_final"],
                "gap": report["gap"],
            }
        )
    spread = log_weight_spread(tuned, Simulation.of(sim).parameter_names)
    return {"k": k, "seed": seed, "folds": folds, "spread": spread}


def read_weights(path: Path, bounds: WeightBounds, component: str) -> np.ndarray:
    """The parameters θ named by ``bounds`` of a ``.json`` result (its ``weights``), a ROS 2
    ``.yaml`` file (a scheduled weight as an array over its ``schedule_speeds``), a config
    ``.toml`` (its start values, scheduled or not) or the component's own parameter file.

    Each value must be finite and within what the bounds allow: above 0 where the
    parameter is searched in log space, at or above its lower bound otherwise.
    """
    names = bounds.names
    suffix = path.suffix.lower()
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"--evaluate {path}: cannot read: {exc.strerror or exc}") from None
    if suffix == ".toml":
        from .config import load_config  # the config module builds on this one

        given = load_config(path).parameter_bounds()
        if given.names != names:
            raise ConfigError(
                f"--evaluate {path}: its parameters {list(given.names)} are not this run's"
                f" {list(names)}"
            )
        return given.p0
    fmt = get_component(component).file_format()
    try:
        if suffix == ".json":
            doc = json.loads(text)
            table = doc.get("weights") if isinstance(doc, dict) else None
        elif fmt is not None and path.name.lower().endswith(tuple(fmt.suffixes)):
            table = fmt.read(path)[1]
        elif suffix in (".yaml", ".yml"):
            doc = yaml.safe_load(text)
            nodes = list(doc.values()) if isinstance(doc, dict) else []
            params = (
                nodes[0].get("ros__parameters") if nodes and isinstance(nodes[0], dict) else None
            )
            table = _per_knot(params)
        else:
            own = f", a {'/'.join(fmt.suffixes)} file" if fmt is not None else ""
            raise ConfigError(
                f"--evaluate {path}: give a .json result, a .yaml parameter file{own} "
                "or a .toml config"
            )
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"--evaluate {path}: cannot parse: {exc}") from None
    if not isinstance(table, dict):
        raise ConfigError(f"--evaluate {path}: no weights found")
    missing = [n for n in names if n not in table]
    if missing:
        raise ConfigError(f"--evaluate {path}: missing weight(s) {', '.join(missing)}")
    values = []
    for name, lower, log in zip(names, bounds.p_min, bounds.log, strict=True):
        value = table[name]
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok or not np.isfinite(value):
            raise ConfigError(f"--evaluate {path}: {name} = {value!r} is not a finite number")
        if (log and value <= 0) or (not log and value < lower):
            floor = "above 0" if log else f"at least its lower bound {lower:g}"
            raise ConfigError(f"--evaluate {path}: {name} = {value!r}: it must be {floor}")
        values.append(float(value))
    return np.array(values)


def _per_knot(params: Any) -> Any:
    """A ROS 2 parameter table with its scheduled weights (arrays over ``schedule_speeds``)
    spread into ``w@v`` entries, as θ names them; other tables unchanged."""
    if not isinstance(params, dict) or "schedule_speeds" not in params:
        return params
    speeds = params["schedule_speeds"]
    out = {k: v for k, v in params.items() if not isinstance(v, list)}
    for key, values in params.items():
        if isinstance(values, list) and key != "schedule_speeds":
            if len(values) != len(speeds):
                raise ConfigError(f"{key}: {len(values)} values for {len(speeds)} schedule_speeds")
            out |= {f"{key}@{float(v):g}": x for v, x in zip(speeds, values, strict=True)}
    return out


def evaluate_weights(
    evaluator: Evaluator,
    drives: Sequence[CampaignDrive],
    sim: Simulation | Any,
    backend: str,
    weights: np.ndarray,
) -> dict[str, Any]:
    """The cost and deviations of one weight set per drive, and their sums (no tuning)."""
    (evaluation,) = evaluate_on(evaluator, drives, sim, backend, weights)
    entries = [
        {
            **_identity(d),
            "cost": run.cost,
            "cost_per_sample": run.cost / d.drive.n_samples,
            "deviations": run.deviations,
            "failure": run.failure,
        }
        for d, run in zip(drives, evaluation.runs, strict=True)
    ]
    names = Simulation.of(sim).parameter_names
    return {"weights": weights_dict(weights, names), "cost": evaluation.cost, "drives": entries}


EXPLAINING = "iterations done; explaining the result (which weights the drives determine) …"


def validating(n: int) -> str:
    """The stage while the validation drives are scored."""
    return f"scoring the {n} validation drive(s) with the tuned weights …"


def folding(fold: int, k: int, fit: int, train: int) -> str:
    """The stage while fold ``fold`` of ``k`` is tuned."""
    return f"cross-validation: fold {fold} of {k}, tuning on {fit} of {train} drives …"


@dataclass(frozen=True, eq=False)
class CampaignResult:
    """A campaign's tuning and what was learnt around it: the result document's keys."""

    result: TuningResult
    drives: list[dict[str, Any]]  # train then validation drives, J at start and tuned weights
    cost_channels: dict[str, Any]
    validation: dict[str, Any] | None = None
    folds: dict[str, Any] | None = None
    kpis: dict[str, Any] | None = None  # pooled over the training drives (docs/kpis.md)

    @property
    def sections(self) -> dict[str, Any]:
        """The campaign's keys of the result document, as :func:`~.export.result_document`
        takes them."""
        sections: dict[str, Any] = {}
        if self.folds is not None:
            sections["folds"] = self.folds
        if self.validation is not None:
            sections["validation"] = self.validation
        sections["drives"] = self.drives
        sections["cost_channels"] = self.cost_channels
        if self.kpis is not None:
            sections["kpis"] = self.kpis
        if "starts" in self.result.extra:
            sections["starts"] = self.result.extra["starts"]
        for key in ("limits", "objective"):  # docs/kpis.md
            if key in self.result.extra:
                sections[key] = self.result.extra[key]
        return sections


def cost_channels(
    result: TuningResult, drives: Sequence[DriveLog], channels: Channels
) -> dict[str, Any]:
    """Each channel's share of J at the start and tuned weights, and the scales it was taken at."""
    ones = (1.0,) * len(channels)

    def shares(runs: Sequence[ClosedLoopRun]) -> dict[str, float]:
        pairs = [(r.states, d) for r, d in zip(runs, drives, strict=True)]
        return channel_shares(pairs, channels)

    return {
        "scales": [list(d.cost_scale or ones) for d in drives],
        "share_initial": shares(result.runs_initial),
        "share_final": shares(result.runs_final),
    }


def run_campaign(
    train: Sequence[CampaignDrive],
    validation: Sequence[CampaignDrive],
    problem: TuningProblem,
    method: str,
    options: Any,
    evaluator: Evaluator,
    *,
    stop: threading.Event,
    max_iter: int | None = None,
    starts: int = 0,
    folds: int | None = None,
    seed: int = 0,
    progress: Callback | None = None,
    fold_progress: Callback | None = None,
    stage: Callable[[str], None] | None = None,
    on_start: Callable[[Sequence[ClosedLoopRun]], None] | None = None,
    best_runs: bool = False,
) -> CampaignResult:
    """Tune ``problem`` (the ``train`` drives) with ``method``, explain the result, score the
    ``validation`` drives and, with ``folds`` = K, cross-validate: what ``--batch`` and the
    app's run screen both do.

    ``progress`` gets the tuning's iterations, ``fold_progress`` those of each fold,
    ``stage`` a sentence when the run goes on to the next step, ``on_start`` the start
    weights' runs as soon as they are known. After a stop (``stop`` set) or a lost
    cluster the folds are left out, as there is nothing (or no time) to tune them on;
    after a lost cluster the validation too.
    """
    from . import tuning  # the tuners and their diagnosis: imported when a campaign runs

    say = stage or (lambda _text: None)
    result = tuning.tune(
        problem,
        method,
        options,
        callback=progress,
        stop=stop,
        max_iter=max_iter,
        evaluator=evaluator,
        starts=starts,
        seed=seed,
        explain=False,  # explained below, saying so: it takes seconds of closed-loop runs
        best_runs=best_runs,
        on_start=on_start,
    )
    lost = "cluster_lost" in result.extra
    if not lost:
        say(EXPLAINING)
        result = tuning.explain(result, problem, evaluator, stop)
    kpis, pooled = drive_reports(
        problem.drives,
        result.runs_initial,
        result.runs_final,
        problem.simulation.component,
        settings=problem.simulation.planner,
    )
    entries = drive_entries(train, result.runs_initial, result.runs_final, kpis)
    report = None
    if validation and not lost:
        say(validating(len(validation)))
        report = validation_report(
            evaluator, train, validation, problem.simulation, problem.backend,
            result.initial_weights, result.weights, result.cost_final,
        )  # fmt: skip
        entries += report.pop("drives")
    cross = None
    if folds is not None and not lost and not stop.is_set():

        def tune_on(fit: Sequence[CampaignDrive]) -> FoldOutcome:
            say(folding(len(tuned_folds) + 1, folds, len(fit), len(train)))
            fold = tuning.tune(
                dataclasses.replace(problem, drives=tuple(d.drive for d in fit)),
                method, options, callback=fold_progress, stop=stop, max_iter=max_iter,
                evaluator=evaluator, starts=starts, seed=seed, explain=False,
            )  # fmt: skip
            tuned_folds.append(fold)
            return FoldOutcome(fold.weights, fold.cost_initial, fold.cost_final)

        tuned_folds: list[TuningResult] = []
        cross = cross_validate(
            train, folds, seed, tune_on, evaluator, problem.simulation, problem.backend,
            problem.bounds.p0,
        )  # fmt: skip
        if stop.is_set():  # stopped during the folds: some were cut short, none is kept
            cross = None
    channels = cost_channels(result, problem.drives, problem.simulation.channels)
    return CampaignResult(
        result, entries, channels, report, cross, pooled_kpis(pooled, kpis, train)
    )

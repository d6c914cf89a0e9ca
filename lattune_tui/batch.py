"""Headless tuning: ``lattune-tui --batch LOG…``. Imports the engine and rich, never Textual.

Several logs form a campaign (see :mod:`lattune_core.campaign`): the tuner
minimises the sum of J over the training drives; ``--validate`` drives are
scored at the start and tuned weights, ``--folds K`` cross-validates, and
``--evaluate WEIGHTS`` scores a weight set per drive without tuning.

Progress goes to stderr (a rich live line on a terminal, plain throttled lines
otherwise); the paper-style tables go to stdout, then the diagnosis's warnings and
explanations (:mod:`lattune_core.explain.diagnosis`); the result file is written
atomically. The first Ctrl-C asks the tuner to stop and keeps the best weights
(exit 130); a second one exits at once.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import textwrap
import threading
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

from rich.console import Console
from rich.live import Live
from rich.measure import Measurement
from rich.table import Table
from rich.text import Text

from lattune_core import DriveLog, TuningProblem
from lattune_core.campaign import (
    CampaignDrive,
    costed,
    evaluate_weights,
    expand_logs,
    fold_splits,
    folder_manifest,
    load_campaign,
    read_weights,
    run_campaign,
)
from lattune_core.components import get_component
from lattune_core.components.propose import matching
from lattune_core.config import TuningConfig
from lattune_core.errors import LattuneError, LattuneWarning
from lattune_core.evaluate.compute import ClusterLost, dask_evaluator
from lattune_core.evaluate.evaluator import Evaluator, make_evaluator
from lattune_core.export import result_document, write_document, write_result
from lattune_core.io import load, write_drive_log
from lattune_core.tuning import IterationInfo, Status, TuningResult
from lattune_core.words import plural

from .exits import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, BatchError
from .kpi_table import kpi_table, limit_line

DROPPABLE = ("group", "samples", "role")  # what the drives table can do without, first first


@dataclass
class _Progress:
    """Reports iterations on stderr: one live line on a terminal (rich's Live, redrawn a
    few times a second, erased at the end: the summary line takes its place), plain lines
    at most every ``interval_s`` otherwise (pipes, CI). Used as a context manager around
    the run, which starts and ends the live line."""

    console: Console
    interval_s: float = 0.5
    _last: float = 0.0
    _live: Live | None = None

    def __enter__(self) -> _Progress:
        if self.console.is_terminal:
            self._live = Live(Text(""), console=self.console, refresh_per_second=4, transient=True)
            self._live.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None

    def __call__(self, info: IterationInfo) -> None:
        line = (
            f"iteration {info.iteration}  cost {info.cost:.6g}  best {info.best_cost:.6g}  "
            f"evaluations {info.evaluations}  {info.elapsed_s:.1f} s"
        )
        if info.progress is not None:
            line += f"  {100 * info.progress:.0f} %"
        if self._live is not None:
            self._live.update(Text(line, style="dim"))
            return
        now = time.monotonic()
        if now - self._last < self.interval_s:
            return
        self._last = now
        print(line, file=self.console.file, flush=True)


def wrap_prose(text: str, width: int) -> list[str]:
    """``text`` wrapped at word boundaries into ``width`` columns, the lines after the first
    indented: never inside a number, nor between a number and its ``%``."""
    kept = text.replace(" %", "\u00a0%")  # textwrap splits at ASCII whitespace only
    lines = textwrap.wrap(
        kept, width, subsequent_indent="  ", break_long_words=False, break_on_hyphens=False
    )
    return [line.replace("\u00a0", " ") for line in lines] or [""]


def prose(console: Console, text: str) -> None:
    """One sentence of the output: wrapped to the terminal's width on a terminal; whole,
    one line, when piped, so that a pipeline can grep it."""
    lines = wrap_prose(text, console.width) if console.is_terminal else [text]
    for line in lines:
        console.print(line, markup=False, highlight=False, emoji=False, soft_wrap=True)


def stderr_console() -> Console:
    """Rich on a terminal; whole lines when piped, so a pipeline can grep them.

    Rich wraps at 80 columns when it cannot ask a terminal, which split messages with
    long paths across lines in CI logs.
    """
    return Console(stderr=True, highlight=False, soft_wrap=not sys.stderr.isatty())


def check_output_path(out: Path, force: bool, component: str | None = None) -> None:
    """Refuse before tuning what would fail after it: no FILE on bad input. ``component``'s
    own parameter file (by its suffixes) is a file it may write too."""
    from lattune_core.components import get_component

    own = get_component(component).takes_file(out.name.lower()) if component else False
    if out.suffix.lower() not in (".json", ".yaml", ".yml") and not own:
        raise BatchError(f"--out {out}: choose a .json (result) or .yaml (ROS 2 parameters) file")
    check_writable(out, force)


def check_writable(out: Path, force: bool) -> None:
    """``out`` may be written: new (or ``force``), in a directory that exists and is writable."""
    if out.exists() and not force:
        raise BatchError(f"--out {out}: exists already; pass --force to overwrite it")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise BatchError(f"--out {out}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise BatchError(f"--out {out}: directory {parent} is not writable")


def results_table(result: TuningResult) -> Table:
    """The paper's Tables I and II: start vs tuned weights, squared deviations, cost."""
    table = Table(title=f"lattune · {result.method}", show_edge=False)
    table.add_column("")
    table.add_column("start", justify="right")
    table.add_column("tuned", justify="right")
    for i, name in enumerate(result.names):
        table.add_row(name, f"{result.initial_weights[i]:.6g}", f"{result.weights[i]:.6g}")
    table.add_section()
    for key, label in (("d", "Σ Δd²"), ("theta", "Σ Δθ²"), ("kappa", "Σ Δκ²")):
        table.add_row(
            label, f"{result.deviations_initial[key]:.6g}", f"{result.deviations_final[key]:.6g}"
        )
    table.add_row("cost J", f"{result.cost_initial:.6g}", f"{result.cost_final:.6g}")
    return table


def _install_interrupt(stop: threading.Event, console: Console) -> None:
    def handler(_sig: int, _frame: FrameType | None) -> None:
        if stop.is_set():
            os._exit(EXIT_INTERRUPTED)
        stop.set()
        console.print("interrupted: stopping with the best weights so far (Ctrl-C again: quit now)")

    signal.signal(signal.SIGINT, handler)


def keep_numbers_whole(table: Table, width: int, droppable: Sequence[str] = ()) -> list[str]:
    """Fit ``table`` into ``width`` columns without cutting a number.

    Rich shrinks a column that does not fit to ``0.08806…``; here the right-aligned
    (number) columns keep their full width, the columns named in ``droppable`` (least
    needed first) are left out while the table is too wide, and only then do the text
    columns wrap. Returns the names of the columns left out.
    """
    for column in table.columns:
        column.no_wrap = True
        if column.justify == "right":
            cells = [str(c) for c in column.cells]
            column.min_width = max(len(str(column.header)), *map(len, cells), 1)
    console = Console(width=10 * width)  # rich's measure never says more than its width

    def too_wide() -> bool:
        return Measurement.get(console, console.options, table).maximum > width

    dropped: list[str] = []
    for name in droppable:
        if not too_wide():
            break
        (column,) = [c for c in table.columns if c.header == name]
        table.columns.remove(column)
        dropped.append(name)
    for column in table.columns:
        if column.justify != "right":
            column.no_wrap = False
            column.overflow = "fold"
    return dropped


def print_fitted(console: Console, table: Table, droppable: Sequence[str] = ()) -> None:
    """``table`` on ``console`` with every number whole, saying which columns were left out."""
    dropped = keep_numbers_whole(table, console.width, droppable)
    console.print(table)
    if dropped:
        console.print(
            f"(left out at {console.width} columns: {', '.join(dropped)}; "
            "--format json has everything)",
            highlight=False,
        )


def drives_table(entries: list[dict], title: str, costs: dict[str, str]) -> Table:
    """One row per drive: log (and segment), role, group, samples, its J (``costs``: column
    label -> entry key) and J per sample at the last of them."""
    table = Table(title=title, show_edge=False)
    names = [
        Path(e["path"]).name + (f" #{e['segment'] + 1}" if e["segment"] else "") for e in entries
    ]
    table.add_column("drive", no_wrap=True, min_width=max(len(n) for n in names))
    for name in ("role", "group", "samples", *costs, "J/sample"):
        table.add_column(name, justify="left" if name in ("role", "group") else "right")
    for name, e in zip(names, entries, strict=True):
        group = "" if e["group"] == e["path"] else e["group"]
        values = [f"{e[key]:.6g}" for key in costs.values()]
        table.add_row(
            name, e["role"], group, str(e["samples"]), *values, f"{e['cost_per_sample']:.4g}"
        )
    return table


def folds_table(folds: dict) -> Table:
    table = Table(
        title=f"{folds['k']}-fold cross-validation (seed {folds['seed']})", show_edge=False
    )
    for name in ("fold", "validation", "train J", "validation J", "gap"):
        table.add_column(name, justify="left" if name == "validation" else "right")
    for f in folds["folds"]:
        table.add_row(
            str(f["fold"]),
            ", ".join(Path(p).name for p in f["validation"]),
            f"{f['train_cost_final']:.6g}",
            f"{f['validation_cost_final']:.6g}",
            f"{f['gap']:.3g}",
        )
    return table


def spread_line(folds: dict) -> str:
    """How far the folds' tuned weights lie apart, in decades per weight."""
    spread = folds["spread"]["range_log10"]
    return "spread of the folds' tuned weights (decades): " + ", ".join(
        f"{name} {value:.2g}" for name, value in spread.items()
    )


def stdout_console() -> Console:
    """Rich on a terminal; when piped, ``$COLUMNS`` wide if set, else 120 columns."""
    columns = os.environ.get("COLUMNS", "")
    return Console(
        width=None if sys.stdout.isatty() else int(columns) if columns.isdigit() else 120
    )


def _load(
    logs: list[Path], validate: list[Path], config: TuningConfig, use_intact: bool
) -> tuple[list[CampaignDrive], list[CampaignDrive]]:
    entries = expand_logs(_manifests(logs), "train") + expand_logs(
        _manifests(validate), "validation"
    )
    drives = load_campaign(
        entries,
        load=lambda path: load(path, settings=config.import_settings, use_intact=use_intact),
    )
    drives = costed(drives, config.cost, get_component(config.component).channels)
    return [d for d in drives if d.role == "train"], [d for d in drives if d.role == "validation"]


def _manifests(paths: Sequence[Path]) -> list[Path]:
    """The paths, each folder that holds a manifest (:func:`folder_manifest`) given as that
    manifest, as when it is opened itself, and said."""
    out = []
    for path in paths:
        manifest = folder_manifest(path)
        if manifest is not None:
            stderr_console().print(
                f"note: {path}: its {manifest.name} names the drives (with their groups, roles "
                "and weights), read instead of every .mcap in the folder",
                markup=False,
            )
        out.append(manifest or path)
    return out


def run_batch(
    logs: list[Path],
    out: Path | None,
    config: TuningConfig,
    *,
    validate: list[Path] | None = None,
    folds: int | None = None,
    seed: int = 0,
    evaluate: Path | None = None,
    starts: int = 0,
    evaluator: str = "threads",
    force: bool = False,
    use_intact: bool = False,
    output_format: str = "table",
    strict_envelope: bool = False,
    chosen_by: Path | None = None,
) -> int:
    """Tune ``config.tuner`` on the campaign of ``logs`` (at most ``config.max_iter``
    iterations; or only score ``evaluate``) and write ``out``; returns the exit code.

    ``output_format`` ``"json"`` prints the result document on stdout instead of tables.
    A drive beyond the planner's bounds is warned about (``strict_envelope``: refused)
    before any tuning, as is a component chosen by its parameter file (``chosen_by``) for
    drives of another component's kind.
    """
    if out is not None:
        check_output_path(out, force, config.component)
    if evaluate is not None and out is not None and out.suffix.lower() != ".json":
        raise BatchError(f"--out {out}: --evaluate writes a .json report")
    try:
        bounds = config.parameter_bounds()
        weights = read_weights(evaluate, bounds, config.component) if evaluate else None
        train, held_out = _load(logs, validate or [], config, use_intact)
        if chosen_by is not None:
            _say_kind(chosen_by, config.component, [d.drive for d in train + held_out])
        problem = config.problem(tuple(d.drive for d in train))
        options = config.options_for(config.tuner)
        outside = config.spec.envelope_warnings([d.drive for d in train + held_out], config.planner)
        if outside and strict_envelope:
            raise BatchError(f"{outside[0]} (refused: --strict-envelope)")
        for text in outside:
            stderr_console().print(f"warning: {text}", markup=False)
        if folds is not None:  # refuse a bad K before any tuning
            fold_splits([d.group for d in train], [d.drive.n_samples for d in train], folds, seed)
        pool = _evaluator(config, evaluator)
    except (LattuneError, ValueError) as exc:
        raise BatchError(str(exc)) from None
    with pool:
        try:
            as_json = output_format == "json"
            if weights is not None:
                return _evaluate_only(pool, train + held_out, config, weights, out, force, as_json)
            return _tune_campaign(
                pool, train, held_out, problem, config, options, out, force, folds, seed, starts,
                as_json,
            )  # fmt: skip
        except ClusterLost as exc:
            stderr_console().print(f"lattune-tui: {exc}; nothing was written", markup=False)
            return EXIT_FAILURE


def _say_kind(params: Path, component: str, drives: Sequence[DriveLog]) -> None:
    """One warning line when ``params`` chose ``component`` for drives that are another
    component's kind (a lattune-layout log and an Autoware file: J is Autoware's MPC's on
    the paper planner's drive, which nothing else would say)."""
    kinds = dict(matching(drives))
    if kinds and component not in kinds:
        other, why = next(iter(kinds.items()))
        warnings.warn(
            f"--params {params} is {component}'s parameter file, so {component} is tuned, but "
            f"{why}, {other}'s kind: --component {other} tunes {other}",
            LattuneWarning,
            stacklevel=2,
        )


def _evaluator(config: TuningConfig, name: str) -> Evaluator:
    """The evaluator by name, or on Dask where the config says so (Dask imported only then)."""
    if config.dask is None:
        if name == "dask":
            raise BatchError("--evaluator dask needs --dask ADDRESS (or local:N)")
        return make_evaluator(name)
    if name not in ("threads", "dask"):
        raise BatchError(f"--dask {config.dask} evaluates on Dask, not with --evaluator {name}")
    err = stderr_console()
    err.print(f"Dask: connecting to {config.dask} …", markup=False)
    evaluator = dask_evaluator(config.dask)
    info = evaluator.describe()
    # the workers warm up the component's kernels when the drives are registered, so the
    # warm-up is known only where a cluster is joined that did it for an earlier run
    warm = "" if info["warm_up_s"] is None else f"; warm-up {info['warm_up_s']:.1f} s"
    err.print(
        f"Dask: {info['workers']} workers, {info['threads']} threads at {info['address']}{warm}",
        markup=False,
    )
    return evaluator


def _evaluate_only(
    pool: Evaluator,
    drives: list[CampaignDrive],
    config: TuningConfig,
    weights,
    out: Path | None,
    force: bool,
    as_json: bool,
) -> int:
    report = evaluate_weights(pool, drives, config.simulation(), config.backend, weights)
    document = {"evaluate": report, "config": config.to_dict()}
    if as_json:
        print(json.dumps(document, indent=1, default=float))
    else:
        table = drives_table(report["drives"], "lattune · evaluate", {"J": "cost"})
        print_fitted(stdout_console(), table, DROPPABLE)
        print(f"cost J (sum over {plural(len(drives), 'drive')}): {report['cost']:.6g}")
    if out is not None:
        write_document(out, document, force=force)
        stderr_console().print(f"wrote {out}", markup=False)
    return EXIT_OK


def _tune_campaign(
    pool: Evaluator,
    train: list[CampaignDrive],
    held_out: list[CampaignDrive],
    problem: TuningProblem,
    config: TuningConfig,
    options,
    out: Path | None,
    force: bool,
    folds: int | None,
    seed: int,
    starts: int,
    as_json: bool,
) -> int:
    err = stderr_console()
    drives = problem.drives
    for note in dict.fromkeys(note for drive in drives for note in drive.notes):
        err.print(f"note: {note}", markup=False)
    stop = threading.Event()
    _install_interrupt(stop, err)
    logs = sorted({d.path for d in train})
    kind = "segments" if len(logs) == 1 else "drives"  # one log split, or many logs
    parts = f" in {len(drives)} {kind}" if len(drives) > 1 else ""
    err.print(
        f"tuning {', '.join(logs)} ({problem.n_samples} samples, "
        f"{sum(d.duration_s for d in drives):.1f} s{parts}) with "
        f"{config.tuner} on the {config.backend} backend",
        markup=False,
    )
    try:
        with _Progress(err) as progress:
            campaign = run_campaign(
                train, held_out, problem, config.tuner, options, pool,
                stop=stop, max_iter=config.max_iter, starts=starts, folds=folds, seed=seed,
                progress=progress, fold_progress=progress,
                stage=lambda text: err.print(text, markup=False),
            )  # fmt: skip
    except ClusterLost:
        raise
    except LattuneError as exc:
        raise BatchError(str(exc)) from None
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    result, sections, entries = campaign.result, campaign.sections, campaign.drives
    if folds is not None and campaign.folds is None:
        err.print("cross-validation left out: the run was stopped", markup=False)
    for note in dict.fromkeys(n for run_ in result.runs_final for n in run_.notes):
        err.print(f"note: {note}", markup=False)
    if as_json:
        document = result_document(result, drives, config, sections)
        print(json.dumps(document, indent=1))
    else:
        _print_tables(
            stdout_console(), result, entries, sections, held_out, campaign.folds is not None
        )
    if out is not None:
        write_result(out, result, drives, config, force=force, sections=sections)
    err.print(
        f"{result.message.rstrip('.')}; {plural(result.nit, 'iteration')}, "
        f"{plural(result.nfev, 'closed-loop run')}, "
        f"{result.wall_s:.1f} s; cost {result.cost_initial:.6g} → {result.cost_final:.6g} "
        f"({100 * result.improvement:.1f} % lower)" + (f"; wrote {out}" if out else "")
    )
    if "cluster_lost" in result.extra or result.status == Status.LIMITS:
        return EXIT_FAILURE  # a broken limit is never a success
    return EXIT_INTERRUPTED if result.interrupted else EXIT_OK


def _print_tables(
    console: Console,
    result: TuningResult,
    entries: list[dict],
    sections: dict,
    held_out: list,
    folds: bool,
) -> None:
    """The tables, the validation and the diagnosis in words, on ``console`` (stdout)."""
    print_fitted(console, results_table(result))
    prose(console, shares_line(sections["cost_channels"]))
    if "kpis" in sections:
        print_fitted(console, kpi_table(sections["kpis"]))
    worst = {k: w for k, w in sections.get("kpis", {}).get("worst_drive", {}).items() if w}
    if len(entries) > 1 and worst:
        said = ", ".join(
            f"{k} on {Path(w['path']).name} ({w['percent']:+.1f} %)" for k, w in worst.items()
        )
        prose(console, f"worst drive per KPI that rose beyond its noise: {said}")
    for name, entry in sections.get("limits", {}).items():
        prose(console, limit_line(name, entry))
    if "objective" in sections:
        graded = sections["objective"]
        prose(
            console,
            f"objective kpi ({', '.join(f'{k} {w:g}' for k, w in graded['weights'].items())}): "
            f"{graded['initial']:.6g} → {graded['final']:.6g}",
        )
    if len(entries) > 1:
        costs = {"J start": "cost_initial", "J tuned": "cost_final"}
        print_fitted(console, drives_table(entries, "drives", costs), DROPPABLE)
    if held_out:
        v = sections["validation"]
        prose(  # one whole line when piped, as the warnings: a pipeline greps it
            console,
            f"validation J {v['cost_initial']:.6g} → {v['cost_final']:.6g} "
            f"({100 * v['change']:+.1f} % against its start); generalisation gap "
            f"(validation J/sample over train J/sample) {v['gap']:.3g}",
        )
    if folds:
        print_fitted(console, folds_table(sections["folds"]))
        prose(console, spread_line(sections["folds"]))
    if held_out and "warning" in sections["validation"]:
        prose(console, f"warning: {sections['validation']['warning']}")
    if "gradients" in result.extra:  # a backend without sensitivities: said, never implied
        prose(console, f"gradients: {result.extra['gradients']}")
    if result.diagnosis is None:
        prose(console, result.no_diagnosis or "")
        return
    for text in result.diagnosis.warnings:
        prose(console, f"warning: {text}")
    for text in result.diagnosis.explanations:
        prose(console, text)


def shares_line(channels: dict) -> str:
    """ "share of J: d 99.96 % → 99.9 %, …", the channels' weight in the cost."""
    parts = [
        f"{name} {100 * channels['share_initial'][name]:.3g} % → "
        f"{100 * channels['share_final'][name]:.3g} %"
        for name in channels["share_initial"]
    ]
    return "share of J (start → tuned): " + ", ".join(parts)


def run_convert(
    bag: Path, out: Path, config: TuningConfig, *, force: bool = False, use_intact: bool = False
) -> int:
    """Write the drive imported from ``bag`` to ``out`` in the lattune layout; the exit code.

    The drive is written whole (a later load splits it by the same rules), with the
    import's provenance in its metadata.
    """
    if out.suffix.lower() != ".mcap":
        raise BatchError(f"--out {out}: a converted drive is a lattune log: choose a .mcap file")
    check_writable(out, force)
    from lattune_core.io.ros2 import import_drive  # rosbags and SciPy: loaded for a bag only

    try:
        drive = import_drive(bag, config.import_settings, use_intact=use_intact)
        write_drive_log(out, drive)
    except LattuneError as exc:
        raise BatchError(str(exc)) from None
    err = stderr_console()
    for note in drive.notes:
        err.print(f"note: {note}", markup=False)
    err.print(
        f"wrote {out}: {drive.n_samples} samples, {drive.duration_s:.1f} s, reference "
        f"{drive.references[0].length:.1f} m",
        markup=False,
    )
    return EXIT_OK

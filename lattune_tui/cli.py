"""The ``lattune-tui`` command: open the app, tune headless with ``--batch``, or ``--convert``.

``lattune-tui [LOG]`` opens the Textual app; ``lattune-tui --batch LOG --out FILE``
tunes without it and never imports Textual, so it runs in a pipeline or over a
plain SSH session. ``--batch`` may be repeated, and takes directories and
manifests: a campaign (``--validate``, ``--folds``, ``--evaluate``, ``--starts``).
A LOG may be a lattune-layout log or a ROS 2 bag (``--pose-topic``,
``--reference-topic``, ``--reference``, ``--rate`` say how a bag is imported);
``lattune-tui --convert BAG --out drive.mcap`` writes a bag's imported drive as a
lattune-layout log. Errors the user can fix are one line on stderr, exit code 2.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from .exits import EXIT_FAILURE, EXIT_USAGE, OUTPUT_FORMATS, BatchError

if TYPE_CHECKING:
    from lattune_core.config import TuningConfig

# The engine is imported where a command needs it, so that --version, --help and a mistyped
# option answer at once (typer alone), and the app's first screen does not wait on it either.

cli = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)


def _check_options(batch: list[Path] | None, max_iter: int | None) -> None:
    """Refuse what the user typed wrongly, naming the option, before anything else happens."""
    for log in batch or ():
        if str(log).startswith("-"):
            raise BatchError(f"--batch needs the drive log: --batch LOG --out FILE (got {log})")
    if max_iter is not None and max_iter < 1:
        raise BatchError(f"--max-iter must be at least 1, got {max_iter}")


def _check_hold(hold: list[str] | None, names: tuple[str, ...]) -> None:
    """Each --hold names a weight of the chosen component (or is 'none' alone)."""
    for name in hold or ():
        weight = name.split("@")[0]  # w_u@15: one knot of a speed schedule
        if weight not in names and not (name == "none" and hold == ["none"]):
            raise BatchError(
                f"--hold {name}: no such weight; choose from {', '.join(names)} "
                "(w@v: one knot of a schedule), or 'none' alone"
            )


def switch_component(data: dict[str, Any], component: str) -> None:
    """The config's data for another component: its weights, held set and settings go, and
    its plant where it was the old component's default (the new one's default comes)."""
    if data.get("component") == component:
        return
    from lattune_core.components import get_component
    from lattune_core.config import plant_table
    from lattune_core.cost import SETTINGS

    old = get_component(data["component"])
    data["component"] = component
    for key in (
        "weights", "held", old.settings_section, "schedule", "params", "params_sha256", "vehicle",
        "vehicle_sha256",
    ):  # fmt: skip
        data.pop(key, None)
    if data.get("plant") == plant_table(old.default_plant):
        data.pop("plant")
    cost = data.get("cost", {})  # its channels' scales go; how J is weighed stays
    data["cost"] = {key: value for key, value in cost.items() if key in SETTINGS}


def file_component(path: Path) -> str | None:
    """The component whose own parameter file ``path`` is named like (``*.param.yaml``:
    not lattune's own ROS 2 YAML), or None."""
    from lattune_core.components import for_file

    owners = for_file(path)
    if len(owners) > 1:
        raise BatchError(f"{path}: the parameter file of {' and '.join(owners)}: --component NAME")
    return owners[0] if owners else None


def _config(
    path: Path | None,
    tuner: str | None,
    backend: str | None,
    hold: list[str] | None,
    max_iter: int | None,
    imports: dict[str, Any],
    dask: str | None,
    component: str | None = None,
    params: Path | None = None,
    limits: list[str] | None = None,
    objective: str | None = None,
    vehicle: Path | None = None,
) -> TuningConfig:
    """The config file (or the defaults) with the command line's choices on top.

    ``params`` (a component's own parameter file) chooses the component that reads it unless
    ``component`` says otherwise, and its values are the start, whatever the config file
    starts from. ``vehicle`` (the car's own file) replaces the car in the settings.
    """
    from lattune_core.components import get_component
    from lattune_core.config import TuningConfig, config_from_dict, load_config

    config = load_config(path) if path is not None else TuningConfig()
    data = config.to_dict()
    if component is not None:
        get_component(component)  # one message for a component that does not exist
        switch_component(data, component)
    if params is not None:
        owner = file_component(params)
        if component is None:
            if owner is None:
                raise BatchError(f"--params {params}: no component reads such a file")
            if path is not None and owner != data["component"]:  # the config file's choice
                from lattune_core.errors import LattuneWarning

                warnings.warn(
                    f"--params {params} is {owner}'s parameter file: tuning {owner}, not "
                    f"{data['component']} as {path} says",
                    LattuneWarning,
                    stacklevel=2,
                )
            switch_component(data, owner)
        elif owner is not None and owner != component:
            raise BatchError(
                f"--params {params}: {owner}'s parameter file, which --component {component} "
                "does not read"
            )
        data["params"] = str(params)
        data.pop("params_sha256", None)
        data.pop(get_component(data["component"]).settings_section, None)  # the file's
        data.get("weights", {}).pop("start", None)
    if vehicle is not None:
        data["vehicle"] = str(vehicle)
        data.pop("vehicle_sha256", None)
    if backend is None and data.get("component") != config.component:
        data.pop("backend", None)  # the new component's default backend
    if tuner is not None:
        data["tuner"] = tuner
    if backend is not None:
        data["backend"] = backend
    if hold is not None:
        data["held"] = [] if hold == ["none"] else hold
    if max_iter is not None:
        data["max_iter"] = max_iter
    if objective is not None:
        data["objective"] = {**data.get("objective", {}), "mode": objective}
    if limits:
        from lattune_core.limits import parse_limit

        data["limits"] = {
            **data.get("limits", {}),
            **{limit.name: limit.value for limit in map(parse_limit, limits)},
        }
    data["import"].update({key: value for key, value in imports.items() if value is not None})
    if dask is not None:
        from lattune_core.evaluate.compute import parse_dask

        data["dask"] = parse_dask(dask).address
    _check_hold(hold, get_component(data["component"]).weight_names)
    return config_from_dict(data)


@cli.command()
def command(
    log: Annotated[
        Path | None,
        typer.Argument(help="drive log (.mcap), folder of logs or manifest to open in the app"),
    ] = None,
    batch: Annotated[
        list[Path] | None,
        typer.Option(
            "--batch",
            metavar="LOG",
            help="tune headless, no UI, on LOG (repeat for a campaign; a directory = every "
            ".mcap in it; a .toml/.csv manifest: path, group, role)",
        ),
    ] = None,
    validate: Annotated[
        list[Path] | None,
        typer.Option(
            "--validate", metavar="LOG", help="drive(s) held out of tuning, scored (repeat)"
        ),
    ] = None,
    folds: Annotated[
        int | None,
        typer.Option(
            "--folds", metavar="K", help="K-fold cross-validation over the training drives' groups"
        ),
    ] = None,
    evaluate: Annotated[
        Path | None,
        typer.Option(
            "--evaluate",
            metavar="WEIGHTS",
            help="no tuning: score the weights of a .json result or .yaml file per drive "
            "(an Autoware .param.yaml: its weights and settings)",
        ),
    ] = None,
    starts: Annotated[
        int,
        typer.Option("--starts", metavar="N", help="also tune from N starts spread in log space"),
    ] = 0,
    seed: Annotated[int, typer.Option(help="seed of --starts and --folds")] = 0,
    evaluator: Annotated[
        str,
        typer.Option(
            help="how closed-loop runs are evaluated: threads or serial (--dask: on a cluster)"
        ),
    ] = "threads",
    tuner: Annotated[str | None, typer.Option(help="tuner name (see --list-tuners)")] = None,
    out: Annotated[
        Path | None, typer.Option(help="result file: .json (with provenance) or .yaml (ROS 2)")
    ] = None,
    config: Annotated[Path | None, typer.Option(help="TOML config (as saved by the app)")] = None,
    max_iter: Annotated[
        int | None,
        typer.Option("--max-iter", metavar="K", help="stop after K iterations (over the config's)"),
    ] = None,
    limit: Annotated[
        list[str] | None,
        typer.Option(
            "--limit",
            metavar="NAME=VALUE",
            help="an upper limit on a KPI every drive must respect (repeatable; over the "
            "config's [limits]; docs/kpis.md), e.g. --limit lateral_jerk_max=2.5",
        ),
    ] = None,
    objective: Annotated[
        str | None,
        typer.Option(
            "--objective",
            metavar="MODE",
            help="what is minimised: imitate (the recording, J; default) or kpi (the "
            "config's [objective] KPI weights, relative to the start; docs/kpis.md)",
        ),
    ] = None,
    backend: Annotated[
        str | None,
        typer.Option(help="the component's backend (see --list-components; absent: its default)"),
    ] = None,
    component: Annotated[
        str | None,
        typer.Option(
            metavar="NAME",
            help="what is tuned (see --list-components; default: the paper's planner)",
        ),
    ] = None,
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            metavar="FILE",
            help="the component's own parameter file (e.g. Autoware's .param.yaml): start "
            "from its settings and values; --out FILE of that kind writes it back tuned",
        ),
    ] = None,
    vehicle: Annotated[
        Path | None,
        typer.Option(
            "--vehicle",
            metavar="FILE",
            help="the car's own file, for a component that takes one (Apollo's "
            "vehicle_param.pb.txt): wheel base, steer ratio, steering limit and latency",
        ),
    ] = None,
    hold: Annotated[
        list[str] | None,
        typer.Option(
            metavar="WEIGHT",
            help="weight held at its start value to fix the scale (default w_u; "
            "repeat for more; 'none' frees all five as in the paper)",
        ),
    ] = None,
    dask: Annotated[
        str | None,
        typer.Option(
            metavar="ADDRESS",
            help="evaluate on a Dask cluster: tcp://host:8786, a scheduler file, "
            "or local:N (start N local workers, closed at the end)",
        ),
    ] = None,
    force: Annotated[bool, typer.Option(help="overwrite an existing --out file")] = False,
    output_format: Annotated[
        str,
        typer.Option(
            "--format",
            metavar="table|json",
            help="what --batch prints on stdout: tables (and the diagnosis in words), or the "
            "result document as JSON for scripts",
        ),
    ] = "table",
    use_intact: Annotated[
        bool,
        typer.Option("--use-intact", help="tune on the intact parts of a log damaged mid-file"),
    ] = False,
    strict_envelope: Annotated[
        bool,
        typer.Option(
            "--strict-envelope",
            help="refuse a drive that goes beyond the planner's bounds on κ, κ̇ (else warn)",
        ),
    ] = False,
    convert: Annotated[
        Path | None,
        typer.Option(
            "--convert", metavar="BAG", help="write BAG's imported drive to --out (.mcap), no UI"
        ),
    ] = None,
    pose_topic: Annotated[
        str | None, typer.Option("--pose-topic", metavar="T", help="ROS 2 bag: the pose topic")
    ] = None,
    reference_topic: Annotated[
        str | None,
        typer.Option("--reference-topic", metavar="T", help="ROS 2 bag: the reference topic"),
    ] = None,
    reference: Annotated[
        Path | None,
        typer.Option(
            "--reference", metavar="FILE.csv", help="ROS 2 bag: the reference as x,y map points"
        ),
    ] = None,
    rate: Annotated[
        float | None,
        typer.Option("--rate", metavar="HZ", help="ROS 2 bag: planner cycle (default 10 Hz)"),
    ] = None,
    max_record_mb: Annotated[
        int | None,
        typer.Option(
            "--max-record-mb", metavar="MB", help="MiB one record of a log may hold (default 64)"
        ),
    ] = None,
    max_decompressed_mb: Annotated[
        int | None,
        typer.Option(
            "--max-decompressed-mb",
            metavar="MB",
            help="MiB a log's chunks may decompress to in all (default 1024)",
        ),
    ] = None,
    list_tuners: Annotated[bool, typer.Option("--list-tuners", help="list tuners, exit")] = False,
    list_components: Annotated[
        bool,
        typer.Option("--list-components", help="list components (plugins too), exit"),
    ] = False,
    version: Annotated[bool, typer.Option("--version", help="print the version, exit")] = False,
) -> None:
    """Tune a lateral MPC planner's cost weights from a recorded expert drive."""
    if version:
        from lattune_core import __version__

        print(f"lattune-tui {__version__}")
        return
    if list_components:
        from .listing import component_lines

        for line in component_lines():
            print(line)
        return
    if list_tuners:
        from .listing import tuner_lines

        for line in tuner_lines(component, backend):
            print(line)
        return
    _check_options(batch, max_iter)
    if output_format not in OUTPUT_FORMATS:
        raise BatchError(f"--format {output_format}: choose {' or '.join(OUTPUT_FORMATS)}")
    imports = {
        "pose_topic": pose_topic,
        "reference_topic": reference_topic,
        "reference_csv": str(reference) if reference is not None else None,
        "rate_hz": rate,
        "max_record_mb": max_record_mb,
        "max_decompressed_mb": max_decompressed_mb,
    }
    from lattune_core.errors import LattuneError

    if evaluate is not None and params is None and file_component(evaluate) is not None:
        params = evaluate  # scored with its own settings too
    try:
        settings = _config(
            config,
            tuner,
            backend,
            hold,
            max_iter,
            imports,
            dask,
            component,
            params,
            limit,
            objective,
            vehicle,
        )
    except LattuneError as exc:
        raise BatchError(str(exc)) from None
    owner = file_component(out) if out is not None and evaluate is None else None
    if owner is not None and settings.component != owner:
        raise BatchError(
            f"--out {out}: a parameter file of {owner}, but the tuning is "
            f"{settings.component}'s: give --component {owner} (and --params with your own "
            f"file to write into it; without, {owner}'s shipped defaults are the template)"
        )
    if convert is not None:
        if batch is not None or log is not None:
            raise BatchError("--convert BAG takes no other log")
        if out is None:
            raise BatchError("--convert needs --out FILE.mcap")
        from .batch import run_convert

        raise typer.Exit(run_convert(convert, out, settings, force=force, use_intact=use_intact))
    if batch is not None:
        if log is not None:
            raise BatchError("give the log either as --batch LOG or as LOG, not both")
        missing = [p for p in [*batch, *(validate or [])] if not p.exists()]
        if missing:  # the first thing wrong is said first, not the --out still to give
            raise BatchError(f"{missing[0]}: no such log")
        if evaluate is not None and tuner is not None:
            raise BatchError("--evaluate scores the weights it is given: --tuner has no use here")
        if out is None and evaluate is None and output_format != "json":
            raise BatchError("--batch needs --out FILE (.json or .yaml), or --format json")
        from .batch import run_batch

        raise typer.Exit(
            run_batch(
                batch,
                out,
                settings,
                validate=validate,
                folds=folds,
                seed=seed,
                evaluate=evaluate,
                starts=starts,
                evaluator=evaluator,
                force=force,
                use_intact=use_intact,
                output_format=output_format,
                strict_envelope=strict_envelope,
                chosen_by=params if component is None else None,
            )
        )
    if validate or folds is not None or evaluate is not None or starts:
        raise BatchError("--validate, --folds, --evaluate and --starts go with --batch")
    from .app import run_app

    chosen = config or tuner or backend or hold or max_iter or dask or component or params
    chosen = chosen or vehicle
    chosen = chosen or any(v is not None for v in imports.values())
    raise typer.Exit(run_app(log, settings if chosen else None))


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    """The engine's warnings for the user as one ``warning:`` line each on stderr (Python's
    own format, with a file and a line number, for the others)."""
    from lattune_core.errors import LattuneWarning  # when a warning comes: not at --version

    if issubclass(category, LattuneWarning):
        print(f"lattune-tui: warning: {message}", file=sys.stderr)
    else:
        (file or sys.stderr).write(
            warnings.formatwarning(message, category, filename, lineno, line)
        )


def main(argv: list[str] | None = None) -> int:
    """Entry point: map every outcome to the documented exit codes."""
    with (
        warnings.catch_warnings()
    ):  # entered, it forgets the warnings shown: each run shows its own
        warnings.showwarning = _show_warning
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    command = typer.main.get_command(cli)
    try:
        result = command.main(args=argv, prog_name="lattune-tui", standalone_mode=False)
    except typer.Exit as exc:
        return int(exc.exit_code)
    except typer.TyperException as exc:
        print(f"lattune-tui: {exc.format_message()}", file=sys.stderr)
        return EXIT_USAGE
    except typer.Abort:
        return 130
    except BatchError as exc:
        print(f"lattune-tui: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:
        from lattune_core.export import ExportError  # loaded only if it can be one

        if not isinstance(exc, ExportError):
            raise
        print(f"lattune-tui: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    return result if isinstance(result, int) else 0

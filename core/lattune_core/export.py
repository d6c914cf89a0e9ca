"""What leaves lattune: the result document (JSON, with provenance) and ROS 2 parameters.

The JSON is the contract of ``--batch --out`` and of the app's export; both
write through :func:`write_result`, atomically, never over an existing file
unless asked to.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml

from . import __version__
from .atomic import atomic_write
from .bounds import weights_dict
from .components import get_component
from .config import TuningConfig
from .drive import DriveLog
from .errors import ConfigError, LattuneError
from .tuning import TuningResult
from .words import plural


class ExportError(LattuneError):
    """The result could not be written; any earlier file at the path is intact."""


def _finite(value: Any) -> Any:
    """JSON has no inf/NaN; a non-finite number becomes null."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if isinstance(value, np.floating | np.integer):
        return _finite(value.item())
    return value


def log_provenance(drives: Sequence[DriveLog]) -> dict[str, Any] | list[dict[str, Any]]:
    """Which file(s) the result was tuned on; segments of one file are summed into one entry."""
    by_source: dict[str | None, list[DriveLog]] = {}
    for drive in drives:
        by_source.setdefault(drive.source, []).append(drive)
    entries = []
    for path, parts in by_source.items():
        entry = {
            "path": path,
            "sha256": parts[0].sha256,
            "samples": sum(d.n_samples for d in parts),
            "duration_s": sum(d.duration_s for d in parts),
            "segments": len(parts),
            "notes": list(dict.fromkeys(n for d in parts for n in d.notes)),
        }
        imported = {k: v for k, v in parts[0].metadata.items() if k.startswith("import")}
        files = imported.pop("import_files_sha256", None)
        if files is not None:  # a rosbag2 folder: its sha256 is FOLDER_SHA256 of these
            entry["files_sha256"] = json.loads(files)
        if imported:  # a drive imported from a ROS 2 bag: topics, rate, settings
            entry["import"] = imported
        entries.append(entry)
    return entries[0] if len(entries) == 1 else entries


FOLDER_SHA256 = "sha256 of its files' lines 'NAME:SHA256', in metadata.yaml's order"


def log_line(entry: Mapping[str, Any]) -> str:
    """A log's provenance in one line: its sha256, and for a rosbag2 folder what that hash is
    of (each file's own: ``sha256sum`` checks them)."""
    files = entry.get("files_sha256")
    if not files:
        return f"log: {entry['path']} (sha256 {entry['sha256']})"
    each = ", ".join(f"{name} {sha}" for name, sha in files.items())
    return f"log: {entry['path']} (folder sha256 {entry['sha256']}, the {FOLDER_SHA256}: {each})"


def result_document(
    result: TuningResult,
    drives: Sequence[DriveLog],
    config: TuningConfig,
    sections: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The result as the JSON document described in the README.

    ``sections`` adds the campaign's top-level keys (``drives``, ``validation``,
    ``folds``, ``starts``); the other keys are sums over the training drives.
    """
    if not np.all(np.isfinite(result.weights)):
        raise ExportError("refusing to export non-finite weights")
    doc: dict[str, Any] = {
        "weights": weights_dict(result.weights, result.names),
        "initial_weights": weights_dict(result.initial_weights, result.names),
        "component": result.component,
        "plant": dict(result.simulation.get("plant", {"model": "ideal"})),
        "parameters": parameters_section(result),
        "cost_initial": result.cost_initial,
        "cost_final": result.cost_final,
        "deviations": {"initial": result.deviations_initial, "final": result.deviations_final},
        "tuner": result.method,
        "iterations": result.nit,
        "evaluations": result.nfev,
        "interrupted": result.interrupted,
        "message": result.message,
        "success": result.success,
        "status": int(result.status),
        "status_name": result.status.name.lower(),
        "nit": result.nit,
        "nfev": result.nfev,
        "njev": result.njev,
        "wall_s": result.wall_s,
        "log": log_provenance(drives),
        "config": {
            **config.to_dict(),
            "tuner": result.method,
            "tuner_options": dict(result.options),
        },
        "compute": dict(result.compute),
        "details": dict(result.extra),
        "warnings": [  # the diagnosis's, then the validation's own (worse than the start)
            *(result.diagnosis.warnings if result.diagnosis else ()),
            *(v["warning"] for v in [(sections or {}).get("validation", {})] if "warning" in v),
        ],
        "diagnosis": result.diagnosis.to_dict() if result.diagnosis else None,
        "version": __version__,
        **(sections or {}),
    }
    return _finite(doc)


def parameters_section(result: TuningResult) -> dict[str, Any]:
    """Each weight's tuned value, or its values at the schedule's speed knots, and the
    tuned plant parameters: the result's ``parameters``."""
    speeds = list(result.simulation.get("schedule", {}).get("speeds", []))
    values = result.parameters
    weights = result.weight_names
    out: dict[str, Any] = {"schedule": "speed_schedule" if speeds else "constant"}
    if speeds:
        out["speeds"] = speeds
        out["weights"] = {w: [values[f"{w}@{v:g}"] for v in speeds] for w in weights}
    else:
        out["weights"] = {w: values[w] for w in weights}
    out["plant"] = {n: v for n, v in values.items() if "@" not in n and n not in weights}
    return out


def ros2_parameters(
    result_or_weights: TuningResult | np.ndarray,
    node: str = "lateral_planner",
    comments: Sequence[str] = (),
) -> str:
    """The weights as a ROS 2 parameter file for ``node``, after ``comments`` (one line each):
    one value per weight, or per scheduled weight an array over ``schedule_speeds``."""
    header = "".join(f"# {' '.join(line.split())}\n" for line in comments)
    if isinstance(result_or_weights, np.ndarray):
        params: dict[str, Any] = weights_dict(result_or_weights)
    else:
        section = parameters_section(result_or_weights)
        params = dict(section["weights"])
        if "speeds" in section:
            params["schedule_speeds"] = section["speeds"]
        params |= section["plant"]
    return header + yaml.safe_dump(
        {node: {"ros__parameters": params}},
        sort_keys=False,
        default_flow_style=False,
    )


def yaml_comments(
    result: TuningResult, drives: Sequence[DriveLog], sections: Mapping[str, Any] | None = None
) -> list[str]:
    """Provenance, the KPIs and limits (the result document's ``kpis`` and ``limits``, where
    ``sections`` has them) and the diagnosis's warnings, as the ROS 2 file's comment lines."""
    lines = [f"tuned by lattune {__version__} with {result.method}"]
    logs = log_provenance(drives)
    for entry in logs if isinstance(logs, list) else [logs]:
        lines.append(log_line(entry))
    lines.append(
        f"cost J: {result.cost_initial:.6g} -> {result.cost_final:.6g} "
        f"({100 * result.improvement:.1f} % lower), {plural(result.iterations, 'iteration')}"
        + (", stopped early" if result.interrupted else "")
    )
    plant = dict(result.simulation.get("plant", {"model": "ideal"}))
    if plant.get("model", "ideal") != "ideal":  # the weights were tuned behind this actuator
        bias = plant.get("steer_bias", 0.0)
        steer = plant.get("steer_rate_limit")
        rate = (
            f"steering rate ≤ {steer:g} rad/s" if steer is not None
            else f"rate limit |κ̇| ≤ {plant['rate_limit']:g} 1/(m·s)"
        )  # fmt: skip
        lines.append(
            f"re-simulated behind a {plant['model']} plant: dead time {plant['delay_s']:g} s,"
            f" lag {plant['tau_s']:g} s, {rate}"
            + (f", steering report off by {bias:g} rad" if bias else "")
        )
    lines += kpi_comments(sections or {})
    if result.diagnosis is not None:
        lines += [f"warning: {text}" for text in result.diagnosis.warnings]
    return lines


def kpi_comments(sections: Mapping[str, Any]) -> list[str]:
    """One line per KPI, start -> tuned (recorded), and per limit (docs/kpis.md)."""
    kpis = sections.get("kpis")
    lines = []
    if kpis is not None:
        lines.append(f"KPIs ({kpis['definitions']}): start -> tuned (recorded)")

        def text(value: float | None) -> str:
            return "-" if value is None else f"{value:.4g}"

        for name, unit in kpis["units"].items():
            lines.append(
                f"  {name}: {text(kpis['start'][name])} -> {text(kpis['tuned'][name])} {unit}"
                f" ({text(kpis['recorded'][name])})"
            )
    for name, entry in sections.get("limits", {}).items():
        state = "VIOLATED" if entry["violated"] else "active" if entry["active"] else "inactive"
        lines.append(
            f"limit {name} <= {entry['limit']:.4g} {entry['unit']}: {entry['value']:.4g}, {state}"
        )
    return lines


def write_result(
    path: str | os.PathLike[str],
    result: TuningResult,
    drives: Sequence[DriveLog],
    config: TuningConfig,
    *,
    force: bool = False,
    node: str = "lateral_planner",
    sections: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``.json`` (the result document), the component's own parameter file (named
    by its suffixes) or ``.yaml``/``.yml`` (ROS 2 parameters)."""
    target = Path(path)
    suffix = target.suffix.lower()
    spec = get_component(result.component)
    if spec.takes_file(target.name.lower()):
        return _write_text(target, parameter_file(result, drives, config, sections), force)
    if suffix == ".json":
        text = json.dumps(result_document(result, drives, config, sections), indent=2) + "\n"
    elif suffix in (".yaml", ".yml"):
        if not np.all(np.isfinite(result.weights)):
            raise ExportError("refusing to export non-finite weights")
        text = ros2_parameters(result, node, yaml_comments(result, drives, sections))
    else:
        fmt = spec.file_format()
        files = ", ".join(f"{s} ({spec.name}'s own)" for s in (fmt.suffixes if fmt else ()))
        raise ExportError(
            f"{target}: choose a .json (result) or .yaml (ROS 2 parameters) file"
            + (f", or {files}" if files else "")
        )
    return _write_text(target, text, force)


def parameter_file(
    result: TuningResult,
    drives: Sequence[DriveLog],
    config: TuningConfig,
    sections: Mapping[str, Any] | None = None,
) -> str:
    """The component's parameter file that tuning started from (``params``), with the tuned
    values and the provenance (the file's own :meth:`~.components.ParameterFile.render`)."""
    fmt = get_component(result.component).file_format()
    if fmt is None:
        raise ExportError(f"{result.component} has no parameter file of its own")
    if not np.all(np.isfinite(result.weights)):
        raise ExportError("refusing to export non-finite weights")
    template = None if config.params is None else Path(config.params)
    lines = yaml_comments(result, drives, sections)
    if config.vehicle is not None:  # the car the tuned values were re-simulated on
        lines.append(f"vehicle: {config.vehicle} (sha256 {config.vehicle_sha256})")
    try:
        return fmt.render(template, result.parameters, lines)
    except ConfigError as exc:
        raise ExportError(str(exc)) from None


def write_document(
    path: str | os.PathLike[str], document: Mapping[str, Any], *, force: bool = False
) -> Path:
    """Write a JSON document (e.g. an ``--evaluate`` report) the same atomic way."""
    doc = {**_finite(dict(document)), "version": __version__}
    return _write_text(Path(path), json.dumps(doc, indent=2) + "\n", force)


def _write_text(target: Path, text: str, force: bool) -> Path:
    def write(stream: IO[bytes]) -> None:
        stream.write(text.encode())

    try:
        atomic_write(target, write, overwrite=force)
    except FileExistsError:
        raise ExportError(
            f"{target}: exists already; choose another name or force overwrite"
        ) from None
    except OSError as exc:
        raise ExportError(f"{target}: cannot write: {exc.strerror or exc}") from None
    return target

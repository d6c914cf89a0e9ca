"""What a set-up proposes for recorded drives: the component whose kind they are, its
parameter file if one lies near the log, and the plant the import identified.

Each component says itself whether drives are its kind (:meth:`Component.match`), so the
host names none; the parameter file is one the component's own format reads, found beside
the log (or in a folder beside it, as ``sample_logs/autoware/``); the plant is the
``delay_lag`` actuator the ROS 2 import fitted from commanded to reported steering
(:func:`lattune_core.io.actuator.kept_fit`). Each part comes with its one-line reason.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..drive import DriveLog
from ..errors import LattuneError
from ..io.actuator import kept_fit
from ..plants import Plant
from .registry import entries, get_component


@dataclass(frozen=True)
class Proposal:
    """A set-up for the drives: each part None where nothing is proposed, with its reason."""

    component: str | None = None
    component_reason: str = ""
    matched: bool = False  # the current component is one whose kind the drives are
    params: Path | None = None
    params_reason: str = ""
    plant: Plant | None = None
    plant_reason: str = ""


def matching(drives: Sequence[DriveLog]) -> list[tuple[str, str]]:
    """Every component (by name) whose kind the drives are, with its reason."""
    found = []
    for entry in entries():
        if entry.component is not None:
            reason = entry.component.match(drives)
            if reason is not None:
                found.append((entry.name, reason))
    return found


def _places(log: Path) -> list[Path]:
    """Where a parameter file near ``log`` may lie: its folder (a bag's folder and the one
    holding it, for a bag that is a folder) and the folders directly in it."""
    folder = log if log.is_dir() else log.parent
    near = [folder]
    if (folder / "metadata.yaml").is_file():  # a ROS 2 bag's own folder
        near.append(folder.parent)
    places = []
    for place in near:
        places.append(place)
        places += sorted(p for p in place.iterdir() if p.is_dir() and p not in near)
    return places


def nearby_params(component: str, log: Path) -> Path | None:
    """The first file near ``log`` that ``component``'s parameter format reads (by folder,
    then name), or None: it has no format, or no such file is there."""
    fmt = get_component(component).file_format()
    if fmt is None:
        return None
    for place in _places(log):
        try:
            files = sorted(place.iterdir())
        except OSError:
            continue
        for path in files:
            if path.is_file() and path.name.lower().endswith(tuple(fmt.suffixes)):
                try:
                    with warnings.catch_warnings():  # only whether it reads; said when used
                        warnings.simplefilter("ignore")
                        fmt.read(path)
                except (LattuneError, OSError, ValueError):
                    continue  # another file of that suffix (a vehicle's, a node's)
                return path
    return None


def fitted_plant(component: str, drives: Sequence[DriveLog]) -> tuple[Plant, str] | None:
    """The ``delay_lag`` plant of the import's actuator fit (of the drive with the most
    fitted samples), with the component's default rate limit, and the reason; None when
    no drive has a fit."""
    fits = [f for f in (kept_fit(d.metadata) for d in drives) if f is not None]
    if not fits:
        return None
    fit = max(fits, key=lambda f: f.samples)
    default = get_component(component).default_plant
    rate = default.rate_limit if default.model == "delay_lag" else math.inf
    # to the millisecond and 0.1 ms: the fit's grid step is 10 ms, and the fields show it
    plant = Plant("delay_lag", round(fit.delay_s, 3), round(fit.tau_s, 4), rate)
    reason = (
        f"dead time {fit.delay_s:.2f} s, lag {fit.tau_s:.3f} s identified from the drive "
        f"(R² {fit.r2:.4f})"
    )
    return plant, reason


def _near(path: Path, log: Path | None) -> str:
    """``path`` as seen from the log's folder (its name, or ``folder/name``)."""
    folder = None if log is None else (log if log.is_dir() else log.parent)
    if folder is not None and path.parent.parent == folder:
        return f"{path.parent.name}/{path.name}"
    return path.name


def propose(drives: Sequence[DriveLog], log: Path | None, current: str) -> Proposal:
    """The set-up for ``drives`` opened from ``log``, starting from component ``current``:
    the one component whose kind they are (``current`` kept when it is one of them, when
    none or several others are, or when it says of no drive whether it is its kind: a
    plugin chosen by hand), its parameter file near the log, and the plant."""
    found = dict(matching(drives))
    component, reason = None, ""
    says = get_component(current).matches is not None
    if says and current not in found and len(found) == 1:
        component, reason = next(iter(found.items()))
    chosen = component or current
    params = None if log is None else nearby_params(chosen, log)
    fitted = fitted_plant(chosen, drives)
    return Proposal(
        component=component,
        component_reason=reason,
        matched=current in found,
        params=params,
        params_reason="" if params is None else f"{_near(params, log)} found beside the log",
        plant=None if fitted is None else fitted[0],
        plant_reason="" if fitted is None else fitted[1],
    )

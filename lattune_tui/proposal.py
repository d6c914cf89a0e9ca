"""The draft for a newly opened log: what its drives propose (the engine's
:func:`~lattune_core.components.propose.propose`) applied to the draft, what the draft
carries from the last log, and the component's defaults that one key goes back to; each
said in one line the set-up shows.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection
from pathlib import Path

import numpy as np

from lattune_core.components import get_component, settings_to_dict
from lattune_core.components.propose import Proposal
from lattune_core.config import TuningConfig, config_from_dict
from lattune_core.errors import LattuneError
from lattune_core.plants import Plant

from .cli import switch_component
from .format import plural

# what the component's defaults keep of the draft: how and where it is tuned, the files of
# the car and of the node, how bags are imported and J weighed; the rest is the component's
KEPT_BY_DEFAULTS = (
    "component", "tuner", "backend", "max_iter", "dask", "params", "params_sha256",
    "vehicle", "vehicle_sha256", "tuners", "import", "cost", "objective",
)  # fmt: skip


def component_config(config: TuningConfig, component: str, params: str | None) -> TuningConfig:
    """``config`` for another component or parameter file, as ``--component`` and ``--params``
    make it: the new component's weights, bounds, held set, settings and backend, the start
    values and settings read from ``params``; LattuneError with the CLI's message if not."""
    data = config.to_dict()
    if component != config.component:
        switch_component(data, component)
        data.pop("backend", None)
    if params != config.params:
        data.pop("params", None)
        data.pop("params_sha256", None)
        if params is not None:
            data["params"] = params
            data.pop(get_component(component).settings_section, None)  # the file holds them
        data.get("weights", {}).pop("start", None)
    return config_from_dict(data)


def defaults(config: TuningConfig) -> TuningConfig:
    """The component's defaults (its parameter file's start values and settings, where the
    draft reads one) with the draft's tuner, backend, compute and files kept."""
    data = {k: v for k, v in config.to_dict().items() if k in KEPT_BY_DEFAULTS}
    return config_from_dict(data)


# the parts of a proposal, in the Start box's order: Ctrl+Z undoes the last one in force
PARTS = ("component", "params", "plant")
# what an undone component or file keeps of the draft's edits since the proposal: how it is
# tuned, where, within which limits, how bags are imported (and J's channels weighed, where
# the component stays: they are its channels); the weights, bounds, held set, settings and
# backend are the other component's or file's
KEPT_BY_UNDO = ("tuner", "max_iter", "dask", "tuners", "import", "objective", "limits")


def undo_part(
    unproposed: TuningConfig,
    proposal: Proposal,
    undone: Collection[str],
    part: str,
    current: TuningConfig | None,
) -> tuple[TuningConfig, list[tuple[str, str]]]:
    """The draft with ``part`` taken back as well (``undone`` holds it): remade from the draft
    before the proposal (``unproposed``, :func:`apply_proposal`), with what was edited since
    in ``current`` (the draft as it is; None where it does not make a config) kept: all of it
    but the plant where the plant is taken back, and :data:`KEPT_BY_UNDO` where the
    component or its file is. A tuner chosen after the proposal survives the undo."""
    remade, lines = apply_proposal(unproposed, proposal, undone)
    if current is None:
        return remade, lines
    if part == "plant":
        return dataclasses.replace(current, plant=remade.plant), lines
    data, edited = remade.to_dict(), current.to_dict()
    same = remade.component == current.component
    for key in KEPT_BY_UNDO + (("cost",) if same else ()):
        data.pop(key, None)
        if key in edited:
            data[key] = edited[key]
    return config_from_dict(data), lines


def plant_words(plant: Plant) -> str:
    """The plant in force, as an undone line says it: ``delay_lag, dead time 0.24 s, lag
    0.27 s`` (a component's default delay_lag may differ from the drive's by its values)."""
    if plant.model != "delay_lag":
        return plant.model
    return f"delay_lag, dead time {plant.delay_s:g} s, lag {plant.tau_s:g} s"


def apply_proposal(
    config: TuningConfig, proposal: Proposal, undone: Collection[str] = ()
) -> tuple[TuningConfig, list[tuple[str, str]]]:
    """``config`` with the proposal's component, parameter file and plant but the parts in
    ``undone``, and a (part, line) for each part proposed: what it put in force, or that it
    was undone and what is in force instead. The file is the proposed component's: it goes
    with the component. A file that cannot be read is left out, and said."""
    lines: list[tuple[str, str]] = []
    proposed = proposal.component
    taken = proposed is not None and "component" not in undone
    component = proposed if taken and proposed else config.component
    if proposed is not None:
        said = f": {proposal.component_reason}" if taken else f" undone: {component} in force"
        lines.append(("component", f"component {proposed}{said}"))
    file, chosen = proposal.params, proposed or config.component
    if chosen == config.component and config.params is not None:
        file = None  # the draft reads its own file of that component: nothing proposed
    params = config.params if component == config.component else None  # in force without it
    now = Path(params).name if params else f"{component}'s defaults"
    line, read = "", False
    if file is not None and component != chosen:
        line = f"params {file.name} undone with the component: {now} in force"
    elif file is not None and "params" in undone:
        line = f"params {file.name} undone: {now} in force"
    elif file is not None:
        try:
            config, read = component_config(config, component, str(file)), True
            line = f"params {proposal.params_reason}"
        except LattuneError as exc:
            line = f"params {file.name} not read: {exc}"
    if not read:
        config = component_config(config, component, params)
    if line:
        lines.append(("params", line))
    if proposal.plant is not None and proposal.plant != config.plant:
        if "plant" in undone:
            line = f"plant delay_lag from the drive undone: {plant_words(config.plant)} in force"
        else:
            config = dataclasses.replace(config, plant=proposal.plant)
            line = f"plant delay_lag: {proposal.plant_reason}"
        lines.append(("plant", line))
    return config, lines


def carried(config: TuningConfig, start: str | None, proposed: Collection[str] = ()) -> list[str]:
    """What ``config`` holds from the last log that is not its component's default: the
    start (``start``: whose tuned weights it is), bounds, plant, knots, settings, limits.
    A part the drive's proposal speaks of (``proposed``: its lines' parts) is not said
    again: its line says what is in force (a plant identified from the drive was also said
    to be the last log's)."""
    try:
        base = defaults(config)
    except LattuneError:  # its files no longer read: the set-up's own fields say so
        return []
    b, d = config.bounds, base.bounds
    lines = []
    if not np.array_equal(b.p0, d.p0) or config.schedule_start:
        lines.append(f"start: {start}" if start else "start: the last log's start values")
    if not (np.array_equal(b.p_min, d.p_min) and np.array_equal(b.p_max, d.p_max)):
        lines.append("bounds from the last log")
    if tuple(config.held) != tuple(base.held):
        lines.append("held weights from the last log")
    if config.plant != base.plant and "plant" not in proposed:
        lines.append(f"plant {config.plant.model} from the last log")
    if config.schedule != base.schedule:
        lines.append("speed knots from the last log")
    if config.params is None and settings_to_dict(config.planner) != settings_to_dict(base.planner):
        lines.append(f"{config.spec.name}'s settings from the last log")
    if config.limits:
        names = ", ".join(x.name for x in config.limits)
        lines.append(f"{plural(len(config.limits), 'limit')} from the last log ({names})")
    return lines


def run_name(log: str | Path, number: int) -> str:
    """How the set-up names a run's tuned weights: ``run 3's tuned weights (test_track.mcap)``."""
    return f"run {number}'s tuned weights ({Path(log).name})"

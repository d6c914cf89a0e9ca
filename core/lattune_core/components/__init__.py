"""Components: what lattune re-simulates in closed loop, one module per controller or planner.

A component names its parameters (defaults, bounds, the one held to fix the scale),
its settings, the plant it drives by default, its cost channels and its backends,
and carries a reference implementation that its compiled kernel is checked against.
The registry names each component's module, imported when the component is first
asked for; the engine outside a component reads its parameters, channels and
backends from here. The defaults of the record's later fields are the paper
planner's, so its entry names only what every component has.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True)
class CostChannel:
    """One term of the tuning cost J: a simulated state against its recorded counterpart.

    ``recorded`` names the :class:`~lattune_core.drive.DriveLog` field it is compared
    with (None: compared with 0, an unmeasured state kept from drifting); where a drive
    lacks that field (an optional channel) the channel weighs 0. ``keys`` are the
    ``[cost]`` settings that belong to the channel (its scale first).
    """

    name: str
    weight: float
    recorded: str | None
    label: str
    keys: tuple[str, ...] = ()


# The paper's Q_J = diag(1, 1, 1, 1e-8) on [d, θ, κ, κ̇] against [d, θ, κ, 0] recorded.
PAPER_CHANNELS: tuple[CostChannel, ...] = (
    CostChannel("d", 1.0, "d", "d", ("d",)),
    CostChannel("theta", 1.0, "theta", "θ", ("theta",)),
    CostChannel("kappa", 1.0, "kappa", "κ", ("kappa",)),
    CostChannel("kappa_dot", 1e-8, None, "κ̇", ("kappa_dot",)),
)
# backend name -> "module" (its BACKEND) or "module:NAME"; the paper planner's two
PAPER_BACKENDS: Mapping[str, str] = {
    "casadi": "lattune_core.planner",
    "fast": "lattune_core.fast",
}


def _paper_settings() -> Any:
    from ..settings import PlannerSettings

    return PlannerSettings()


@dataclass(frozen=True, eq=False)
class Component:
    """One tunable component: its weights with defaults and bounds, and where it runs.

    ``log`` says per weight whether it is searched in log space (empty: all; a weight
    whose lower bound is 0 is not). ``settings`` makes the component's default settings
    (a :class:`~lattune_core.settings.PlannerSettings`, an ``MpcSettings``), whose type
    a simulation's settings must have. ``checks`` is ``module:function`` giving a run's
    notes and divergence from its trace (:func:`lattune_core.sim.run_from_trace`).
    """

    name: str
    summary: str
    weight_names: tuple[str, ...]
    p0: np.ndarray
    p_min: np.ndarray
    p_max: np.ndarray
    held_default: tuple[str, ...]
    default_plant: str = "ideal"
    log: tuple[bool, ...] = ()
    channels: tuple[CostChannel, ...] = PAPER_CHANNELS
    backends: Mapping[str, str] = field(default_factory=lambda: dict(PAPER_BACKENDS))
    default_backend: str = "fast"
    settings: Callable[[], Any] = _paper_settings
    checks: str = "lattune_core.sim:paper_checks"
    schedules: bool = True  # whether its weights may be scheduled over speed

    @property
    def weight_log(self) -> tuple[bool, ...]:
        return self.log or (True,) * len(self.weight_names)

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.channels)


# name -> module whose ``COMPONENT`` it is (imported on first use); a new one adds itself here
COMPONENTS: dict[str, str] = {
    "paper_mpc": "lattune_core.components.paper_mpc",
    "autoware_mpc": "lattune_core.components.autoware_mpc",
}
DEFAULT_COMPONENT = "paper_mpc"


def get_component(name: str) -> Component:
    try:
        module = COMPONENTS[name]
    except KeyError:
        raise ConfigError(
            f"unknown component {name!r}; choose from {', '.join(sorted(COMPONENTS))}"
        ) from None
    return importlib.import_module(module).COMPONENT


def resolve(target: str, default: str) -> Any:
    """The object ``module:NAME`` names (``module`` alone: its ``default``)."""
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name or default)

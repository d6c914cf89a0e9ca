"""Components: what lattune re-simulates in closed loop, one module per controller or planner.

A component names its parameters (defaults, bounds, the one held to fix the scale),
its settings, the plant it drives by default and its backends, and carries a
reference implementation that its compiled kernel is checked against. The
registry names each component's module, imported when the component is first
asked for; the engine outside a component reads its parameters from here.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True, eq=False)
class Component:
    """One tunable component: its weights with defaults and bounds, and where it runs."""

    name: str
    summary: str
    weight_names: tuple[str, ...]
    p0: np.ndarray
    p_min: np.ndarray
    p_max: np.ndarray
    held_default: tuple[str, ...]
    default_plant: str = "ideal"


# name -> module whose ``COMPONENT`` it is (imported on first use); a new one adds itself here
COMPONENTS: dict[str, str] = {
    "paper_mpc": "lattune_core.components.paper_mpc",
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

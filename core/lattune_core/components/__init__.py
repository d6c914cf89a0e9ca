"""Components: what lattune re-simulates in closed loop, each a plugin behind one contract.

:mod:`.api` is the contract (the :class:`Component` record, cost channels, capabilities,
parameter files); :mod:`.registry` finds components by entry point (group
``lattune.components``). The built-in ones live in sub-packages and register themselves
in the project's ``pyproject.toml`` exactly as a plugin does in its own.
"""

from .api import (
    DEFAULT_SERIES,
    REQUIRED_SERIES,
    Capabilities,
    Component,
    CostChannel,
    GainSchedule,
    ParameterFile,
    VehicleFile,
    resolve,
    settings_to_dict,
)
from .registry import (
    DEFAULT_COMPONENT,
    GROUP,
    Entry,
    entries,
    for_file,
    get_component,
    installed,
    names,
    register,
    rescan,
    unregister,
)

__all__ = [
    "DEFAULT_COMPONENT",
    "DEFAULT_SERIES",
    "GROUP",
    "REQUIRED_SERIES",
    "Capabilities",
    "Component",
    "CostChannel",
    "Entry",
    "GainSchedule",
    "ParameterFile",
    "VehicleFile",
    "entries",
    "for_file",
    "get_component",
    "installed",
    "names",
    "register",
    "rescan",
    "resolve",
    "settings_to_dict",
    "unregister",
]

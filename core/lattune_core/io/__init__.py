"""Reading and writing drives: one ``load`` for every kind of log.

- :mod:`.mcap_container`: MCAP records, chunks, limits and damage;
- :mod:`.lattune_layout`: lattune's own layout (Frenet samples, JSON);
- :mod:`.ros2`: a ROS 2 bag (poses and a reference path), projected into a drive;
- :mod:`.projection`: the geometry of that projection, on arrays;
- :mod:`.validate`: the rules every drive satisfies, and its validated constructor;
- :mod:`.write`: writing a drive in the lattune layout;
- :mod:`.load`: sniffing a file and choosing the reader.

The readers are loaded on first use: :mod:`.load` and :mod:`.import_settings` are light
and imported here (``load`` is also its module's name, so it is bound at once); every other
name is loaded when first asked for (PEP 562). A lattune-layout log so never loads the ROS 2
importer's rosbags and SciPy, and a config that holds :class:`ImportSettings` loads no reader.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .import_settings import ImportSettings
from .load import LogInfo, inspect, load

if TYPE_CHECKING:
    from .lattune_layout import load_drive_log, load_drive_segments
    from .mcap_container import LoadLimits, file_sha256
    from .validate import build_drive, drive_from_arrays
    from .write import write_drive_log

# public name -> the module that defines it
_EXPORTS = {
    "load_drive_log": "lattune_layout",
    "load_drive_segments": "lattune_layout",
    "LoadLimits": "mcap_container",
    "file_sha256": "mcap_container",
    "build_drive": "validate",
    "drive_from_arrays": "validate",
    "write_drive_log": "write",
}


def __getattr__(name: str) -> Any:
    """Load a public name's module on first use, and keep the name here from then on."""
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value


__all__ = [
    "ImportSettings",
    "LoadLimits",
    "LogInfo",
    "build_drive",
    "drive_from_arrays",
    "file_sha256",
    "inspect",
    "load",
    "load_drive_log",
    "load_drive_segments",
    "write_drive_log",
]

"""lattune's engine: re-simulate a lateral MPC planner along a recorded drive and tune its weights.

No UI package is imported here: the engine runs headless, in a pipeline, or under any front end.
Little is imported here either: each name below but ``closed_loop`` is loaded on first use
(PEP 562), so that ``import lattune_core`` (or a small module inside it, or ``lattune-tui
--version``) does not pay for CasADi, numba, SciPy or the log readers it may never need.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# Eager, alone: the function shares its module's name, and a submodule imported later would
# otherwise take the package's attribute ``closed_loop`` (numpy and the simulation only).
from .closed_loop import closed_loop

if TYPE_CHECKING:
    from .bounds import WeightBounds
    from .closed_loop import ClosedLoopRun
    from .drive import DriveLog
    from .errors import ConfigError, DamagedLogError, DriveLogError, LattuneError, SolverError
    from .problem import TuningProblem
    from .reference import ReferencePath
    from .tuning import IterationInfo, TuningResult, available_tuners, tune

# public name -> the module that defines it
_EXPORTS = {
    "ClosedLoopRun": "closed_loop",
    "DriveLog": "drive",
    **dict.fromkeys(
        ("ConfigError", "DamagedLogError", "DriveLogError", "LattuneError", "SolverError"),
        "errors",
    ),
    "TuningProblem": "problem",
    "ReferencePath": "reference",
    "WeightBounds": "bounds",
    **dict.fromkeys(("IterationInfo", "TuningResult", "available_tuners", "tune"), "tuning"),
}


def _version() -> str:
    """The engine's own distribution, or the app's, which ships the engine inside it."""
    from importlib.metadata import PackageNotFoundError, version

    for distribution in ("lattune-core", "lattune-tui"):
        try:
            return version(distribution)
        except PackageNotFoundError:
            continue
    return "0.0.0+unknown"  # running from a source tree without installation


def __getattr__(name: str) -> Any:
    """Load a public name's module on first use, and keep the name here from then on."""
    if name == "__version__":
        value: Any = _version()
    elif name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


__all__ = [
    "ClosedLoopRun",
    "ConfigError",
    "DamagedLogError",
    "DriveLog",
    "DriveLogError",
    "IterationInfo",
    "LattuneError",
    "ReferencePath",
    "SolverError",
    "TuningProblem",
    "TuningResult",
    "WeightBounds",
    "__version__",
    "available_tuners",
    "closed_loop",
    "tune",
]

"""lattune's engine: re-simulate a lateral MPC planner along a recorded drive and tune its weights.

No UI package is imported here: the engine runs headless, in a pipeline, or under any front end.
"""

from importlib.metadata import PackageNotFoundError, version

from .closed_loop import ClosedLoopRun, closed_loop
from .drive import DriveLog
from .errors import ConfigError, DamagedLogError, DriveLogError, LattuneError, SolverError
from .planner import Planner
from .problem import TuningProblem
from .reference import ReferencePath
from .settings import P0, P_MAX, P_MIN, WEIGHT_NAMES, PlannerSettings, WeightBounds
from .tuning import IterationInfo, TuningResult, available_tuners, tune


def _version() -> str:
    """The engine's own distribution, or the app's, which ships the engine inside it."""
    for distribution in ("lattune-core", "lattune-tui"):
        try:
            return version(distribution)
        except PackageNotFoundError:
            continue
    return "0.0.0+unknown"  # running from a source tree without installation


__version__ = _version()

__all__ = [
    "P0",
    "P_MAX",
    "P_MIN",
    "WEIGHT_NAMES",
    "ClosedLoopRun",
    "ConfigError",
    "DamagedLogError",
    "DriveLog",
    "DriveLogError",
    "IterationInfo",
    "LattuneError",
    "Planner",
    "PlannerSettings",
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

"""The steering actuator's dead time and lag, identified from a bag's commanded and reported
steering angle (Autoware's ``/control/command/control_cmd`` against its steering report).

The ``delay_lag`` plant's model: the reported angle follows the command of ``delay_s`` ago
through a first-order lag ``tau_s``. Both are fitted by output-error least squares: the model
is run from the first reported angle on the command alone and compared with the whole
report, so the report's noise does not bias the fit as it would an equation-error (one-step)
regression. The dead time is searched on a grid of ``step_s`` (the command is held between
messages, so J is piecewise in it) and, at each, the lag by a bounded scalar search.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

MAX_DELAY_S = 1.0
TAU_RANGE_S = (1e-3, 5.0)


@dataclass(frozen=True)
class ActuatorFit:
    """The fitted plant and how well it reproduces the report (rad, and R² about its mean)."""

    delay_s: float
    tau_s: float
    rms_rad: float
    r2: float
    samples: int

    def note(self) -> str:
        return (
            f"dead time {self.delay_s:.2f} s, lag τ {self.tau_s:.3f} s by least squares "
            f"(RMS {self.rms_rad:.2g} rad, R² {self.r2:.4f}, {self.samples} samples)"
        )


def _lagged(command: np.ndarray, start: float, tau_s: float, step_s: float) -> np.ndarray:
    """δ[k+1] = a δ[k] + (1 − a) u[k] from δ[0] = ``start``: the exact discrete lag."""
    from scipy.signal import lfilter, lfiltic  # 1.2 s to import: only where a fit runs

    a = math.exp(-step_s / tau_s)
    b, den = [1.0 - a], [1.0, -a]  # out[k] = a out[k−1] + (1 − a) u[k] = δ[k+1]
    out, _ = lfilter(b, den, command, zi=lfiltic(b, den, y=[start]))
    return np.concatenate([[start], out[:-1]])


def fit_delay_lag(
    command_t: np.ndarray,
    command: np.ndarray,
    report_t: np.ndarray,
    report: np.ndarray,
    *,
    step_s: float = 0.01,
    max_delay_s: float = MAX_DELAY_S,
) -> ActuatorFit | None:
    """Dead time and lag from command to report (times in s on one clock), or None when the
    two do not overlap by more than the longest dead time or the report does not move."""
    from scipy.optimize import minimize_scalar  # here: the set-up and --batch import this

    command_t, command = np.asarray(command_t, float), np.asarray(command, float)
    report_t, report = np.asarray(report_t, float), np.asarray(report, float)
    t0 = max(report_t[0], command_t[0] + max_delay_s)
    grid = np.arange(t0, report_t[-1], step_s)
    if len(grid) < 10:
        return None
    measured = np.interp(grid, report_t, report)
    spread = float(np.sum((measured - measured.mean()) ** 2))
    if spread == 0.0:
        return None
    best: tuple[float, float, float] | None = None  # sse, delay, tau
    for delay in np.arange(0.0, max_delay_s + step_s / 2, step_s):
        held = np.searchsorted(command_t, grid - delay, side="right") - 1
        u = command[np.clip(held, 0, len(command) - 1)]

        def sse(log_tau: float, u: np.ndarray = u) -> float:
            simulated = _lagged(u, measured[0], math.exp(log_tau), step_s)
            return float(np.sum((simulated - measured) ** 2))

        found = minimize_scalar(
            sse, bounds=tuple(math.log(t) for t in TAU_RANGE_S), method="bounded"
        )
        if best is None or found.fun < best[0]:
            best = (float(found.fun), float(delay), math.exp(float(found.x)))
    assert best is not None
    error, delay, tau = best
    return ActuatorFit(
        delay_s=delay,
        tau_s=tau,
        rms_rad=math.sqrt(error / len(grid)),
        r2=1.0 - error / spread,
        samples=len(grid),
    )


METADATA_KEY = "import_actuator_fit"  # where the ROS 2 importer keeps a drive's fit (JSON)


def kept_fit(metadata: Mapping[str, str]) -> ActuatorFit | None:
    """The actuator fit an import kept in a drive's metadata, or None (none was made, or
    it is not readable as one)."""
    text = metadata.get(METADATA_KEY)
    if text is None:
        return None
    try:
        return ActuatorFit(**json.loads(text))
    except (TypeError, ValueError):
        return None

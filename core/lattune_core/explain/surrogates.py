"""Smooth surrogates of the KPIs, with exact gradients by the run's named series, so that a
limit on a KPI can sit in the cost a gradient tuner descends.

Every KPI is a statistic of a signal x that is linear in the run's series (d, θ, κ and the
effort): x = d, θ − θ_r, Δδ/Δt, v²κ, the jerk's moving average of Δ(v²κ)/Δt, d − d_rec,
δ − δ_rec (:mod:`.kpis` computes each). RMS is smooth as it is; for max |x| the surrogate is
the log-sum-exp τ log Σₖ (e^{xₖ/τ} + e^{−xₖ/τ}) and for the 95th percentile of |x| the smooth
quantile q with mean σ((|xₖ| − q)/τ) = 0.05, the logistic σ standing for the step; both tend
to the statistic as τ → 0. The gradient of the statistic by x goes back to the series
through the adjoint of the signal's linear map.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..drive import DriveLog
from ..errors import ConfigError
from .kpis import (
    DEFAULT_OPTIONS,
    KPIS,
    P95,
    Kpi,
    KpiOptions,
    lateral_jerk,
    max_abs,
    motion_of,
    reference_heading,
    rms,
    series_of,
    steer_scale,
)

Adjoint = Callable[[np.ndarray], dict[str, np.ndarray]]


@dataclass(frozen=True, eq=False)
class Smooth:
    """A KPI of one run: its surrogate, its exact value and ∂surrogate/∂series by name."""

    value: float
    exact: float
    gradient: dict[str, np.ndarray]


def effort_name(series: Mapping[str, np.ndarray]) -> str:
    """The effort's series: the steering angle, or κ for a component that commands it."""
    return "steer" if "steer" in series else "kappa"


def signal(
    kpi: Kpi,
    drive: DriveLog,
    series: Mapping[str, np.ndarray],
    heading: np.ndarray,
    options: KpiOptions,
    scale: float = 1.0,
) -> tuple[np.ndarray, Adjoint]:
    """The KPI's signal x of a run (as :func:`.kpis.signals_of` makes it; ``series`` and
    their steering ``scale`` as :func:`.kpis.series_of` gives them) and the adjoint of its
    linear map, gx ↦ ∂(gx·x)/∂series."""
    m = motion_of(drive, series, heading, scale)
    effort = effort_name(series)
    v2, n = drive.v * drive.v, drive.n_samples
    if kpi.signal in ("lateral_error", "d_vs_recorded"):
        x = m.d if kpi.signal == "lateral_error" else m.d - drive.d
        return x, lambda g: {"d": g}
    if kpi.signal == "heading_error":
        return m.heading_error, lambda g: {"theta": g}
    if kpi.signal == "steering_vs_recorded":
        if m.steer_recorded is None:
            raise ConfigError(f"{kpi.name}: a drive has no recorded {effort} to compare with")
        return m.steer - m.steer_recorded, lambda g: {effort: g}
    if kpi.signal == "steering_rate":
        dt = np.diff(drive.t)
        return np.diff(m.steer) / dt, lambda g: {effort: _diff_adjoint(g / dt, n)}
    if kpi.signal == "lateral_acceleration":
        return v2 * m.kappa, lambda g: {"kappa": v2 * g}
    if kpi.signal == "lateral_jerk":
        adjoint = _jerk_adjoint(drive.t, options.jerk_window_s)
        return lateral_jerk(m, options.jerk_window_s), lambda g: {"kappa": v2 * adjoint(g)}
    raise ValueError(f"{kpi.name} has no smooth surrogate")


def _diff_adjoint(g: np.ndarray, n: int) -> np.ndarray:
    """The adjoint of y ↦ diff(y) on n samples."""
    out = np.zeros(n)
    out[1:] += g
    out[:-1] -= g
    return out


def _jerk_adjoint(t: np.ndarray, window: float) -> Callable[[np.ndarray], np.ndarray]:
    """The adjoint of a ↦ (a(tₖ) − a(tₖ − w))/w at the samples a window after the first
    (:func:`.kpis.lateral_jerk`), a(tₖ − w) linear between its neighbouring samples."""
    n = t.size
    at = np.flatnonzero(t >= t[0] + window)
    back = t[at] - window
    i = np.clip(np.searchsorted(t, back, side="right") - 1, 0, n - 2)
    alpha = (back - t[i]) / (t[i + 1] - t[i])

    def adjoint(g: np.ndarray) -> np.ndarray:
        out = np.zeros(n)
        out[at] += g / window
        np.add.at(out, i, -(1.0 - alpha) * g / window)
        np.add.at(out, i + 1, -alpha * g / window)
        return out

    return adjoint


def smooth_rms(x: np.ndarray) -> tuple[float, np.ndarray]:
    """√mean(x²) and its gradient x / (n RMS)."""
    value = math.sqrt(float(np.mean(x * x)))
    return value, (x / (x.size * value) if value > 0 else np.zeros_like(x))


def smooth_max(x: np.ndarray, tau: float) -> tuple[float, np.ndarray]:
    """τ log Σ (e^{x/τ} + e^{−x/τ}) ≥ max |x|, within τ log 2n of it, and its gradient."""
    y = x / tau
    top = float(np.max(np.abs(y)))
    up, down = np.exp(y - top), np.exp(-y - top)
    total = float(np.sum(up + down))
    return tau * (top + math.log(total)), (up - down) / total


def smooth_quantile(x: np.ndarray, tau: float, p: float = P95) -> tuple[float, np.ndarray]:
    """The q with mean σ((|x| − q)/τ) = 1 − p/100, and ∂q/∂xₖ = σ'ₖ sign xₖ / Σ σ'
    (implicit differentiation)."""
    from scipy.optimize import brentq  # SciPy loads with the first limit, not with a config
    from scipy.special import expit

    a = np.abs(x)
    share = 1.0 - p / 100.0

    def excess(q: float) -> float:
        return float(np.mean(expit((a - q) / tau))) - share

    reach = tau * math.log(1.0 / share)  # σ below the share beyond it
    q = brentq(excess, float(a.min()) - 2.0 * reach - tau, float(a.max()) + 2.0 * reach + tau)
    s = expit((a - q) / tau)
    slope = s * (1.0 - s)
    return q, slope * np.sign(x) / float(np.sum(slope))


def exact_statistic(kpi: Kpi, x: np.ndarray) -> float:
    """The KPI's statistic of x as :data:`.kpis.KPIS` defines it."""
    if kpi.statistic is rms:
        return math.sqrt(float(np.mean(x * x)))
    if kpi.statistic is max_abs:
        return float(np.max(np.abs(x)))
    return float(np.quantile(np.abs(x), P95 / 100.0))


KPI_BY_NAME = {k.name: k for k in KPIS}


def smooth_kpi(
    name: str,
    drive: DriveLog,
    series: Mapping[str, np.ndarray],
    heading: np.ndarray,
    tau: float,
    options: KpiOptions = DEFAULT_OPTIONS,
    scale: float = 1.0,
) -> Smooth:
    """The surrogate of KPI ``name`` of a run (τ: the temperature of max and p95, in the
    KPI's unit), its exact value and its gradient by the run's series (``scale``: their
    steering's, :func:`.kpis.steer_scale`)."""
    kpi = KPI_BY_NAME[name]
    x, adjoint = signal(kpi, drive, series, heading, options, scale)
    if kpi.statistic is rms:
        value, gx = smooth_rms(x)
    elif kpi.statistic is max_abs:
        value, gx = smooth_max(x, tau)
    else:
        value, gx = smooth_quantile(x, tau)
    return Smooth(value, exact_statistic(kpi, x), adjoint(gx))


def smooth_kpis_of_run(
    wanted: Sequence[tuple[str, float]],
    drive: DriveLog,
    states: np.ndarray,
    sensitivities: np.ndarray | None,
    component: str,
    options: KpiOptions = DEFAULT_OPTIONS,
    settings: Any = None,
) -> list[tuple[Smooth, np.ndarray | None]]:
    """The surrogates of the ``wanted`` KPIs (name, τ) of one run from its states (the
    component's with ``settings``; None: its defaults), each with its gradient by θ
    through the sensitivities dxₜ/dθ (n×channels×P; None: not asked)."""
    series = series_of(states, component, settings)
    dseries = None if sensitivities is None else series_of(sensitivities, component, settings)
    heading, scale = reference_heading(drive), steer_scale(component, settings)
    out = []
    for name, tau in wanted:
        kpi = smooth_kpi(name, drive, series, heading, tau, options, scale)
        if dseries is None:
            out.append((kpi, None))
        else:
            out.append((kpi, sum(g @ dseries[key] for key, g in kpi.gradient.items())))
    return out

"""The KPIs a controls engineer signs off, beside the cost J: tracking, effort, comfort and
agreement with the recording, for the recording itself, the start and the tuned parameters.

J says how closely a re-simulated drive imitates the recorded one; before weights go on a
car the questions are how far it strays from its path, how hard it steers and how
comfortable it is (Apollo's control profiling, Autoware's ``control_performance_analysis``,
UN R79's lateral jerk). Every KPI is a statistic (RMS, 95th percentile of the magnitude,
maximum magnitude, a rate of events) of one signal of a run, computed in plain NumPy from
sample arrays; ``docs/kpis.md`` defines each. Its sampling uncertainty counts the
effective number of samples n/τ of the autocorrelated signal (τ from
:func:`~lattune_core.explain.identifiability.autocorrelation_time`, the estimator of the cost's
statistics), so a change start → tuned inside the noise is marked as such.

KPIs are in SI: a component whose steering series is in a unit of its own (Apollo's
chassis percent) gives the road-wheel radians per unit from its settings (the contract's
``steer_scale``), and its steering, simulated and recorded, is converted by it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..components import get_component
from ..drive import DriveLog
from .identifiability import autocorrelation_time

DEFINITIONS = "lattune-kpis/1"
# Apollo's Lincoln MKZ (shared/data/apollo/vehicle_param.pb.txt): steer ratio and wheelbase
STEER_RATIO = 16.0
WHEELBASE_M = 2.8448
JERK_WINDOW_S = 0.5  # UN R79: lateral jerk as a moving average over half a second
NOISE_SIGMAS = 2.0  # a change within this many standard errors is within the noise
P95 = 95.0


@dataclass(frozen=True)
class KpiOptions:
    """How reversals and jerk are counted.

    A steering reversal is a change of direction larger than ``reversal_gap_deg`` at the
    steering wheel, that is ``reversal_gap_deg / steer_ratio`` at the road wheel (default
    1°/16 = 1.0908e-3 rad); ``steer_ratio`` 1 gives the gap at the road wheel. For a
    component that commands curvature the gap is tan(that angle)/``wheelbase_m``.
    """

    reversal_gap_deg: float = 1.0
    steer_ratio: float = STEER_RATIO
    wheelbase_m: float = WHEELBASE_M
    jerk_window_s: float = JERK_WINDOW_S

    @property
    def road_wheel_gap(self) -> float:
        """The reversal gap at the road wheel, rad."""
        return math.radians(self.reversal_gap_deg) / self.steer_ratio

    def gap(self, curvature: bool) -> float:
        """The reversal gap in the effort signal's unit (rad, or 1/m for curvature)."""
        angle = self.road_wheel_gap
        return math.tan(angle) / self.wheelbase_m if curvature else angle


DEFAULT_OPTIONS = KpiOptions()


@dataclass(frozen=True, eq=False)
class Motion:
    """One drive's lateral motion as the KPIs read it, arrays over its n samples.

    ``steer`` is the effort signal: the road-wheel steering angle δ (rad, whatever the
    component's own unit: :func:`series_of` and :func:`motion_of` convert it), or the
    curvature κ (1/m) where ``curvature`` says the component commands curvature; None
    where there is none (a recording without a steering report). ``d_recorded`` and
    ``steer_recorded`` are what the run is compared with (None: not compared).
    """

    t: np.ndarray
    v: np.ndarray
    d: np.ndarray
    heading_error: np.ndarray
    kappa: np.ndarray
    steer: np.ndarray | None
    curvature: bool
    d_recorded: np.ndarray | None = None
    steer_recorded: np.ndarray | None = None

    @property
    def km(self) -> float:
        """Distance driven, ∫ v dt (trapezoids), in km."""
        return float(np.sum(0.5 * (self.v[1:] + self.v[:-1]) * np.diff(self.t))) / 1000.0


def steer_scale(component: str, settings: Any = None) -> float:
    """Road-wheel radians per unit of the component's steering series with ``settings``
    (None: its defaults); 1 where the series is in rad."""
    return get_component(component).steer_rad(settings)


def series_of(trace: Any, component: str, settings: Any = None) -> dict[str, np.ndarray]:
    """A run's named series, as the component's contract names its trace's columns (d,
    theta, kappa, and steer where it steers by angle, in road-wheel rad by
    :func:`steer_scale` of ``settings``): of a ``Trace``, a run, or the states themselves;
    their sensitivities dxₜ/dθ, n×channels×P, give each series' n×P."""
    series = get_component(component).series
    states = np.asarray(getattr(trace, "states", trace), float)
    out = {name: states[:, column] for name, column in series.items()}
    if "steer" in out:
        out["steer"] = out["steer"] * steer_scale(component, settings)
    return out


def reference_heading(drive: DriveLog) -> np.ndarray:
    """θ_r(s_k) of the reference that applies at each sample."""
    out = np.empty(drive.n_samples)
    for i, ref in enumerate(drive.references):
        at = drive.reference_index == i
        out[at] = ref.sample(drive.s[at])[0]
    return out


def wrapped(angle: np.ndarray) -> np.ndarray:
    """An angle in [−π, π)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def motion_of(
    drive: DriveLog,
    series: Mapping[str, np.ndarray],
    heading: np.ndarray | None = None,
    steer_scale: float = 1.0,
) -> Motion:
    """A simulated run's motion along ``drive``, compared with the recording (``heading``:
    the drive's :func:`reference_heading`, if known); ``series`` as :func:`series_of` gives
    them, and ``steer_scale`` its scale, which converts the recorded steering too."""
    heading = reference_heading(drive) if heading is None else heading
    angle = "steer" in series
    steer = series["steer"] if angle else series["kappa"]
    recorded = drive.kappa
    if angle:
        recorded = None if drive.steer is None else np.asarray(drive.steer) * steer_scale
    return Motion(
        drive.t, drive.v, series["d"],
        wrapped(series["theta"] - heading), series["kappa"],
        steer, not angle, drive.d, recorded,
    )  # fmt: skip


def recorded_motion(
    drive: DriveLog, component: str, heading: np.ndarray | None = None, settings: Any = None
) -> Motion:
    """The recording's own motion; its effort is the steering report (in rad, by
    :func:`steer_scale` of ``settings``) for a component that commands a steering angle
    (None without one), else the recorded κ."""
    heading = reference_heading(drive) if heading is None else heading
    angle = "steer" in get_component(component).channel_names
    steer = drive.kappa
    if angle:
        scale = steer_scale(component, settings)
        steer = None if drive.steer is None else np.asarray(drive.steer) * scale
    return Motion(
        drive.t, drive.v, drive.d,
        wrapped(drive.theta - heading), drive.kappa, steer, not angle,
    )  # fmt: skip


def steering_rate(m: Motion) -> np.ndarray | None:
    """dδ/dt (or dκ/dt) over each step, n−1 values."""
    return None if m.steer is None else np.diff(m.steer) / np.diff(m.t)


def lateral_acceleration(m: Motion) -> np.ndarray:
    """a_y = v²κ at each sample."""
    return m.v * m.v * m.kappa


def lateral_jerk(m: Motion, window_s: float) -> np.ndarray:
    """The ``window_s`` trailing moving average of d(a_y)/dt at every sample a whole window
    after the first: (a_y(t) − a_y(t − w))/w of the piecewise-linear a_y, which is exactly
    the average of its derivative over the window, on any sample spacing."""
    a = lateral_acceleration(m)
    t = m.t[m.t >= m.t[0] + window_s]
    back = np.interp(t - window_s, m.t, a)
    return (a[m.t.size - t.size :] - back) / window_s


def reversals(steer: np.ndarray, gap: float) -> int:
    """Changes of direction of ``steer`` larger than ``gap``: after a run one way, the
    signal comes back from its extreme by more than the gap (strictly). The first movement
    larger than the gap only sets the direction. Walks the turning points, between which
    the signal is monotonic."""
    x = steer[np.r_[True, np.diff(steer) != 0]]
    step = np.sign(np.diff(x))
    turns = np.flatnonzero(step[1:] != step[:-1]) + 1
    extremes = x[np.r_[0, turns, x.size - 1]] if x.size > 1 else x
    count, direction, extreme = 0, 0, extremes[0]
    low = high = extremes[0]
    for value in extremes[1:]:
        if direction == 0:
            low, high = min(low, value), max(high, value)
            if value - low > gap or high - value > gap:
                direction, extreme = (1 if value - low > gap else -1), value
        elif (value - extreme) * direction >= 0:
            extreme = value
        elif abs(value - extreme) > gap:
            count, direction, extreme = count + 1, -direction, value
    return count


# A statistic of per-drive arrays and their effective number of samples: (value, standard
# error); the pooled value is over all samples.
Statistic = Callable[[Sequence[np.ndarray], float], tuple[float, float]]


def rms(parts: Sequence[np.ndarray], n_eff: float) -> tuple[float, float]:
    """√mean(x²), its standard error from the mean square's (delta method)."""
    pooled = np.concatenate(parts) ** 2
    value = math.sqrt(float(pooled.mean()))
    se_square = math.sqrt(float(pooled.var()) / n_eff)
    return value, (se_square / (2.0 * value) if value > 0 else 0.0)


def quantile_abs(p: float) -> Statistic:
    """The p-th percentile of |x|; its standard error maps the rank's binomial spread
    √(q(1−q)/n_eff) through the empirical quantile function."""

    def statistic(parts: Sequence[np.ndarray], n_eff: float) -> tuple[float, float]:
        pooled = np.abs(np.concatenate(parts))
        q = p / 100.0
        spread = math.sqrt(q * (1.0 - q) / n_eff)
        low, value, high = np.quantile(pooled, [max(q - spread, 0.0), q, min(q + spread, 1.0)])
        return float(value), float(high - low) / 2.0

    return statistic


def max_abs(parts: Sequence[np.ndarray], n_eff: float) -> tuple[float, float]:
    """max |x|; its standard error that of a Gumbel maximum of n_eff independent samples,
    π/√6 β, the scale β from the empirical quantiles the maximum of n_eff and of n_eff/e
    samples sit at (their locations lie β apart)."""
    pooled = np.abs(np.concatenate(parts))
    top, below = np.quantile(pooled, [max(1.0 - 1.0 / n_eff, 0.0), max(1.0 - math.e / n_eff, 0.0)])
    return float(pooled.max()), math.pi / math.sqrt(6.0) * float(top - below)


@dataclass(frozen=True)
class Kpi:
    """One KPI: its name, the signal and statistic it is (None: counted, the reversals),
    and its unit (for a steering angle; ``curvature_unit`` for commanded curvature)."""

    name: str
    signal: str
    statistic: Statistic | None
    unit: str
    curvature_unit: str = ""

    def unit_for(self, curvature: bool) -> str:
        return self.curvature_unit if curvature and self.curvature_unit else self.unit


KPIS: tuple[Kpi, ...] = (
    Kpi("lateral_error_rms", "lateral_error", rms, "m"),
    Kpi("lateral_error_p95", "lateral_error", quantile_abs(P95), "m"),
    Kpi("lateral_error_max", "lateral_error", max_abs, "m"),
    Kpi("heading_error_rms", "heading_error", rms, "rad"),
    Kpi("heading_error_max", "heading_error", max_abs, "rad"),
    Kpi("steering_rate_rms", "steering_rate", rms, "rad/s", "1/(m·s)"),
    Kpi("steering_rate_max", "steering_rate", max_abs, "rad/s", "1/(m·s)"),
    Kpi("steering_reversals_per_km", "steering", None, "1/km"),
    Kpi("lateral_acceleration_max", "lateral_acceleration", max_abs, "m/s²"),
    Kpi("lateral_acceleration_p95", "lateral_acceleration", quantile_abs(P95), "m/s²"),
    Kpi("lateral_jerk_max", "lateral_jerk", max_abs, "m/s³"),
    Kpi("lateral_jerk_rms", "lateral_jerk", rms, "m/s³"),
    Kpi("d_rms_vs_recorded", "d_vs_recorded", rms, "m"),
    Kpi("steering_rms_vs_recorded", "steering_vs_recorded", rms, "rad", "1/m"),
)
NAMES: tuple[str, ...] = tuple(k.name for k in KPIS)


@dataclass(frozen=True, eq=False)
class Signals:
    """One motion's signals (None: it has none) and what the statistics need of them: each
    signal's effective samples n/τ (τ of its magnitude, one for every statistic of it), the
    reversals counted and the distance driven, all computed once per drive and row."""

    series: dict[str, np.ndarray | None]
    n_eff: dict[str, float]
    reversals: int | None
    km: float
    curvature: bool


def signals_of(m: Motion, options: KpiOptions = KpiOptions()) -> Signals:
    """The signals the KPIs are statistics of."""
    compared = m.d_recorded is not None
    steered = compared and m.steer is not None and m.steer_recorded is not None
    series: dict[str, np.ndarray | None] = {
        "lateral_error": m.d,
        "heading_error": m.heading_error,
        "steering_rate": steering_rate(m),
        "lateral_acceleration": lateral_acceleration(m),
        "lateral_jerk": lateral_jerk(m, options.jerk_window_s),
        "d_vs_recorded": m.d - m.d_recorded if compared else None,
        "steering_vs_recorded": m.steer - m.steer_recorded if steered else None,
    }
    n_eff = {
        name: x.size / autocorrelation_time(np.abs(x))
        for name, x in series.items()
        if x is not None and x.size
    }
    count = None if m.steer is None else reversals(m.steer, options.gap(m.curvature))
    return Signals(series, n_eff, count, m.km, m.curvature)


@dataclass(frozen=True)
class Kpis:
    """The KPIs of one row (a recording or a run, one drive or pooled): values and their
    standard errors (None: not computable there), units and the definitions' version."""

    values: dict[str, float | None]
    std_errors: dict[str, float | None]
    units: dict[str, str]
    definitions: str = DEFINITIONS


def _units(curvature: bool) -> dict[str, str]:
    return {k.name: k.unit_for(curvature) for k in KPIS}


def pooled_kpis(rows: Sequence[Signals | None]) -> Kpis:
    """The KPIs pooled over ``rows`` (one per drive): each statistic over all their samples
    with their effective samples added up; a None row (a failed run) makes every KPI None,
    as a statistic of part of the drives would read as the whole."""
    curvature = bool(rows) and all(r is not None and r.curvature for r in rows)
    values: dict[str, float | None] = dict.fromkeys(NAMES)
    errors: dict[str, float | None] = dict.fromkeys(NAMES)
    present = [r for r in rows if r is not None]
    if not present or len(present) < len(rows):
        return Kpis(values, errors, _units(curvature))
    for kpi in KPIS:
        if kpi.statistic is None:
            values[kpi.name], errors[kpi.name] = reversal_rate(present)
            continue
        series = [r.series[kpi.signal] for r in present]
        parts = [p for p in series if p is not None and p.size]
        if parts and all(p is not None for p in series):
            n_eff = sum(r.n_eff.get(kpi.signal, 0.0) for r in present)
            values[kpi.name], errors[kpi.name] = kpi.statistic(parts, n_eff)
    return Kpis(values, errors, _units(curvature))


def kpis_of(motions: Sequence[Motion | None], options: KpiOptions = KpiOptions()) -> Kpis:
    """The KPIs pooled over ``motions`` (one per drive; None: a failed run)."""
    return pooled_kpis([None if m is None else signals_of(m, options) for m in motions])


def reversal_rate(rows: Sequence[Signals]) -> tuple[float | None, float | None]:
    """Steering reversals per km driven, and its Poisson standard error √N / km."""
    counts = [r.reversals for r in rows if r.reversals is not None]
    km = sum(r.km for r in rows)
    if len(counts) < len(rows) or km <= 0:
        return None, None
    return sum(counts) / km, math.sqrt(sum(counts)) / km


@dataclass(frozen=True)
class Change:
    """A KPI's change start → tuned: in its unit and in %, its standard error and whether
    it is within ``NOISE_SIGMAS`` of them (None where either side is not computable)."""

    delta: float | None
    percent: float | None
    std_error: float | None
    within_noise: bool | None


# per RMS KPI's signal, one drive's paired x_t² − x_s² and its effective samples
Paired = dict[str, tuple[np.ndarray, float]]


def paired_squares(start: Signals, tuned: Signals) -> Paired:
    """x_t² − x_s² of each RMS KPI's signal on one drive (start and tuned share its
    samples), with that series' own n/τ."""
    out: Paired = {}
    for kpi in (k for k in KPIS if k.statistic is rms):
        a, b = start.series[kpi.signal], tuned.series[kpi.signal]
        if a is not None and b is not None and a.size:
            diff = b * b - a * a
            out[kpi.signal] = diff, diff.size / autocorrelation_time(diff)
    return out


def paired_square_error(paired: Sequence[Paired], signal: str) -> float | None:
    """The standard error of MS_t − MS_s pooled over the drives (None: not paired)."""
    if not paired or any(signal not in p for p in paired):
        return None
    pooled = np.concatenate([p[signal][0] for p in paired])
    n_eff = sum(p[signal][1] for p in paired)
    return math.sqrt(float(pooled.var()) / n_eff) if np.any(pooled) else 0.0


def change(kpi: Kpi, start: Kpis, tuned: Kpis, paired: Sequence[Paired]) -> Change:
    """The change of ``kpi``; an RMS KPI with its ``paired`` squares gets the paired
    standard error, the others √(se_s² + se_t²), which overstates the noise of a change on
    the same drive."""
    a, b = start.values[kpi.name], tuned.values[kpi.name]
    if a is None or b is None:
        return Change(None, None, None, None)
    square = paired_square_error(paired, kpi.signal) if kpi.statistic is rms else None
    if square is not None:  # RMS_t − RMS_s = (MS_t − MS_s) / (RMS_t + RMS_s)
        se = square / (a + b) if a + b > 0 else 0.0
    else:
        se = math.hypot(start.std_errors[kpi.name] or 0.0, tuned.std_errors[kpi.name] or 0.0)
    delta = b - a
    percent = 100.0 * delta / abs(a) if a != 0 else None
    return Change(delta, percent, se, bool(abs(delta) <= NOISE_SIGMAS * se))


@dataclass(frozen=True)
class KpiReport:
    """The three rows of a drive or a campaign and the change start → tuned of each KPI."""

    start: Kpis
    tuned: Kpis
    recorded: Kpis
    changes: dict[str, Change]

    def to_dict(self) -> dict[str, Any]:
        """The result document's ``kpis`` section (docs/kpis.md)."""
        return {
            "start": self.start.values,
            "tuned": self.tuned.values,
            "recorded": self.recorded.values,
            "units": self.tuned.units,
            "definitions": self.tuned.definitions,
            "std_error": {
                "start": self.start.std_errors,
                "tuned": self.tuned.std_errors,
                "recorded": self.recorded.std_errors,
            },
            "change": {
                name: {
                    "delta": c.delta,
                    "percent": c.percent,
                    "std_error": c.std_error,
                    "within_noise": c.within_noise,
                }
                for name, c in self.changes.items()
            },
        }


def _run_signals(
    drive: DriveLog,
    run: Any,
    component: str,
    heading: np.ndarray,
    options: KpiOptions,
    settings: Any,
) -> Signals | None:
    """A run's signals, None for a failed run (non-finite states)."""
    if getattr(run, "failure", None) is not None or not np.all(np.isfinite(run.states)):
        return None
    series = series_of(run, component, settings)
    scale = steer_scale(component, settings)
    return signals_of(motion_of(drive, series, heading, scale), options)


def report(
    start: Sequence[Signals | None],
    tuned: Sequence[Signals | None],
    recorded: Sequence[Signals],
) -> KpiReport:
    """The three rows pooled over the drives' signals, and the changes."""
    first, last = pooled_kpis(start), pooled_kpis(tuned)
    paired = [
        paired_squares(a, b)
        for a, b in zip(start, tuned, strict=True)
        if a is not None and b is not None
    ]  # a failed run has no KPIs, so its drive's pairing is never asked for
    changes = {kpi.name: change(kpi, first, last, paired) for kpi in KPIS}
    return KpiReport(first, last, pooled_kpis(recorded), changes)


def drive_reports(
    drives: Sequence[DriveLog],
    runs_start: Sequence[Any],
    runs_tuned: Sequence[Any],
    component: str,
    options: KpiOptions = KpiOptions(),
    settings: Any = None,
) -> tuple[list[KpiReport], KpiReport]:
    """Each drive's report and the one pooled over them, from the start and tuned runs'
    traces (of the component with ``settings``; None: its defaults); every signal and its
    τ is computed once, for both."""
    start, tuned, recorded = [], [], []
    for drive, a, b in zip(drives, runs_start, runs_tuned, strict=True):
        heading = reference_heading(drive)
        start.append(_run_signals(drive, a, component, heading, options, settings))
        tuned.append(_run_signals(drive, b, component, heading, options, settings))
        motion = recorded_motion(drive, component, heading, settings)
        recorded.append(signals_of(motion, options))
    each = [report([a], [b], [r]) for a, b, r in zip(start, tuned, recorded, strict=True)]
    return each, (each[0] if len(each) == 1 else report(start, tuned, recorded))


def kpi_report(
    drives: Sequence[DriveLog],
    runs_start: Sequence[Any],
    runs_tuned: Sequence[Any],
    component: str,
    options: KpiOptions = KpiOptions(),
    settings: Any = None,
) -> KpiReport:
    """The recording's, the start parameters' and the tuned parameters' KPIs pooled over
    ``drives`` (one drive: its own), from each run's trace."""
    return drive_reports(drives, runs_start, runs_tuned, component, options, settings)[1]


def worst_drives(reports: Sequence[KpiReport]) -> dict[str, dict[str, float | int] | None]:
    """Per KPI, the drive (its index among ``reports``, one per drive) where it got worst
    from start to tuned: the largest rise in %, outside the noise (None: it rose on none)."""
    out: dict[str, dict[str, float | int] | None] = {}
    for name in NAMES:
        rises = [
            (c.percent, i)
            for i, r in enumerate(reports)
            if (c := r.changes[name]).percent is not None and c.percent > 0 and not c.within_noise
        ]
        percent, drive = max(rises, default=(None, None))
        out[name] = None if drive is None else {"drive": drive, "percent": percent}
    return out

"""Upper limits on KPIs that every tuner respects: an augmented Lagrangian around the cost.

"Match the recording, but keep the lateral jerk under 2.5 m/s³": each limit gₗ(θ) ≤ Lₗ holds
on every drive (so also pooled: a pooled max or RMS is never above the largest drive's).
The tuners minimise the augmented cost

    J(θ) + Σ_{l,i} J₀/(2ρ) · max(0, λ_{l,i} + ρ (s_{l,i}(θ) − b_{l,i})/Lₗ − ρ)²

(Powell–Hestenes–Rockafellar, J₀ the start's J so that the penalty is in the cost's unit;
J and J₀ are the KPI objective's for ``--objective kpi``, :mod:`.objective`),
s the KPI's smooth surrogate (:mod:`.explain.surrogates`) and b its bias s − g at the last
round's weights. Each term is one more residual √(J₀/(2ρ)) max(0, …) of its drive, added
where a drive's run is reduced (:meth:`.evaluate.DriveResult.of`), so costs, residuals,
gradients, Jacobians and normal equations carry it alike: a gradient tuner's derivatives
stay exact, a derivative-free tuner sees the same cost. Between rounds (each a whole tune,
warm-started) λ ← max(0, λ + ρ (g/L − 1)) and ρ grows tenfold while the worst violation
does not fall by four; the rounds end when every limit holds to half of :data:`TOLERANCE`
and J has settled, or the round ended by its own rule with the multipliers its update
keeps (a KKT point), or at once when that holds after a round with every λ = 0 that ran to
its tuner's end (its J is then no more than the limited optimum's). A limit that cannot be
met ends with the least-violating weights found and says so.

A round with a limit priced (some λ > 0) only refines the last one's point under
multipliers and biases the next round moves, so a descent's round (lm, gd, ml:
``TunerSpec.descent``) ends at an inner tolerance (:func:`stalled`, the inexact inner
solves of an augmented Lagrangian) rather than its own: on a max-type limit its best creeps
along the limit's edge, where the smooth max's curvature, which Gauss–Newton leaves out,
keeps the steps short (Autoware's MPC within a steering-rate limit: one round spent 190
runs for 0.1 % of J). An unpriced round runs to its tuner's end: it is the plain tuning,
whose plateaus a tuner leaves again.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .components import get_component
from .errors import ConfigError
from .explain.kpis import (
    DEFAULT_OPTIONS,
    NAMES,
    KpiOptions,
    reference_heading,
    series_of,
    steer_scale,
)
from .explain.surrogates import KPI_BY_NAME, smooth_kpi, smooth_kpis_of_run
from .objective import objective_value
from .sim import ClosedLoopRun, content_id

if TYPE_CHECKING:
    from .drive import DriveLog
    from .problem import TuningProblem
    from .tuning import IterationInfo, SettleRule, TuningResult

TOLERANCE = 0.01  # a limit is met when its KPI is at most 1 % above it
TEMPERATURE = 0.01  # τ of the smooth max and p95, as a share of the limit
RHO_START = 1000.0
RHO_GROWTH = 10.0
SETTLED = 1e-3  # J has settled when a round changes it by less than this share
MAX_ROUNDS = 8
STEADY = 0.05  # multipliers have settled when a round's update moves each by less than this share
INNER_WINDOW = 5  # iterations over which a round's stall is judged
INNER_SETTLED = 1e-4  # a round has stalled when its best fell by less than this share
EDGE = 1e-6  # how far inside its bounds a round starts a weight the last ended on
COUNTED = ("steering_reversals_per_km",)  # counts of events: no gradient, no surrogate


@dataclass(frozen=True)
class Limit:
    """An upper limit on one KPI (:data:`.explain.kpis.NAMES`), in its SI unit."""

    name: str
    value: float

    def __post_init__(self) -> None:
        if self.name not in NAMES:
            raise ConfigError(f"no KPI {self.name!r} to limit; KPIs: {', '.join(NAMES)}")
        if self.name in COUNTED:
            raise ConfigError(
                f"{self.name} counts events and has no gradient: it cannot be a limit "
                "(limit steering_rate_rms or steering_rate_max instead)"
            )
        if not (math.isfinite(self.value) and self.value > 0):
            raise ConfigError(f"limit {self.name} must be a positive number, got {self.value}")


def parse_limit(text: str) -> Limit:
    """``NAME=VALUE`` (the CLI's ``--limit``)."""
    name, sep, value = text.partition("=")
    if not sep:
        raise ConfigError(f"--limit takes NAME=VALUE, got {text!r}")
    try:
        number = float(value)
    except ValueError:
        raise ConfigError(f"--limit {name.strip()}: {value!r} is not a number") from None
    return Limit(name.strip(), number)


def limits_from(table: Mapping[str, Any]) -> tuple[Limit, ...]:
    """A config's ``[limits]``: KPI name = upper limit."""
    if not isinstance(table, Mapping):
        raise ConfigError("[limits] must be a table of KPI = upper limit")
    out = []
    for name, value in table.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"limits.{name} must be a number, got {value!r}")
        out.append(Limit(name, float(value)))
    return tuple(out)


def merged(*groups: Sequence[Limit]) -> tuple[Limit, ...]:
    """Limits by name, a later group's replacing an earlier's (the CLI over the config)."""
    by_name: dict[str, Limit] = {}
    for group in groups:
        by_name.update({limit.name: limit for limit in group})
    return tuple(by_name.values())


@dataclass(frozen=True)
class Term:
    """One limit on one drive (by :func:`.sim.content_id`): its multiplier λ ≥ 0 and the
    surrogate's bias b at the last round's weights, in the KPI's unit."""

    limit: Limit
    drive: str
    multiplier: float = 0.0
    bias: float = 0.0


@dataclass(frozen=True)
class Penalty:
    """The augmented Lagrangian's terms, penalty parameter ρ and unit J₀, as every
    evaluation of one round adds them (see the module docstring)."""

    terms: tuple[Term, ...]
    rho: float
    scale: float
    component: str
    options: KpiOptions = DEFAULT_OPTIONS
    settings: Any = None  # the component's (its steering's unit; None: its defaults)

    def rows(self, drive: DriveLog) -> int:
        """How many residuals the penalty appends to ``drive``'s (one per term of it)."""
        key = content_id(drive)
        return sum(term.drive == key for term in self.terms)

    def residuals(
        self, drive: DriveLog, states: np.ndarray, sensitivities: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The drive's penalty residuals and their Jacobian ∂/∂θ (with sensitivities
        dxₜ/dθ, n×channels×P); a failed run's residuals are +inf."""
        key = content_id(drive)
        terms = [term for term in self.terms if term.drive == key]
        width = None if sensitivities is None else sensitivities.shape[-1]
        jac = None if width is None else np.zeros((len(terms), width))
        if not np.all(np.isfinite(states)):
            return np.full(len(terms), np.inf), jac
        wanted = [(t.limit.name, TEMPERATURE * t.limit.value) for t in terms]
        kpis = smooth_kpis_of_run(
            wanted, drive, states, sensitivities, self.component, self.options, self.settings
        )
        root = math.sqrt(self.scale / (2.0 * self.rho))
        out = np.zeros(len(terms))
        for row, (term, (kpi, ds)) in enumerate(zip(terms, kpis, strict=True)):
            limit = term.limit
            inside = term.multiplier + self.rho * ((kpi.value - term.bias) / limit.value - 1.0)
            if inside <= 0:
                continue
            out[row] = root * inside
            if jac is not None and ds is not None:
                jac[row] = root * self.rho / limit.value * ds
        return out, jac


def measured(
    limits: Sequence[Limit],
    drives: Sequence[DriveLog],
    runs: Sequence[ClosedLoopRun],
    component: str,
    options: KpiOptions = DEFAULT_OPTIONS,
    settings: Any = None,
) -> dict[tuple[str, str], tuple[float, float]]:
    """(exact KPI, surrogate) of each limit on each drive's run (of the component with
    ``settings``), keyed by (name, drive id); a failed run's are +inf."""
    scale = steer_scale(component, settings)
    out = {}
    for drive, run in zip(drives, runs, strict=True):
        key = content_id(drive)
        if run.failure is not None or not np.all(np.isfinite(run.states)):
            out.update({(limit.name, key): (math.inf, math.inf) for limit in limits})
            continue
        series, heading = series_of(run, component, settings), reference_heading(drive)
        for limit in limits:
            tau = TEMPERATURE * limit.value
            kpi = smooth_kpi(limit.name, drive, series, heading, tau, options, scale)
            out[(limit.name, key)] = (kpi.exact, kpi.value)
    return out


def violation(
    limits: Sequence[Limit], values: Mapping[tuple[str, str], tuple[float, float]]
) -> float:
    """The worst relative excess g/L − 1 over limits and drives (≤ 0: all met)."""
    by_name = {limit.name: limit.value for limit in limits}
    return max(exact / by_name[name] - 1.0 for (name, _), (exact, _) in values.items())


def limits_section(
    limits: Sequence[Limit],
    drives: Sequence[DriveLog],
    runs: Sequence[ClosedLoopRun],
    component: str,
    multipliers: Mapping[str, float] | None = None,
    settings: Any = None,
) -> dict[str, dict[str, Any]]:
    """The result's ``limits``: per limit its value (the largest over the drives, a limit
    holding on each), whether it is active (its multiplier positive, or the value within
    :data:`TOLERANCE` of it) and violated (more than that above it)."""
    values = measured(limits, drives, runs, component, settings=settings)
    curvature = "steer" not in get_component(component).channel_names  # κ is the effort
    out = {}
    for limit in limits:
        worst = max(exact for (name, _), (exact, _) in values.items() if name == limit.name)
        near = abs(worst / limit.value - 1.0) <= TOLERANCE
        out[limit.name] = {
            "limit": limit.value,
            "value": worst,
            "unit": KPI_BY_NAME[limit.name].unit_for(curvature),
            "active": bool(near or (multipliers or {}).get(limit.name, 0.0) > 0),
            "violated": bool(not worst <= limit.value * (1.0 + TOLERANCE)),
        }
    return out


def broken(section: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The limits a result breaks, in words."""
    return [
        f"{name} = {entry['value']:.4g} {entry['unit']} > {entry['limit']:.4g}"
        for name, entry in section.items()
        if entry["violated"]
    ]


class _Relay:
    """The rounds' iterations as one run: numbered on, with the runs spent before."""

    def __init__(self, callback: Callable[[IterationInfo], None] | None) -> None:
        self.callback, self.nit, self.nfev = callback, 0, 0

    def __call__(self, info: IterationInfo) -> None:
        if self.callback is not None:
            self.callback(
                dataclasses.replace(
                    info,
                    iteration=self.nit + info.iteration,
                    evaluations=self.nfev + info.evaluations,
                )
            )


def tune_within(
    problem: TuningProblem,
    tune_round: Callable[
        [TuningProblem, Callable[[IterationInfo], None], SettleRule | None], TuningResult
    ],
    callback: Callable[[IterationInfo], None] | None,
) -> TuningResult:
    """Tune ``problem`` (with its ``limits``) by rounds of the augmented Lagrangian, each
    ``tune_round(problem with the round's penalty, callback)`` from the last round's
    weights. The result is the round with the lowest J among those within the limits, else
    the least-violating one; its J and runs are the plain cost's, its ``extra`` has
    ``limits`` (:func:`limits_section`) and ``limit_rounds``."""
    from .tuning import Status

    started = time.perf_counter()
    limits, drives, component = problem.limits, problem.drives, problem.component
    settings = problem.settings
    plain = dataclasses.replace(problem, limits=(), penalty=None)
    start = plain.evaluate(plain.bounds.p0)
    scale = objective_value(plain, start)
    values = measured(limits, drives, start, component, settings=settings)
    terms = [Term(limit, content_id(d)) for limit in limits for d in drives]
    terms = [dataclasses.replace(t, bias=values[_key(t)][1] - values[_key(t)][0]) for t in terms]
    relay = _Relay(callback)
    relay.nfev = len(start)
    rho, weights = RHO_START, plain.bounds.p0
    rounds: list[TuningResult] = []
    report: list[dict[str, Any]] = []
    for index in range(MAX_ROUNDS):
        penalty = Penalty(tuple(terms), rho, scale, component, settings=settings)
        bounds = dataclasses.replace(plain.bounds, p0=weights)
        round_problem = dataclasses.replace(plain, bounds=bounds, penalty=penalty)
        # priced, a round refines the last; unpriced, it is the plain tuning plus a penalty
        # and runs to its tuner's own end (a plateau it would leave is no stall to stop at)
        priced = any(t.multiplier > 0 for t in terms)
        result = tune_round(round_problem, relay, stalled if priced else None)
        relay.nit, relay.nfev = relay.nit + result.nit, relay.nfev + result.nfev
        rounds.append(result)
        weights = inside(result.weights, plain.bounds.p_min, plain.bounds.p_max)
        values = measured(limits, drives, result.runs_final, component, settings=settings)
        worst = violation(limits, values)
        cost = objective_value(plain, result.runs_final)
        report.append(
            {
                "round": index, "rho": rho, "cost": cost, "violation": worst,
                "nfev": result.nfev, "settled": "settled" in result.extra,
            }
        )  # fmt: skip
        if result.status == Status.STOPPED or "cluster_lost" in result.extra:
            break
        # with every λ = 0 a round that converged minimised J + a penalty that is 0 wherever
        # the limits hold, so its J is no more than the limited optimum's: met, it is the answer
        unpriced = not priced and result.status == Status.DONE
        settled = index > 0 and abs(cost - report[-2]["cost"]) <= SETTLED * report[-2]["cost"]
        updated = [_updated(t, values[_key(t)], rho) for t in terms]
        # a round that ended by its own rule with the limits priced at multipliers its own
        # update keeps: the point of a limited optimum (KKT: stationary, feasible, and each
        # multiplier as its limit's excess leaves it)
        steady = (
            priced
            and result.status == Status.DONE
            and all(_steady(old, new) for old, new in zip(terms, updated, strict=True))
        )
        if worst <= TOLERANCE / 2 and (unpriced or settled or steady):
            break
        terms = updated
        if index > 0 and worst > max(0.25 * report[-2]["violation"], TOLERANCE / 2):
            rho *= RHO_GROWTH
    met = [i for i, r in enumerate(report) if r["violation"] <= TOLERANCE]
    if met:
        chosen = min(met, key=lambda i: report[i]["cost"])
    else:
        chosen = min(range(len(report)), key=lambda i: report[i]["violation"])
    multipliers = {
        limit.name: max(t.multiplier for t in terms if t.limit == limit) for limit in limits
    }
    section = limits_section(
        limits, drives, rounds[chosen].runs_final, component, multipliers, settings
    )
    elapsed = time.perf_counter() - started
    return _joined(rounds, chosen, start, section, report, elapsed, len(start))


def stalled(history: Sequence[tuple[int, float, float]]) -> bool:
    """A round's inner tolerance: its best augmented cost fell by less than
    :data:`INNER_SETTLED` of itself over the last :data:`INNER_WINDOW` iterations. The
    rounds' own tests decide the answer, so a round need not crawl on to its tuner's
    tolerance under multipliers and biases the next round moves."""
    if len(history) <= INNER_WINDOW:
        return False
    before, now = history[-1 - INNER_WINDOW][2], history[-1][2]
    return before - now <= INNER_SETTLED * abs(now)


def _steady(old: Term, new: Term) -> bool:
    """Whether a round's update moved the term's multiplier by less than :data:`STEADY`."""
    return abs(new.multiplier - old.multiplier) <= STEADY * max(new.multiplier, old.multiplier)


def inside(p: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """``p`` just inside its bounds (a start must be strictly within them; a tuner may end
    on one): :data:`EDGE` of the span, or of the bound itself for a positive one."""
    span = upper - lower
    lo = np.where(lower > 0, lower * (1 + EDGE), lower + EDGE * span)
    return np.clip(p, lo, upper - EDGE * span)


def _key(term: Term) -> tuple[str, str]:
    return term.limit.name, term.drive


def _updated(term: Term, value: tuple[float, float], rho: float) -> Term:
    """The term for the next round: λ ← max(0, λ + ρ (g/L − 1)), the bias s − g at the
    round's weights; unchanged after a failed run (no KPI)."""
    exact, smooth = value
    if not math.isfinite(exact):
        return term
    step = rho * (exact / term.limit.value - 1.0)
    return dataclasses.replace(
        term, multiplier=max(0.0, term.multiplier + step), bias=smooth - exact
    )


def _joined(
    rounds: Sequence[TuningResult],
    chosen: int,
    start: Sequence[ClosedLoopRun],
    section: dict[str, dict[str, Any]],
    report: list[dict[str, Any]],
    wall_s: float,
    start_runs: int,
) -> TuningResult:
    """The chosen round's result as the whole run's: counts and history of every round,
    the plain J, and a status that is never a success with a limit broken."""
    from .tuning import Status

    best = rounds[chosen]
    broke = broken(section)
    active = [name for name, entry in section.items() if entry["active"] and not entry["violated"]]
    stopped = any(r.status == Status.STOPPED for r in rounds)
    if broke:
        status = Status.STOPPED if stopped else Status.LIMITS
        message = (
            f"the limits cannot be met: {'; '.join(broke)}; kept the least-violating "
            f"weights found (round {chosen + 1} of {len(rounds)})"
        )
    else:
        status = Status.STOPPED if stopped else best.status
        said = f"active limit: {', '.join(active)}" if active else "no limit active"
        message = f"{best.message}; within the limits ({said}; round {chosen + 1} of {len(rounds)})"
    return dataclasses.replace(
        best,
        initial_weights=rounds[0].initial_weights,
        cost_initial=float(sum(run.cost for run in start)),
        cost_final=float(sum(run.cost for run in best.runs_final)),
        deviations_initial=rounds[0].deviations_initial,
        runs_initial=list(start),
        status=status,
        message=message,
        nit=sum(r.nit for r in rounds),
        nfev=start_runs + sum(r.nfev for r in rounds),
        njev=sum(r.njev for r in rounds),
        wall_s=wall_s,
        history=_history(rounds),
        extra={**best.extra, "limits": section, "limit_rounds": report},
    )


def _history(rounds: Sequence[TuningResult]) -> list[tuple[int, float, float]]:
    out: list[tuple[int, float, float]] = []
    for result in rounds:
        offset = len(out)
        out += [(offset + i, cost, best) for i, cost, best in result.history]
    return out

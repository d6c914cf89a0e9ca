"""Tuned weights explained in words: bounds, what the drive determines, what matters, noise.

:func:`diagnose` turns a finished tuning into sentences a calibration engineer
reads (C2): ``warnings`` for a weight on or near a bound (position within
``NEAR_BOUND`` of the bound range in log p) and for a cost decrease below what
fitting k free weights to noise explains (E[ΔJ] ≈ k·σ², σ² = J/M_eff over the
M_eff effective residual rows, the informative rows over their autocorrelation
time); ``explanations`` for the range of each free weight
that keeps J within 1 % of J*, and the weight that matters most.

The ranges start from the Gauss–Newton quadratic of the identifiability report:
along the profile direction G[:, i]/G_ii of a determined weight (G = (JᵣᵀJᵣ)⁺,
the others re-adjusted), J ≈ J* + t²/G_ii; along the null direction of an undetermined
one, J does not change to second order and only the bounds limit it. Neither is
trusted: each range is checked by real closed-loop runs at fractions of its ends,
all in one batch of at most ``BUDGET`` weight sets, and only what they confirm is
said.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..evaluate.evaluator import Evaluator
from ..problem import TuningProblem
from ..sim import Stopped
from .identifiability import informative_rows

NEAR_BOUND = 0.03  # share of log(p_max/p_min) within which a weight is "near" a bound
ON_BOUND = 1e-3  # ... and "on" it
FIT = 0.01  # a weight "fits" while J stays within 1 % of J*
STEP = 0.10  # importance: J's rise when one weight alone changes by 10 %
BUDGET = 64  # most weight sets the checks may evaluate (one closed-loop run per drive each)
_GRID_MAX = 6  # checked points per range end: 1, 1/2, 1/4, … of the end

Costs = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Diagnosis:
    """Sentences for the engineer, and the structured ``details`` they were made from."""

    warnings: tuple[str, ...]
    explanations: tuple[str, ...]
    details: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "warnings": list(self.warnings),
            "explanations": list(self.explanations),
            **self.details,
        }


def evaluator_costs(evaluator: Evaluator, should_stop: Callable[[], bool]) -> Costs:
    """J of many weight sets (m×5) on the evaluator's drives, in one batch; raises Stopped
    (before any run once stopped)."""

    def costs(weights: np.ndarray) -> np.ndarray:
        if should_stop():
            raise Stopped
        return np.array([e.cost for e in evaluator.evaluate(weights, should_stop=should_stop)])

    return costs


def _fmt(value: float) -> str:
    return f"{value:.3g}"


@dataclass(frozen=True, eq=False)
class _Free:
    """The free weights at the tuned point, in log p, with the report's directions."""

    names: list[str]
    index: np.ndarray  # positions among the five weights
    log_p: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    dirs: np.ndarray  # row i: direction in log p with dirs[i, i] = 1
    determined: np.ndarray  # all False when the report is unavailable
    undetermined: frozenset[str]
    reach: np.ndarray  # quadratic estimate of the 1 % reach along dirs[i] (log p)


_ZERO = np.finfo(float).tiny  # where a weight on a bound of 0 is taken to be, in log p


def _log(values: np.ndarray) -> np.ndarray:
    """log, with −∞ for a bound of 0 (a plant's dead time or lag) and no warning."""
    with np.errstate(divide="ignore"):
        return np.log(values)


def _free(problem: TuningProblem, p: np.ndarray, ident: Mapping[str, Any], j: float) -> _Free:
    """Directions to check: the profile G[:, i]/G_ii of a determined weight (G = (JᵣᵀJᵣ)⁺,
    reach √(0.01 J G_ii)), the null-space projection of eᵢ of an undetermined one."""
    free = problem.free_mask
    names = [n for n, f in zip(problem.names, free, strict=True) if f]
    k = len(names)
    dirs, determined, reach = np.eye(k), np.zeros(k, dtype=bool), np.full(k, np.inf)
    undetermined: frozenset[str] = frozenset()
    if ident.get("available"):
        undetermined = frozenset(ident["not_identifiable"])
        null = np.array([[v[n] for n in names] for v in ident["null_directions"]]).reshape(-1, k)
        gram = np.asarray(ident["inverse_gram_log"], dtype=float)  # J's curvature, not noise
        for i, name in enumerate(names):
            if name in undetermined:
                along = null.T @ null[:, i]
                dirs[i] = along / along[i]
            else:
                determined[i] = True
                dirs[i] = gram[:, i] / gram[i, i]
                reach[i] = np.sqrt(FIT * j * gram[i, i])
    return _Free(
        names=names,
        index=np.flatnonzero(free),
        log_p=_log(np.maximum(p[free], _ZERO)),  # a weight on a bound of 0: just above it
        lo=_log(problem.bounds.p_min[free]),
        hi=_log(problem.bounds.p_max[free]),
        dirs=dirs,
        determined=determined,
        undetermined=undetermined,
        reach=reach,
    )


def _check_sets(
    w: _Free, p: np.ndarray, grid: int
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Weight sets to run: each weight ±10 % alone, then 1, 1/2, 1/4, … of each range end."""
    fractions = 0.5 ** np.arange(grid)
    ends = np.zeros((len(w.names), 2))
    sets = []
    for g in w.index:
        for side in (1, -1):
            moved = p.copy()
            moved[g] *= 1.0 + side * STEP
            sets.append(moved)
    for i in range(len(w.names)):
        for j, side in enumerate((1, -1)):
            # weight i may go to its own bound; the others moving along stop at theirs
            extent = w.hi[i] - w.log_p[i] if side > 0 else w.log_p[i] - w.lo[i]
            ends[i, j] = min(extent, 2.0 * w.reach[i]) if w.determined[i] else extent
            for f in fractions:
                moved = p.copy()
                with np.errstate(invalid="ignore"):  # an unbounded end (log 0) times 0
                    step = np.where(w.dirs[i] != 0.0, side * f * ends[i, j] * w.dirs[i], 0.0)
                path = w.log_p + step
                moved[w.index] = np.exp(np.clip(path, w.lo, w.hi))
                sets.append(moved)
    return sets, fractions, ends


def _ranges(
    values: np.ndarray, w: _Free, fractions: np.ndarray, ends: np.ndarray, limit: float
) -> tuple[np.ndarray, np.ndarray]:
    """J's rise for ±10 % of each weight alone, and the checked reach (log p) of each side."""
    k = len(w.names)
    alone = values[: 2 * k].reshape(k, 2)
    rise = np.where(np.isfinite(alone), alone, np.inf).max(axis=1)
    runs = values[2 * k :].reshape(k, 2, len(fractions))
    reach = np.zeros((k, 2))
    for i in range(k):
        for j in range(2):
            ok = np.isfinite(runs[i, j]) & (runs[i, j] <= limit)
            # the farthest point such that it and every nearer one fit
            passing = [f for n, f in enumerate(fractions) if ok[n:].all()]
            farthest = max(passing, default=0.0)  # 0, not 0·∞, for a weight on a bound of 0
            reach[i, j] = farthest * ends[i, j] if farthest > 0 else 0.0
    return rise, reach


def _range_sentence(w: _Free, i: int, low: float, high: float) -> str:
    name = w.names[i]
    others = [w.names[j] for j in range(len(w.names)) if j != i and abs(w.dirs[i, j]) > 1e-3]
    span = f"anything from {_fmt(low)} to {_fmt(high)} fits within 1 % of the cost"
    if name in w.undetermined:
        along = f", with {', '.join(others)} moving along" if others else ""
        return f"{name} is not determined by this drive: {span}{along}."
    if w.determined[i]:
        adjusted = ", the others re-adjusted" if others else ""
        return f"{name} is determined by this drive: {span}{adjusted}."
    return f"{name}: {span} (moved alone)."


def _bound_warning(
    name: str, value: float, side: str, bound: float, on: bool, undetermined: bool
) -> str:
    head = f"{name} = {_fmt(value)} is {'on' if on else 'near'} its {side} bound ({_fmt(bound)})"
    if undetermined:
        return (
            f"{head}, where the tuner drifted because the drive does not determine it: "
            f"hold {name} at a value you trust."
        )
    if side == "upper":
        return (
            f"{head}: the drive wants more of it than the bounds allow; widen the upper bound "
            f"or hold {name}."
        )
    return (
        f"{head}: the drive wants less of it than the bounds allow; lower the lower bound "
        f"or hold {name}."
    )


def _bounds(
    problem: TuningProblem, p: np.ndarray, w: _Free
) -> tuple[list[str], list[dict[str, Any]]]:
    """(a): free parameters within NEAR_BOUND of a bound, in log p (linearly for a plant's
    dead time or lag, whose lower bound is 0)."""
    b = problem.bounds
    linear = ~problem.log_mask[w.index]
    lo, hi = b.p_min[w.index], b.p_max[w.index]
    with np.errstate(divide="ignore", invalid="ignore"):
        position = np.where(linear, (p[w.index] - lo) / (hi - lo), (w.log_p - w.lo) / (w.hi - w.lo))
    warnings, found = [], []
    for i, (name, g) in enumerate(zip(w.names, w.index, strict=True)):
        for side, gap in (("upper", 1.0 - position[i]), ("lower", position[i])):
            if gap > NEAR_BOUND:
                continue
            bound = float((problem.bounds.p_max if side == "upper" else problem.bounds.p_min)[g])
            on = bool(gap <= ON_BOUND)
            warnings.append(_bound_warning(name, p[g], side, bound, on, name in w.undetermined))
            found.append({"weight": name, "side": side, "on": on, "bound": bound})
    return warnings, found


def _noise(
    problem: TuningProblem,
    cost_initial: float,
    cost_final: float,
    k: int,
    ident: Mapping[str, Any],
) -> tuple[list[str], dict[str, Any]]:
    """(d): fitting k weights to pure noise lowers J by ≈ k·σ² (σ² = J/M_eff) on its own.

    M_eff is the identifiability report's effective number of rows (the informative
    rows over the residuals' autocorrelation time): correlated noise is fitted by
    fewer, longer swings, each absorbing τ times as much of J.
    """
    rows = int(informative_rows(problem.drives, problem.simulation.channels).sum())
    effective = float(ident.get("effective_rows", rows)) if ident.get("available") else rows
    sigma2 = cost_final / effective if effective else float("nan")
    expected, gain = k * sigma2, cost_initial - cost_final
    below = bool(gain < expected)
    warnings = []
    if gain <= 0:
        warnings.append("The tuning did not lower the cost: the start weights are kept.")
    elif below:
        warnings.append(
            f"The tuning lowered the cost by {_fmt(gain)} ({100 * gain / cost_initial:.2g} %), "
            f"less than fitting {k} free weights to noise alone would (about {k}·σ² = "
            f"{_fmt(expected)}, σ² = J/M over M = {_fmt(effective)} effective residuals of "
            f"{rows}): the drive does not support the tuned weights over the start weights."
        )
    return warnings, {
        "gain": float(gain),
        "expected_from_noise": float(expected),
        "sigma2": float(sigma2),
        "rows": rows,
        "effective_rows": float(effective),
        "free": k,
        "below_noise": below,
    }


# a knot nearest (hat ≥ ½) to fewer samples than this has "no samples near it"
_KNOT_SAMPLES = 10


def knot_warnings(problem: TuningProblem) -> list[str]:
    """A warning for each speed knot that too few samples of the drives act on: its weights
    are then tuned on almost nothing, whatever the identifiability numbers say."""
    speeds = problem.schedule.speeds
    if not speeds:
        return []
    v = np.concatenate([d.v for d in problem.drives])
    nearest = (problem.schedule.hats(v) >= 0.5).sum(axis=0)
    out = []
    for speed, samples in zip(speeds, nearest, strict=True):
        if samples < _KNOT_SAMPLES:
            out.append(
                f"The knot at {speed:g} m/s has almost no samples near it ({samples} nearer to it"
                f" than to any other knot; the drives span {v.min():.3g} to {v.max():.3g} m/s):"
                " its weights are not determined by these drives; hold them or add drives at"
                " that speed."
            )
    return out


def diagnose(
    problem: TuningProblem,
    weights: np.ndarray,
    cost_initial: float,
    cost_final: float,
    ident: Mapping[str, Any],
    costs: Costs | None,
    budget: int = BUDGET,
) -> Diagnosis:
    """Explain ``weights`` tuned on ``problem`` (J: ``cost_initial`` → ``cost_final``).

    ``ident`` is the identifiability report at ``weights``; ``costs`` evaluates J of
    weight sets (m×5) in one batch and may raise Stopped, which leaves the checked
    ranges and the importance out (and says so); None skips them.
    """
    p = np.asarray(weights, dtype=float)
    w = _free(problem, p, ident, cost_final)
    k = len(w.names)
    grid = int(np.clip((budget - 2 * k) // (2 * k), 1, _GRID_MAX))
    sets, fractions, ends = _check_sets(w, p, grid)
    values = None
    if costs is not None and cost_final > 0:
        try:
            values = np.asarray(costs(np.array(sets)), dtype=float)
        except Stopped:
            values = None
    warnings, bounds = _bounds(problem, p, w)
    warnings = warnings + knot_warnings(problem)
    explanations: list[str] = []
    if not ident.get("available"):
        explanations.append(
            "Which weights this drive determines is not known: "
            f"{ident.get('reason', 'no identifiability report')}."
        )
    elif ident["rank"] < k:
        explanations.append(
            f"This drive determines {ident['rank']} of the {k} directions of the free weights; "
            f"along the other {k - ident['rank']} the cost does not change."
        )
    per_weight: dict[str, Any] = {
        name: {
            "value": float(p[g]),
            "determined": bool(w.determined[i]) if ident.get("available") else None,
        }
        for i, (name, g) in enumerate(zip(w.names, w.index, strict=True))
    }
    details: dict[str, Any] = {"checked": values is not None, "evaluations": 0}
    if values is not None:
        details["evaluations"] = len(sets) * len(problem.drives)
        rise, reach = _ranges(values, w, fractions, ends, cost_final * (1.0 + FIT))
        rise = rise / cost_final - 1.0
        for i, name in enumerate(w.names):
            low, high = np.exp(w.log_p[i] - reach[i, 1]), np.exp(w.log_p[i] + reach[i, 0])
            low = 0.0 if low < 1e3 * _ZERO else low  # from its bound of 0
            per_weight[name]["fits_within_1pct"] = [float(low), float(high)]
            per_weight[name]["cost_rise_10pct"] = float(rise[i])
            explanations.append(_range_sentence(w, i, low, high))
        order = [i for i in np.argsort(-rise) if np.isfinite(rise[i])]
        if order:
            rest = ", ".join(f"{w.names[i]} {100 * rise[i]:.2g} %" for i in order[1:])
            explanations.append(
                f"{w.names[order[0]]} matters most: changing it by 10 % alone raises the cost "
                f"by {100 * rise[order[0]]:.2g} %" + (f" ({rest})." if rest else ".")
            )
            details["most_important"] = w.names[order[0]]
    elif costs is not None:
        explanations.append("The ranges were not checked: the run was stopped.")
    noise_warnings, details["noise"] = _noise(problem, cost_initial, cost_final, k, ident)
    details["weights"], details["bounds"] = per_weight, bounds
    return Diagnosis(tuple(warnings + noise_warnings), tuple(explanations), details)

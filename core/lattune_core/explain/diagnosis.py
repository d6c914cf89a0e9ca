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
from ..problem import INSIDE, TuningProblem
from ..sim import Stopped
from .identifiability import informative_rows

NEAR_BOUND = 0.03  # share of log(p_max/p_min) within which a weight is "near" a bound
ON_BOUND = 1e-3  # ... and "on" it
# ... for an entry searched linearly: far inside problem.INSIDE (1e-3), where one that
# starts on a bound starts, so a weight that left it and came back near is not "on" it
ON_BOUND_LINEAR = 1e-6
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


_DIGITS = (3, 4, 5, 6)  # significant digits tried until a range's two ends differ


def _fmt_pair(low: float, high: float) -> tuple[str, str] | None:
    """``low`` and ``high`` with the fewest digits (3 to 6) that tell them apart; None when
    even 6 do not (the range is a point at the printed precision)."""
    for digits in _DIGITS:
        a, b = f"{low:.{digits}g}", f"{high:.{digits}g}"
        if a != b:
            return a, b
    return None


def drives_phrase(n: int, article: str = "this") -> str:
    """ "this drive" or "these 4 drives" ("the drive", "the 4 drives" with ``article``
    "the"): what the sentences say the tuning was made on."""
    if n == 1:
        return f"{article} drive"
    return f"{'these' if article == 'this' else article} {n} drives"


def agree(n: int, verb: str) -> str:
    """``verb`` (third person singular: "determines", "does") agreeing with n drives."""
    if n == 1:
        return verb
    return "do" if verb == "does" else verb.removesuffix("s")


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
_AT_BOUND = 1e-9  # a range's end this close (relatively) to a bound is that bound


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


@dataclass(frozen=True)
class _Span:
    """One free weight's checked range [low, high] and what limits it."""

    low: float
    high: float
    at_lower: bool  # low is the weight's lower bound
    at_upper: bool  # high is its upper bound
    smallest: float  # the smallest relative change checked (×/÷ 1 + smallest)

    @property
    def pinned(self) -> bool:
        """No checked change keeps J within 1 %: the range is a point at the printed digits."""
        return _fmt_pair(self.low, self.high) is None

    def words(self) -> str:
        """ "anything from a to b fits …", each end said as the bound it is, with the digits
        that tell the ends apart; "pinned to …" when none do."""
        pair = _fmt_pair(self.low, self.high)
        if pair is None:
            return (
                f"pinned to {_fmt(self.low)}: already the smallest change checked "
                f"({100 * self.smallest:.2g} %) raises the cost by more than 1 %"
            )
        low, high = pair
        if self.at_lower and self.at_upper:
            return f"every value within its bounds ({low} to {high}) fits within 1 % of the cost"
        low = f"its lower bound {low}" if self.at_lower else low
        high = f"its upper bound {high}" if self.at_upper else high
        return f"anything from {low} to {high} fits within 1 % of the cost"


def _span(w: _Free, i: int, reach: np.ndarray, smallest: np.ndarray) -> _Span:
    """Weight i's range from its checked reach (log p) upward and downward."""
    low, high = np.exp(w.log_p[i] - reach[1]), np.exp(w.log_p[i] + reach[0])
    low = 0.0 if low < 1e3 * _ZERO else float(low)  # from its bound of 0
    lower, upper = np.exp(w.lo[i]), np.exp(w.hi[i])
    return _Span(
        low=low,
        high=float(high),
        at_lower=bool(low <= lower * (1.0 + _AT_BOUND)),
        at_upper=bool(high >= upper * (1.0 - _AT_BOUND)),
        smallest=float(np.min(smallest[np.isfinite(smallest)], initial=np.inf)),
    )


def _range_sentence(w: _Free, i: int, span: _Span, drives: str) -> str:
    """What the checked range says of weight i: a range that reaches both bounds is no
    range, whatever the quadratic said, so such a weight is not determined; and one the
    quadratic calls undetermined is determined where the runs along its null direction
    already raise J by 1 % at the smallest change checked."""
    name = w.names[i]
    others = [w.names[j] for j in range(len(w.names)) if j != i and abs(w.dirs[i, j]) > 1e-3]
    fits = span.words()
    whole = span.at_lower and span.at_upper
    if name in w.undetermined and span.pinned:
        along = f" (with {', '.join(others)} moving along)" if others else ""
        return (
            f"{name} is determined by {drives} after all: {fits}, although the linearised "
            f"closed loop finds a direction{along} in which J does not change."
        )
    if name in w.undetermined or (w.determined[i] and whole):
        if name in w.undetermined:
            along = f", with {', '.join(others)} moving along" if others else ""
        else:
            along = ", the others re-adjusted" if others else ""
        return f"{name} is not determined by {drives}: {fits}{along}."
    if w.determined[i]:
        adjusted = ", the others re-adjusted" if others else ""
        return f"{name} is determined by {drives}: {fits}{adjusted}."
    return f"{name}: {fits} (moved alone)."


def _bound_warning(
    name: str, value: float, side: str, bound: float, on: bool, undetermined: bool, n: int
) -> str:
    head = f"{name} = {_fmt(value)} is {'on' if on else 'near'} its {side} bound ({_fmt(bound)})"
    subject, verb, want = drives_phrase(n, "the"), agree(n, "does"), agree(n, "wants")
    if undetermined:
        return (
            f"{head}, where the tuner drifted because {subject} {verb} not determine it: "
            f"hold {name} at a value you trust."
        )
    if side == "upper":
        return (
            f"{head}: {subject} {want} more of it than the bounds allow; widen the upper bound "
            f"or hold {name}."
        )
    if bound == 0.0:  # nothing below 0 to widen to
        return f"{head}: {subject} {want} as little of it as can be; hold {name} at 0 or keep it."
    return (
        f"{head}: {subject} {want} less of it than the bounds allow; lower the lower bound "
        f"or hold {name}."
    )


def _bounds(
    problem: TuningProblem, p: np.ndarray, w: _Free
) -> tuple[list[str], list[dict[str, Any]]]:
    """(a): free parameters within NEAR_BOUND of a bound, in log p (linearly for a plant's
    dead time or lag or a weight whose lower bound is 0, "on" it only within ON_BOUND_LINEAR,
    far inside where such an entry starts)."""
    b = problem.bounds
    linear = ~problem.log_mask[w.index]
    lo, hi = b.p_min[w.index], b.p_max[w.index]
    with np.errstate(divide="ignore", invalid="ignore"):
        position = np.where(linear, (p[w.index] - lo) / (hi - lo), (w.log_p - w.lo) / (w.hi - w.lo))
    on_within = np.where(linear, ON_BOUND_LINEAR, ON_BOUND)
    n = len(problem.drives)
    warnings, found = [], []
    for i, (name, g) in enumerate(zip(w.names, w.index, strict=True)):
        for side, gap in (("upper", 1.0 - position[i]), ("lower", position[i])):
            if gap > NEAR_BOUND:
                continue
            bound = float((problem.bounds.p_max if side == "upper" else problem.bounds.p_min)[g])
            on = bool(gap <= on_within[i])
            undetermined = name in w.undetermined
            warnings.append(_bound_warning(name, p[g], side, bound, on, undetermined, n))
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
    n = len(problem.drives)
    subject, verb = drives_phrase(n, "the"), agree(n, "does")
    below = bool(gain < expected)
    warnings = []
    if gain <= 0:
        warnings.append("The tuning did not lower the cost: the start weights are kept.")
    elif below:
        warnings.append(
            f"The tuning lowered the cost by {_fmt(gain)} ({100 * gain / cost_initial:.2g} %), "
            f"less than fitting {k} free weights to noise alone would (about {k}·σ² = "
            f"{_fmt(expected)}, σ² = J/M over M = {_fmt(effective)} effective residuals of "
            f"{rows}): {subject} {verb} not support the tuned weights over the start weights."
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


def moved_starts(problem: TuningProblem) -> list[str]:
    """A sentence for each free linear entry whose start was moved off its bound (the
    tanh substitution cannot leave one, :data:`~lattune_core.problem.INSIDE`): the start
    a result shows is then not the value the user gave."""
    b = problem.bounds
    span = b.p_max - b.p_min
    linear = problem.free_mask & ~problem.log_mask
    out = []
    for side, bound, moved in (
        ("lower", b.p_min, b.p_min + INSIDE * span),
        ("upper", b.p_max, b.p_max - INSIDE * span),
    ):
        for g in np.flatnonzero(linear & (b.p0 == moved)):
            out.append(
                f"{problem.names[g]} started at {_fmt(b.p0[g])}, not on its {side} bound "
                f"{_fmt(bound[g])}: a tuned entry cannot start on a bound, so it starts "
                f"{100 * INSIDE:g} % of its range inside."
            )
    return out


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
    n = len(problem.drives)
    drives, determines = drives_phrase(n), agree(n, "determines")
    warnings, bounds = _bounds(problem, p, w)
    warnings = warnings + knot_warnings(problem)
    explanations: list[str] = moved_starts(problem)
    if not ident.get("available"):
        explanations.append(
            f"Which weights {drives} {determines} is not known: "
            f"{ident.get('reason', 'no identifiability report')}."
        )
    elif ident["rank"] < k:
        explanations.append(
            f"{drives.capitalize()} {determines} {ident['rank']} of the {k} directions of the "
            "free weights; "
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
            with np.errstate(over="ignore"):  # an end at a bound of 0 is infinitely far
                smallest = np.exp(fractions[-1] * ends[i]) - 1.0
            span = _span(w, i, reach[i], smallest)
            whole = span.at_lower and span.at_upper
            per_weight[name]["fits_within_1pct"] = [span.low, span.high]
            per_weight[name]["fits_whole_range"] = whole
            if whole and per_weight[name]["determined"]:
                per_weight[name]["determined"] = False  # the checks overrule the quadratic
            elif name in w.undetermined and span.pinned:
                per_weight[name]["determined"] = True  # both ways
            per_weight[name]["cost_rise_10pct"] = float(rise[i])
            explanations.append(_range_sentence(w, i, span, drives))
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

"""Sensitivities by finite differences, for a backend that computes none (or when asked).

The one place the engine differences whole closed-loop runs. Each differenced entry i of θ
moves by a step hᵢ in its own coordinate: log θᵢ for an entry searched in log space (a
relative step, θᵢ e^{±h}), θᵢ itself for a linear one (a plant's dead time or lag: h the
same share of its range). A step never leaves the bounds: where θᵢ ± h would, entry i
takes the one-sided second-order formula on the side that has room,

    f′ ≈ (f(c + h) − f(c − h)) / 2h              (central)
    f′ ≈ ±(3f(c) − 4f(c ∓ h) + f(c ∓ 2h)) / 2h    (one-sided, at a bound),

so every entry costs two runs and every derivative is accurate to O(h²). The 2k points of
every weight set go to the evaluator as one population (in lockstep, on threads or on a
cluster like any population), with the centres not already made; only the residuals (or,
for a gradient alone, the costs) come back, and ∂r/∂θ, ∂J/∂θ and the normal equations are
formed here exactly as the analytic sensitivities' are. Each :class:`DriveResult` counts
the closed-loop runs it took, so that a tuner's ``nfev`` and budgets count these too, as
SciPy's ``approx_fprime`` counts its evaluations.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..bounds import WeightBounds
    from ..sim import Simulation
    from .evaluator import DriveResult, Evaluation, StopCheck, Want

# The relative step in log θ (a linear entry: this share of its range). Closed-loop runs
# are QPs solved to a tolerance, so the step is far above the ∛ε of a smooth function: on
# the planted drive, against the fast kernel's exact sensitivities, ∂r/∂log θ agreed to
# 2.5e−7 of its largest entry with 1e−3, to 3.3e−6 with 1e−4 and 2.6e−5 with 1e−5 (the
# rounding of the solutions grows as the step shrinks; the truncation O(h²) stays below).
STEP = 1e-3


@dataclass(frozen=True, eq=False)
class Steps:
    """How θ is differenced: its bounds, which entries in log space, which are differenced
    at all (a held entry gets a zero column and no runs), and the relative step."""

    lower: np.ndarray
    upper: np.ndarray
    log: np.ndarray
    free: np.ndarray
    relative: float = STEP

    @classmethod
    def of(
        cls, bounds: WeightBounds, free: np.ndarray | None = None, relative: float = STEP
    ) -> Steps:
        """Steps within ``bounds`` (a problem's), for the ``free`` entries (None: all)."""
        n = len(bounds.names)
        if not relative > 0:
            raise ValueError(f"the finite differences' step must be positive, got {relative}")
        return cls(
            lower=np.asarray(bounds.p_min, dtype=float),
            upper=np.asarray(bounds.p_max, dtype=float),
            log=np.array(bounds.log, dtype=bool),
            free=np.ones(n, dtype=bool) if free is None else np.asarray(free, dtype=bool),
            relative=float(relative),
        )

    @classmethod
    def of_simulation(cls, sim: Simulation) -> Steps:
        """Every entry of θ within the component's own bounds (and its tuned plant's)."""
        from ..problem import component_bounds, expand_bounds  # the problem imports evaluators

        return cls.of(expand_bounds(component_bounds(sim.spec), sim))

    @property
    def differenced(self) -> int:
        """k: the entries differenced, each costing two closed-loop runs per drive."""
        return int(self.free.sum())

    def plan(self, theta: np.ndarray) -> Plan:
        """The 2k points around ``theta`` and the coefficients that difference them."""
        theta = np.asarray(theta, dtype=float)
        columns = np.flatnonzero(self.free)
        points = np.repeat(theta[None, :], 2 * len(columns), axis=0)
        coefficients = np.zeros((len(columns), 3))  # on f(c), f(point 1), f(point 2)
        for j, i in enumerate(columns):
            log = bool(self.log[i]) and theta[i] > 0
            to, back = (np.log, np.exp) if log else (_same, _same)
            c, lo, hi = to(theta[i]), _lower(to, self.lower[i]), to(self.upper[i])
            span = hi - lo if np.isfinite(hi - lo) else max(abs(c), 1.0)
            h = self.relative if log else self.relative * span
            if c - h >= lo and c + h <= hi:
                offsets, weights = (h, -h), (0.0, 0.5, -0.5)
            else:
                room_up, room_down = hi - c, c - lo
                h = min(h, max(room_up, room_down) / 2.0)
                side = 1.0 if room_up >= room_down else -1.0
                offsets = (side * h, side * 2.0 * h)
                weights = (-1.5 * side, 2.0 * side, -0.5 * side)
            points[2 * j, i], points[2 * j + 1, i] = back(c + offsets[0]), back(c + offsets[1])
            scale = 0.0 if h == 0.0 else 1.0 / (h * (theta[i] if log else 1.0))  # dc/dθ / h
            coefficients[j] = np.array(weights) * scale
        return Plan(columns, points, coefficients)


def _same(x: Any) -> Any:
    return x


def _lower(to: Callable[[float], float], value: float) -> float:
    """A bound in the differencing coordinate (log 0: −∞)."""
    with np.errstate(divide="ignore"):
        return float(to(value))


@dataclass(frozen=True, eq=False)
class Plan:
    """The points around one θ (rows 2j and 2j + 1 for differenced entry ``columns[j]``) and
    the coefficients of f(θ), f(row 2j), f(row 2j + 1) in ∂f/∂θ_columns[j]."""

    columns: np.ndarray
    points: np.ndarray
    coefficients: np.ndarray

    def derivative(self, centre: np.ndarray, values: Sequence[np.ndarray], size: int) -> np.ndarray:
        """∂f/∂θ (f's shape × ``size``) from f at the centre and at the points, in order."""
        out = np.zeros((*np.shape(centre), size))
        for j, i in enumerate(self.columns):
            a0, a1, a2 = self.coefficients[j]
            out[..., i] = a1 * values[2 * j] + a2 * values[2 * j + 1]
            if a0:
                out[..., i] += a0 * centre
        return out


def needed(want: Want, analytic: bool) -> bool:
    """Whether ``want`` is answered here: sensitivities the backend lacks, or asked for
    numerically (``Want.numerical``)."""
    return want.sensitivities and (want.numerical or not analytic)


def centre_want(want: Want) -> Want:
    """What each centre run must bring back: what ``want`` asks besides sensitivities, and
    the residuals that the Jacobian and normal equations are differenced from."""
    from .evaluator import Want

    return Want(residuals=want.residuals or want.jacobian or want.normal, runs=want.runs)


def point_want(want: Want) -> Want:
    """What each point brings back: residuals for ∂r/∂θ, the cost alone for ∂J/∂θ."""
    from .evaluator import Want

    return Want(residuals=want.jacobian or want.normal)


def usable(centre: Evaluation | None, want: Want) -> bool:
    """Whether an evaluation already made at a set holds what its centre must bring back."""
    return centre is not None and centre_want(want).within(centre.want)


def closed_loops(steps: Steps, want: Want, centre: Evaluation | None, drives: int) -> int:
    """The closed-loop runs one set's finite differences take on ``drives`` drives."""
    return drives * (2 * steps.differenced + (0 if usable(centre, want) else 1))


Evaluate = Callable[..., "list[Evaluation]"]


def evaluate(
    run: Evaluate,
    weights: np.ndarray,
    want: Want,
    steps: Steps,
    should_stop: StopCheck = None,
    centres: Sequence[Evaluation | None] | None = None,
) -> list[Evaluation]:
    """One :class:`Evaluation` per row of ``weights`` holding ``want``, its sensitivities
    from central differences; ``run(weights, want=…, should_stop=…)`` evaluates sets
    without sensitivities (an evaluator's own batches). ``centres``: evaluations already
    made at the rows (None where not), reused where they hold what a centre needs."""
    from .evaluator import Evaluation

    weights = np.atleast_2d(np.asarray(weights, dtype=float))
    known = list(centres) if centres is not None else [None] * len(weights)
    plans = [steps.plan(w) for w in weights]
    todo = [i for i, c in enumerate(known) if not usable(c, want)]
    points = np.vstack([plan.points for plan in plans])
    inner, around = centre_want(want), point_want(want)
    if todo and inner == around:  # one population: the centres and every point
        done = run(np.vstack([weights[todo], points]), want=inner, should_stop=should_stop)
        made, at_points = done[: len(todo)], done[len(todo) :]
    else:
        made = run(weights[todo], want=inner, should_stop=should_stop) if todo else []
        at_points = run(points, want=around, should_stop=should_stop) if len(points) else []
    for i, evaluation in zip(todo, made, strict=True):
        known[i] = evaluation
    out, at = [], 0
    for i, (plan, centre) in enumerate(zip(plans, known, strict=True)):
        own = at_points[at : at + len(plan.points)]
        at += len(plan.points)
        per_drive = tuple(
            _drive_result(want, plan, centre.per_drive[d], [e.per_drive[d] for e in own],
                          len(weights[i]), fresh=i in todo)
            for d in range(len(centre.per_drive))
        )  # fmt: skip
        out.append(Evaluation(weights[i], per_drive, want, numerical=True))
    return out


def _drive_result(
    want: Want,
    plan: Plan,
    centre: DriveResult,
    points: Sequence[DriveResult],
    size: int,
    fresh: bool,
) -> DriveResult:
    """One drive's result at the centre with its differenced sensitivities; NaN where a
    run of the differences failed (a derivative across a failure means nothing)."""
    from .evaluator import DriveResult, NormalEquations

    failed = any(p.failure is not None or not np.isfinite(p.cost) for p in points)
    gradient = jacobian = normal = None
    if want.jacobian or want.normal:
        r = centre.residuals
        dr = plan.derivative(r, [p.residuals for p in points], size)
        if failed:
            dr[:] = np.nan
        gradient = 2.0 * r @ dr if want.gradient else None
        jacobian = dr if want.jacobian else None
        normal = NormalEquations(dr.T @ dr, dr.T @ r, len(r)) if want.normal else None
    elif want.gradient:
        gradient = plan.derivative(np.asarray(centre.cost), [np.asarray(p.cost) for p in points],
                                   size)  # fmt: skip
        if failed:
            gradient[:] = np.nan
    return DriveResult(
        cost=centre.cost,
        failure=centre.failure,
        residuals=centre.residuals if want.residuals else None,
        gradient=gradient,
        jacobian=jacobian,
        run=centre.run if want.runs else None,
        normal=normal,
        closed_loops=len(points) + (centre.closed_loops if fresh else 0),
    )

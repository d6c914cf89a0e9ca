"""Gradient descent on the substituted weights: p̃ₖ₊₁ = p̃ₖ − αₖ ∇J(p̃ₖ).

Stops after K iterations or when |Jₖ − Jₖ₊₁| < ε (the paper's rule). The step
rule ``"fixed"`` is the paper's αₖ = α. Where J is flat near the start, as it is
around p₀ on a drive the planner tracks well (|∇J| ≈ 0.01), a fixed α = 0.002
moves the weights by 2e−5 per iteration and the ε rule stops it at once; the
default ``"armijo"`` therefore starts from α, doubles the step after every
accepted one and halves it until J falls by at least 1e−4·αₖ|∇J|² (a
backtracking line search), which reaches the same kind of minimum in tens of
iterations; the ε rule applies to it once the search has had to cut a step back
(before that a small |ΔJ| only means the step is still small). With
``per_parameter_lr`` each weight's step is divided by its running RMS gradient
(RMSprop), because the cost's sensitivity to the five weights differs by
decades and one α cannot suit them all.

On the test track both stop at J ≈ 36.33 on a saddle plateau: there |∇J| ≈ 0.004,
the Hessian in p̃ has eigenvalues from −1e−3 to 65, so a step that the stiff
direction allows gains ~1e−7 along the flat ones and the ε rule ends the run.
``"bb"`` takes Barzilai–Borwein steps αₖ = sᵀs / sᵀy (s = Δp̃, y = Δ∇J, the
curvature seen along the last step) with a non-monotone line search against the
highest of the last ten costs (Raydan 1997): with ``tolerance = 0`` it leaves the
plateau for J = 34.63, after 117 to 260 iterations depending on rounding-level
differences in the start. Being non-monotone, its ε rule compares the best cost
with the best of ten iterations before.

``gradient`` = "exact" differentiates the closed loop where the backend can (fast
backend), else takes central differences of whole runs (:mod:`~lattune_core.evaluate.
finite_differences`, relative step ``fd_step``), as "central" always does.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..evaluate.finite_differences import STEP
from ..tuning import Needs, Status, TunerSpec, TuningSession


@dataclass(frozen=True)
class GradientDescentOptions:
    max_iter: int = field(default=10_000, metadata={"help": "K: at most this many iterations"})
    learning_rate: float = field(
        default=0.002, metadata={"help": "α: the step, or the line search's first step"}
    )
    tolerance: float = field(
        default=0.001, metadata={"help": "ε: stop once an iteration lowers J by less than this"}
    )
    step_rule: Literal["armijo", "fixed", "bb"] = field(
        default="armijo",
        metadata={
            "help": "armijo: line search; fixed: the paper's constant α; "
            "bb: Barzilai–Borwein steps (crosses flat plateaus)"
        },
    )
    per_parameter_lr: bool = field(
        default=False, metadata={"help": "divide each weight's step by its RMS gradient (RMSprop)"}
    )
    gradient: Literal["exact", "central"] = field(
        default="exact",
        metadata={"help": "exact: through the closed loop (fast backend); central: differences"},
    )
    fd_step: float = field(
        default=STEP, metadata={"help": "relative step (in log p) of the finite differences"}
    )

    def __post_init__(self) -> None:
        if self.max_iter < 1:
            raise ValueError("max_iter must be at least 1")
        if not self.learning_rate > 0:
            raise ValueError("learning_rate must be positive")
        if not self.tolerance >= 0:
            raise ValueError("tolerance must be non-negative")
        if not self.fd_step > 0:
            raise ValueError("fd_step must be positive")
        if self.step_rule not in ("armijo", "fixed", "bb"):
            raise ValueError(
                "step_rule must be 'armijo' (line search), 'fixed' (the paper's) "
                "or 'bb' (Barzilai-Borwein)"
            )
        if self.step_rule == "bb" and self.per_parameter_lr:
            raise ValueError("per_parameter_lr does not combine with step_rule 'bb'")
        if self.gradient not in ("exact", "central"):
            raise ValueError("gradient must be 'exact' or 'central'")


_NO_GRADIENT = "stopped: the gradient is not finite (a planner run failed nearby)"
_NO_STEP = "stopped: every step along the gradient makes the planner fail"
_BB_MEMORY = 10  # iterations the non-monotone line search and its ε rule look back
_BB_RANGE = (1e-10, 1e3)  # Barzilai–Borwein steps are kept inside this range


def run(session: TuningSession, opts: GradientDescentOptions) -> tuple[Status, str, dict[str, Any]]:
    if opts.step_rule == "bb":
        return _run_barzilai_borwein(session, opts)
    q = session.q0.copy()
    cost = session.best_cost
    mean_sq = np.zeros_like(q)
    rate = opts.learning_rate
    for k in range(opts.max_iter):
        grad = session.gradient(q, method=opts.gradient, step=opts.fd_step)
        if not np.all(np.isfinite(grad)):
            return Status.FAILED, _NO_GRADIENT, {}
        if opts.per_parameter_lr:
            mean_sq = grad * grad if k == 0 else 0.9 * mean_sq + 0.1 * grad * grad
            direction = grad / (np.sqrt(mean_sq) + 1e-12)
        else:
            direction = grad
        armijo = opts.step_rule == "armijo"
        tried = rate
        new_cost = session.cost(q - rate * direction)
        # back off on a failed run (both rules) and on too little decrease (line search)
        while rate > 1e-12 and not (
            np.isfinite(new_cost)
            and (not armijo or new_cost <= cost - 1e-4 * rate * float(grad @ direction))
        ):
            rate /= 2
            new_cost = session.cost(q - rate * direction)
        if not np.isfinite(new_cost):
            return Status.FAILED, _NO_STEP, {}
        q = q - rate * direction
        if armijo:
            rate *= 2
        else:
            rate = opts.learning_rate
        session.report(new_cost, q)
        # While the line search is still growing the step from α, a small |ΔJ| says only
        # that the step is small; the ε rule applies once a step had to be cut back.
        settled = not armijo or rate / 2 < tried
        if settled and abs(cost - new_cost) < opts.tolerance:
            return (
                Status.DONE,
                f"converged: |ΔJ| = {abs(cost - new_cost):.3g} < ε = {opts.tolerance:g}",
                {},
            )
        cost = new_cost
    return Status.ITERATION_LIMIT, f"stopped after K = {opts.max_iter} iterations", {}


def _run_barzilai_borwein(
    session: TuningSession, opts: GradientDescentOptions
) -> tuple[Status, str, dict[str, Any]]:
    q = session.q0.copy()
    costs = [session.best_cost]
    rate = opts.learning_rate
    grad = session.gradient(q, method=opts.gradient, step=opts.fd_step)
    for k in range(opts.max_iter):
        if not np.all(np.isfinite(grad)):
            return Status.FAILED, _NO_GRADIENT, {}
        slope = float(grad @ grad)
        ceiling = max(costs[-_BB_MEMORY:])
        new_cost = session.cost(q - rate * grad)
        while rate > 1e-12 and not (
            np.isfinite(new_cost) and new_cost <= ceiling - 1e-4 * rate * slope
        ):
            rate /= 2
            new_cost = session.cost(q - rate * grad)
        if not np.isfinite(new_cost):
            return Status.FAILED, _NO_STEP, {}
        step = -rate * grad
        q = q + step
        costs.append(new_cost)
        session.report(new_cost, q)
        new_grad = session.gradient(q, method=opts.gradient, step=opts.fd_step)
        curvature = float(step @ (new_grad - grad))
        # along negative curvature the quadratic model has no minimum: step out boldly
        rate = float(step @ step) / curvature if curvature > 0 else 10.0 * rate
        rate = min(max(rate, _BB_RANGE[0]), _BB_RANGE[1])
        grad = new_grad
        if k >= _BB_MEMORY:
            gain = min(costs[:-_BB_MEMORY]) - min(costs)
            if gain < opts.tolerance:
                return (
                    Status.DONE,
                    f"converged: the best J fell by {gain:.3g} < ε = {opts.tolerance:g} "
                    f"over the last {_BB_MEMORY} iterations",
                    {},
                )
    return Status.ITERATION_LIMIT, f"stopped after K = {opts.max_iter} iterations", {}


TUNER = TunerSpec(
    "gd",
    "gradient descent (paper), line search or fixed rate",
    GradientDescentOptions,
    run,
    Needs(gradients=True),
    descent=True,
)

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

``gradient`` = "exact" differentiates the closed loop (fast backend; the casadi
backend falls back to "central", the paper's central differences of step ``fd_step``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..tuning import TuningSession, register_tuner


@dataclass(frozen=True)
class GradientDescentOptions:
    max_iter: int = 10_000
    learning_rate: float = 0.002
    tolerance: float = 0.001
    step_rule: str = "armijo"
    per_parameter_lr: bool = False
    gradient: str = "exact"
    fd_step: float = 1e-4

    def __post_init__(self) -> None:
        if self.max_iter < 1:
            raise ValueError("max_iter must be at least 1")
        if not self.learning_rate > 0:
            raise ValueError("learning_rate must be positive")
        if not self.tolerance >= 0:
            raise ValueError("tolerance must be non-negative")
        if not self.fd_step > 0:
            raise ValueError("fd_step must be positive")
        if self.step_rule not in ("armijo", "fixed"):
            raise ValueError("step_rule must be 'armijo' (line search) or 'fixed' (the paper's)")
        if self.gradient not in ("exact", "central"):
            raise ValueError("gradient must be 'exact' or 'central'")


@register_tuner("gd", "gradient descent (paper), line search or fixed rate", GradientDescentOptions)
def run(session: TuningSession, opts: GradientDescentOptions) -> tuple[str, dict[str, Any]]:
    q = session.q0.copy()
    cost = session.best_cost
    mean_sq = np.zeros_like(q)
    rate = opts.learning_rate
    for k in range(opts.max_iter):
        grad = session.gradient(q, method=opts.gradient, step=opts.fd_step)
        if not np.all(np.isfinite(grad)):
            return "stopped: the gradient is not finite (a planner run failed nearby)", {}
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
            return "stopped: every step along the gradient makes the planner fail", {}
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
            return f"converged: |ΔJ| = {abs(cost - new_cost):.3g} < ε = {opts.tolerance:g}", {}
        cost = new_cost
    return f"stopped after K = {opts.max_iter} iterations", {}

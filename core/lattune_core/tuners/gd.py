"""Gradient descent on the substituted weights: p̃ₖ₊₁ = p̃ₖ − α ∇J(p̃ₖ).

Stops after K iterations or when |Jₖ − Jₖ₊₁| < ε (the paper's rule). With
``per_parameter_lr`` each weight's step is divided by its running RMS gradient
(RMSprop), because the cost's sensitivity to the five weights differs by
decades and one α cannot suit them all.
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
    per_parameter_lr: bool = False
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


@register_tuner("gd", "gradient descent (paper), numerical gradient", GradientDescentOptions)
def run(session: TuningSession, opts: GradientDescentOptions) -> tuple[str, dict[str, Any]]:
    q = session.q0.copy()
    cost = session.best_cost
    mean_sq = np.zeros_like(q)
    for k in range(opts.max_iter):
        grad = session.gradient(q, step=opts.fd_step)
        if not np.all(np.isfinite(grad)):
            return "stopped: the gradient is not finite (a planner run failed nearby)", {}
        if opts.per_parameter_lr:
            mean_sq = grad * grad if k == 0 else 0.9 * mean_sq + 0.1 * grad * grad
            step = opts.learning_rate * grad / (np.sqrt(mean_sq) + 1e-12)
        else:
            step = opts.learning_rate * grad
        new_cost = session.cost(q - step)
        while not np.isfinite(new_cost) and np.max(np.abs(step)) > 1e-9:
            step = step / 2
            new_cost = session.cost(q - step)
        if not np.isfinite(new_cost):
            return "stopped: every step along the gradient makes the planner fail", {}
        q = q - step
        session.report(new_cost, q)
        if abs(cost - new_cost) < opts.tolerance:
            return f"converged: |ΔJ| = {abs(cost - new_cost):.3g} < ε = {opts.tolerance:g}", {}
        cost = new_cost
    return f"stopped after K = {opts.max_iter} iterations", {}

"""Maximum likelihood: maximise −ln J over p̃ with SciPy (BFGS).

With Gaussian residuals of unknown common variance σ², the profile
log-likelihood is −(M/2) ln J + const (M residuals), so maximising −ln J is the
ML estimate. Its covariance is the Gauss–Newton one of
:func:`~lattune_core.explain.identifiability.gauss_newton_covariance` (∞ where the drive
does not determine a weight), mapped to p̃ and p. Gradient
and Jacobian are exact on the fast backend (``gradient`` = "exact"), else central
differences of relative step ``fd_step``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..evaluate.finite_differences import STEP
from ..explain.identifiability import gauss_newton_covariance, informative_rows, residual_series
from ..tuning import Needs, Status, TunerSpec, TuningSession


@dataclass(frozen=True)
class MaximumLikelihoodOptions:
    max_iter: int = field(default=200, metadata={"help": "at most this many BFGS iterations"})
    gtol: float = field(
        default=1e-5, metadata={"help": "stop when the gradient of −ln J is this small"}
    )
    gradient: Literal["exact", "central"] = field(
        default="exact",
        metadata={"help": "exact: through the closed loop (fast backend); central: differences"},
    )
    fd_step: float = field(
        default=STEP, metadata={"help": "relative step (in log p) of the finite differences"}
    )
    covariance: bool = field(
        default=True, metadata={"help": "report the weights' Gauss–Newton covariance"}
    )

    def __post_init__(self) -> None:
        if self.max_iter < 1:
            raise ValueError("max_iter must be at least 1")
        if not self.gtol > 0 or not self.fd_step > 0:
            raise ValueError("gtol and fd_step must be positive")
        if self.gradient not in ("exact", "central"):
            raise ValueError("gradient must be 'exact' or 'central'")


def covariance_report(
    session: TuningSession, q: np.ndarray, step: float, method: str = "exact"
) -> dict[str, Any]:
    """Gauss–Newton covariance of the free weights at q, in p̃ and in p.

    Computed in log p by :func:`gauss_newton_covariance` (∂r/∂log p = ∂r/∂p̃ · dp̃/dlog p),
    like the identifiability report: ∞ for weights the drive does not determine, and
    widened by the residuals' autocorrelation times.
    """
    problem = session.problem
    jac = session.residual_jacobian(q, method=method, step=step)
    r = session.residuals(q)
    p = problem.weights_from_free(q)
    free = problem.free_mask
    dp = problem.transform.jacobian(problem.transform.to_free(p))[free]
    q_per_log = np.divide(p[free], dp, out=np.zeros_like(dp), where=dp > 0)  # dp̃/dlog p
    drives, channels = problem.drives, problem.simulation.channels
    penalty = problem.simulation.penalty  # within KPI limits: its rows follow each drive's
    appended = None if penalty is None else [penalty.rows(drive) for drive in drives]
    cov = gauss_newton_covariance(
        r,
        jac * q_per_log,
        informative_rows(drives, channels, appended),
        residual_series(drives, channels, appended),
    )
    with np.errstate(invalid="ignore"):  # ∞·0 for a weight pinned on its bound: ∞
        cov_q = cov.matrix * np.outer(q_per_log, q_per_log)
    cov_q[np.isnan(cov_q)] = np.inf
    cov_p = cov.matrix * np.outer(p[free], p[free])
    names = [n for n, f in zip(problem.names, free, strict=True) if f]
    return {
        "covariance_names": names,
        "covariance_p_tilde": cov_q.tolist(),
        "covariance_weights": cov_p.tolist(),
        "std_weights": dict(zip(names, (p[free] * cov.std_error).tolist(), strict=True)),
    }


def run(
    session: TuningSession, opts: MaximumLikelihoodOptions
) -> tuple[Status, str, dict[str, Any]]:
    def objective(q: np.ndarray) -> float:
        if session.exact_gradients(opts.gradient):
            # one run with sensitivities costs 1.1 runs and leaves the gradient memoised
            session.gradient(q, method=opts.gradient)
        cost = session.cost(q)
        return float(np.log(cost)) if np.isfinite(cost) and cost > 0 else float("inf")

    def gradient(q: np.ndarray) -> np.ndarray:
        cost = session.cost(q)
        return session.gradient(q, method=opts.gradient, step=opts.fd_step) / cost

    def on_iteration(intermediate_result: Any) -> None:
        session.report(session.cost(intermediate_result.x), intermediate_result.x)

    from scipy.optimize import minimize  # on first use, as every tuner's library

    res = minimize(
        objective,
        session.q0,
        jac=gradient,
        method="BFGS",
        callback=on_iteration,
        options={"maxiter": opts.max_iter, "gtol": opts.gtol},
    )
    extra = (
        covariance_report(session, session.best_q, opts.fd_step, opts.gradient)
        if opts.covariance
        else {}
    )
    # BFGS: 0 converged, 1 maxiter, 2 precision loss (no descent found), 3 NaN
    status = {0: Status.DONE, 1: Status.ITERATION_LIMIT}.get(res.status, Status.FAILED)
    return status, f"BFGS: {res.message}", extra


TUNER = TunerSpec(
    "ml",
    "maximum likelihood (paper): maximise −ln J, BFGS",
    MaximumLikelihoodOptions,
    run,
    Needs(gradients=True),
    descent=True,
)

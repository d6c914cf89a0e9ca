"""Levenberg–Marquardt / Gauss–Newton on the residuals of J with SciPy's ``least_squares``.

J = ‖r(p̃)‖² with r the √Q_J-weighted deviations of every sample, so a
Gauss–Newton step needs only the residual Jacobian ∂r/∂p̃, which the fast
backend computes exactly through the closed loop (five sensitivities in one
run). One iteration is one accepted step (SciPy's callback; for MINPACK's ``lm``,
which has none, each Jacobian after the first, taken at an accepted point).
SciPy's trust-region reflective method (``trf``, Levenberg–Marquardt-like steps in a trust region)
is the default: on the planted log it reaches the noise floor (J = 0.0127),
where MINPACK's ``lm`` stops at 0.046.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..tuning import Status, TuningSession, register_tuner


@dataclass(frozen=True)
class LevenbergMarquardtOptions:
    method: Literal["trf", "lm", "dogbox"] = field(
        default="trf",
        metadata={"help": "trf: trust region (default); lm: MINPACK; dogbox: dogleg in a box"},
    )
    max_nfev: int = field(default=100, metadata={"help": "at most this many residual evaluations"})
    ftol: float = field(default=1e-8, metadata={"help": "stop when J changes relatively less"})
    xtol: float = field(default=1e-8, metadata={"help": "stop when p̃ changes relatively less"})
    gtol: float = field(default=1e-8, metadata={"help": "stop when the gradient is this small"})
    gradient: Literal["exact", "central"] = field(
        default="exact",
        metadata={"help": "exact: Jacobian through the closed loop; central: differences"},
    )
    fd_step: float = field(default=1e-4, metadata={"help": "step in p̃ of the central differences"})

    def __post_init__(self) -> None:
        if self.method not in ("lm", "trf", "dogbox"):
            raise ValueError("method must be 'lm' (MINPACK), 'trf' or 'dogbox'")
        if self.max_nfev < 1:
            raise ValueError("max_nfev must be at least 1")
        if self.gradient not in ("exact", "central"):
            raise ValueError("gradient must be 'exact' or 'central'")
        if min(self.ftol, self.xtol, self.gtol, self.fd_step) <= 0:
            raise ValueError("ftol, xtol, gtol and fd_step must be positive")


@register_tuner(
    "lm", "Levenberg–Marquardt on the residuals (SciPy least_squares), exact Jacobian",
    LevenbergMarquardtOptions,
)  # fmt: skip
def run(
    session: TuningSession, opts: LevenbergMarquardtOptions
) -> tuple[Status, str, dict[str, Any]]:
    return least_squares_from(session, session.q0, opts)


def least_squares_from(
    session: TuningSession, q0: np.ndarray, opts: LevenbergMarquardtOptions
) -> tuple[Status, str, dict[str, Any]]:
    """``least_squares`` on the session's residuals from q0 (also the global tuners' polish)."""
    from scipy.optimize import least_squares  # on first use, as every tuner's library

    jacobians = 0

    def residuals(q: np.ndarray) -> np.ndarray:
        r = session.residuals(q)
        # least_squares cannot step over a failed run; a large finite residual makes it back off
        return r if np.all(np.isfinite(r)) else np.full_like(r, 1e6)

    def jacobian(q: np.ndarray) -> np.ndarray:
        nonlocal jacobians
        jacobians += 1
        if opts.method == "lm" and jacobians > 1:
            session.report(session.cost(q), q)
        return session.residual_jacobian(q, method=opts.gradient, step=opts.fd_step)

    def accepted(intermediate_result: Any) -> None:
        session.report(session.cost(intermediate_result.x), intermediate_result.x)

    res = least_squares(
        residuals,
        q0,
        jac=jacobian,
        method=opts.method,
        max_nfev=opts.max_nfev,
        ftol=opts.ftol,
        xtol=opts.xtol,
        gtol=opts.gtol,
        callback=None if opts.method == "lm" else accepted,
    )
    status = Status.DONE if res.status > 0 else Status.BUDGET if res.status == 0 else Status.FAILED
    return status, f"least_squares ({opts.method}): {res.message}", {"nfev": int(res.nfev)}

"""Levenberg–Marquardt / Gauss–Newton on the residuals of J with SciPy's ``least_squares``.

J = ‖r(p̃)‖² with r the √Q_J-weighted deviations of every sample, so a
Gauss–Newton step needs only the residual Jacobian ∂r/∂p̃, which the fast
backend computes exactly through the closed loop (five sensitivities in one
run). One iteration is one accepted step (SciPy's callback; for MINPACK's ``lm``,
which has none, each Jacobian after the first, taken at an accepted point).
SciPy's trust-region reflective method (``trf``, Levenberg–Marquardt-like steps in a trust region)
is the default: on the planted log it reaches the noise floor (J = 0.0127),
where MINPACK's ``lm`` stops at 0.046.

``max_nfev`` counts evaluations of r, each one closed-loop run per drive, as SciPy does:
a Jacobian from exact sensitivities is not one (it is counted in ``njev``), and the 2k
evaluations of a finite-difference Jacobian (a backend without sensitivities, or
``gradient = "central"``) are, as MINPACK's ``lm`` and ``approx_fprime`` count theirs;
r at the start is the first, made before or not. The session refuses the evaluation
that would pass the count, and lm ends there with the best point so far.

With exact sensitivities lm takes one path wherever it runs, on threads as on a cluster:
each drive sends back JᵀJ, Jᵀr and J (P² + P + 2 floats, summed over its samples where it
ran, the drives' terms then summed in the drives' order), not its n·4 residuals and
n·4×P Jacobian, and ``least_squares`` never copies and factorises an n·4×P matrix (a
one-hour drive's lm peaked at 357 MB with r and ∂r/∂q, 253 MB so). It still takes every
step: it is given r̂ = [R⁻ᵀJᵀr; ρ] and Ĵ = [R; 0], with RᵀR = JᵀJ (from its eigenvectors)
and ρ² = J − ‖R⁻ᵀJᵀr‖², which have the same ‖r̂‖² = J, ĴᵀĴ = JᵀJ and Ĵᵀr̂ = Jᵀr as r and
its Jacobian. Each point costs a run with sensitivities, and its Jacobian comes with it.
The path once depended on where lm ran (normal equations on a cluster or beyond 40 000
residuals, r and ∂r/∂q otherwise): the two agree in exact arithmetic only, and where the
drives pin the weights down along some directions only, rounding took them to other
weights at the same cost (up to 6 % apart, issue 30), in other counts of runs.
Finite-difference Jacobians (``gradient = "central"``, a backend without sensitivities)
keep r and ∂r/∂q, also wherever lm runs: their normal equations would cost 2k runs at
every trial point, not one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from ..evaluate.evaluator import RESIDUALS
from ..evaluate.finite_differences import STEP
from ..tuning import BudgetSpent, Needs, Status, TunerSpec, TuningSession


@dataclass(frozen=True)
class LevenbergMarquardtOptions:
    # normal_equations ("auto", "on", "off") chose lm's path until it took one everywhere;
    # every config saved before holds it, and still loads
    RETIRED: ClassVar[frozenset[str]] = frozenset({"normal_equations"})

    method: Literal["trf", "lm", "dogbox"] = field(
        default="trf",
        metadata={"help": "trf: trust region (default); lm: MINPACK; dogbox: dogleg in a box"},
    )
    max_nfev: int = field(
        default=100,
        metadata={
            "help": "at most this many residual evaluations (one run per drive each), a "
            "finite-difference Jacobian's 2 per free parameter included"
        },
    )
    ftol: float = field(default=1e-8, metadata={"help": "stop when J changes relatively less"})
    xtol: float = field(default=1e-8, metadata={"help": "stop when p̃ changes relatively less"})
    gtol: float = field(default=1e-8, metadata={"help": "stop when the gradient is this small"})
    gradient: Literal["exact", "central"] = field(
        default="exact",
        metadata={"help": "exact: Jacobian through the closed loop; central: differences"},
    )
    fd_step: float = field(
        default=STEP, metadata={"help": "relative step (in log p) of the finite differences"}
    )

    def __post_init__(self) -> None:
        if self.method not in ("lm", "trf", "dogbox"):
            raise ValueError("method must be 'lm' (MINPACK), 'trf' or 'dogbox'")
        if self.max_nfev < 1:
            raise ValueError("max_nfev must be at least 1")
        if self.gradient not in ("exact", "central"):
            raise ValueError("gradient must be 'exact' or 'central'")
        if min(self.ftol, self.xtol, self.gtol, self.fd_step) <= 0:
            raise ValueError("ftol, xtol, gtol and fd_step must be positive")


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
    normal = session.exact_gradients(opts.gradient)  # one path, on threads as on a cluster
    squared = _SquaredProblem(session)

    def residuals(q: np.ndarray) -> np.ndarray:
        if normal:
            return squared.residuals(q)
        r = session.residuals(q)
        # least_squares cannot step over a failed run; a large finite residual makes it back off
        return r if np.all(np.isfinite(r)) else np.full_like(r, 1e6)

    def jacobian(q: np.ndarray) -> np.ndarray:
        nonlocal jacobians
        jacobians += 1
        if opts.method == "lm" and jacobians > 1:
            session.report(session.cost(q), q)
        if normal:
            return squared.jacobian(q)
        return session.residual_jacobian(q, method=opts.gradient, step=opts.fd_step)

    def accepted(intermediate_result: Any) -> None:
        session.report(session.cost(intermediate_result.x), intermediate_result.x)

    try:
        with session.capped(differenced_budget(session, q0, opts.max_nfev, opts.gradient)):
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
    except BudgetSpent as exc:
        return Status.BUDGET, f"least_squares ({opts.method}): {exc}", {"normal_equations": normal}
    status = Status.DONE if res.status > 0 else Status.BUDGET if res.status == 0 else Status.FAILED
    extra = {"nfev": int(res.nfev), "normal_equations": normal}
    return status, f"least_squares ({opts.method}): {res.message}", extra


def differenced_budget(
    session: TuningSession, q0: np.ndarray, max_nfev: int, gradient: str
) -> int | None:
    """The session's count of runs past which lm may not go when its Jacobians are finite
    differences (see the module docstring); None with exact ones, which SciPy's own
    ``max_nfev`` bounds."""
    if session.exact_gradients(gradient):
        return None
    made = session.known(q0, RESIDUALS)  # r at the start: the first of max_nfev
    return session.nfev + (max_nfev - int(made)) * len(session.problem.drives)


class _SquaredProblem:
    """r̂ and Ĵ at each q from the session's normal equations (see the module docstring):
    one evaluation per point gives both, kept for the Jacobian that follows an accepted step."""

    def __init__(self, session: TuningSession) -> None:
        self.session = session
        self.key: bytes | None = None
        self.r_hat = self.j_hat = np.zeros(0)

    def _at(self, q: np.ndarray) -> None:
        if q.tobytes() == self.key:
            return
        cost, normal = self.session.normal_equations(q)
        k = len(normal.jtr)
        if not np.isfinite(cost) or not np.all(np.isfinite(normal.jtj)):
            # as the residuals' 1e6 for a failed run: the same ‖r̂‖², so lm backs off alike
            self.r_hat = np.full(k + 1, 1e6 * np.sqrt(normal.rows / (k + 1)))
            self.j_hat = np.zeros((k + 1, k))
        else:
            lam, vectors = np.linalg.eigh(normal.jtj)
            keep = lam > k * np.finfo(float).eps * max(float(lam.max()), 0.0)
            root = np.sqrt(np.where(keep, lam, 1.0))
            r_tilde = np.where(keep, vectors.T @ normal.jtr / root, 0.0)
            rest = max(cost - float(r_tilde @ r_tilde), 0.0)
            self.r_hat = np.append(r_tilde, np.sqrt(rest))
            self.j_hat = np.vstack([np.where(keep, root, 0.0)[:, None] * vectors.T, np.zeros(k)])
        self.key = q.tobytes()

    def residuals(self, q: np.ndarray) -> np.ndarray:
        self._at(q)
        return self.r_hat

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        self._at(q)
        return self.j_hat


TUNER = TunerSpec(
    "lm",
    "Levenberg–Marquardt on the residuals (SciPy least_squares), exact Jacobian",
    LevenbergMarquardtOptions,
    run,
    Needs(gradients=True),
    descent=True,
)

"""Which weight directions a drive determines, from the Gauss–Newton Hessian in log-weights.

The MPC's solution does not change when all five weights are multiplied by one
factor, so J is flat along log p + c·1 and a drive fixes the weights only up to
scale. More generally, the Gauss–Newton Hessian H = 2 JᵣᵀJᵣ of J with respect
to log p (Jᵣ = ∂r/∂log p, r the residuals) has one eigenvalue near zero per
direction the drive does not determine; its eigenvectors say which.

Standard errors come from one function, :func:`gauss_newton_covariance`: an SVD
of Jᵣ over the free weights with an explicit rank tolerance. A weight with a
component in the null space is not identifiable (standard error ∞): the drive
lets it move without changing J, so no finite error is true of it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .drive import DriveLog
from .evaluate import JACOBIAN, Evaluator
from .settings import WEIGHT_NAMES

# A direction whose singular value is below RANK_RTOL × the largest is a null direction:
# its standard error would be over 10⁶ times the best determined one's, and the exact
# sensitivities (refined QPs) are accurate far below that, so the cut is not noise-driven.
RANK_RTOL = 1e-6
# A weight is not identifiable once a null direction moves it by more than this share of
# the direction's length (below: moving it by a factor e needs a 10³-fold move of others).
NULL_SHARE = 1e-3


@dataclass(frozen=True, eq=False)
class Covariance:
    """Cov(θ) = σ² V_r diag(1/s²) V_rᵀ over the determined directions (SVD Jᵣ = U S Vᵀ).

    ``std_error`` is ∞ and ``determined`` False for a parameter with a component in
    the null space (``null_space``: columns spanning it); ``matrix`` has ∞ in such a
    parameter's row and column. ``rows`` counts the informative residual rows and
    σ² = ‖r‖²/(rows − rank).
    """

    matrix: np.ndarray
    std_error: np.ndarray
    determined: np.ndarray
    singular_values: np.ndarray
    rank: int
    null_space: np.ndarray
    sigma2: float
    rows: int


def gauss_newton_covariance(
    r: np.ndarray, jac: np.ndarray, informative: np.ndarray | None = None
) -> Covariance:
    """Covariance of the parameters θ of residuals r(θ) with Jacobian ``jac`` (M×k).

    ``informative`` marks the residual rows that measure something: in lattune the
    d, θ, κ rows of every sample after the first. The first sample is the closed
    loop's start, copied from the recording (r = 0 whatever the weights), and κ̇ is
    not measured (its tiny Q_J weight only keeps it from drifting). Counting such
    rows would inflate M and shrink σ² = ‖r‖²/(M − rank), making every weight look
    better determined than the drive allows.
    """
    rows = np.ones(r.size, dtype=bool) if informative is None else np.asarray(informative)
    r_i, j_i = r[rows], jac[rows]
    k = jac.shape[1]
    _, s, vt = np.linalg.svd(j_i, full_matrices=True)
    s = np.concatenate([s, np.zeros(k - s.size)])
    rank = int(np.sum(s > RANK_RTOL * s[0])) if s.size and s[0] > 0 else 0
    v_r, null = vt[:rank].T, vt[rank:].T
    dof = max(int(rows.sum()) - rank, 1)
    sigma2 = float(r_i @ r_i) / dof
    matrix = sigma2 * (v_r / s[:rank] ** 2) @ v_r.T
    determined = np.linalg.norm(null, axis=1) <= NULL_SHARE if null.size else np.ones(k, bool)
    matrix[~determined, :] = np.inf
    matrix[:, ~determined] = np.inf
    std_error = np.where(determined, np.sqrt(np.maximum(np.diag(matrix), 0.0)), np.inf)
    return Covariance(matrix, std_error, determined, s, rank, null, sigma2, int(rows.sum()))


def informative_rows(drives: Sequence[DriveLog]) -> np.ndarray:
    """The rows of the stacked residuals that measure something (see gauss_newton_covariance)."""
    masks = []
    for drive in drives:
        mask = np.zeros((drive.n_samples, 4), dtype=bool)
        mask[1:, :3] = True
        masks.append(mask.ravel())
    return np.concatenate(masks)


def residual_jacobian_log(
    evaluator: Evaluator, weights: np.ndarray, should_stop: Callable[[], bool] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Residuals r and ∂r/∂log p (M×5) over the evaluator's drives, exact."""
    weights = np.asarray(weights, dtype=float)
    evaluation = evaluator.evaluate(weights, want=JACOBIAN, should_stop=should_stop)[0]
    return evaluation.residuals, evaluation.jacobian * weights[None, :]


def identifiability(
    evaluator: Evaluator,
    weights: np.ndarray,
    free: np.ndarray,
    should_stop: Callable[[], bool] | None = None,
) -> dict[str, Any]:
    """Eigen-directions of the Gauss–Newton Hessian in log p and standard errors at ``weights``
    on the evaluator's drives.

    ``std_error`` / ``std_error_log`` are ∞ for the weights listed in
    ``not_identifiable``; ``null_directions`` span the free weights' null space in log p.
    """
    if not evaluator.has_sensitivities:
        return {
            "available": False,
            "reason": f"the {evaluator.backend.name} backend computes no sensitivities",
        }
    r, jac = residual_jacobian_log(evaluator, weights, should_stop)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(jac))):
        return {"available": False, "reason": "a closed-loop run failed at these weights"}
    return identifiability_report(
        r, jac, weights, free, informative_rows(evaluator.drives), evaluator.sim.parameter_names
    )


def identifiability_report(
    r: np.ndarray,
    jac: np.ndarray,
    weights: np.ndarray,
    free: np.ndarray,
    informative: np.ndarray,
    all_names: tuple[str, ...] = WEIGHT_NAMES,
) -> dict[str, Any]:
    """The report of :func:`identifiability` from residuals and ∂r/∂log p (M×P)."""
    rows = jac[informative]
    values, vectors = np.linalg.eigh(2.0 * rows.T @ rows)
    order = np.argsort(values)[::-1]
    values, vectors = values[order], vectors[:, order]
    scale = np.ones(len(all_names)) / np.sqrt(len(all_names))
    cov = gauss_newton_covariance(r, jac[:, free], informative)
    names = [n for n, f in zip(all_names, free, strict=True) if f]
    p_free = weights[free]
    return {
        "available": True,
        "eigenvalues": values.tolist(),
        "eigenvectors_log_weights": vectors.T.tolist(),
        "scale_direction_alignment": float(abs(vectors[:, -1] @ scale)),
        "relative_eigenvalues": (values / values[0]).tolist() if values[0] > 0 else [],
        "rank": cov.rank,
        "rank_rtol": RANK_RTOL,
        "singular_values_log": cov.singular_values.tolist(),
        "sigma2": cov.sigma2,
        "rows": cov.rows,
        "not_identifiable": [n for n, d in zip(names, cov.determined, strict=True) if not d],
        "null_directions": [dict(zip(names, v.tolist(), strict=True)) for v in cov.null_space.T],
        "std_error": dict(zip(names, (p_free * cov.std_error).tolist(), strict=True)),
        "std_error_log": dict(zip(names, cov.std_error.tolist(), strict=True)),
        "covariance_log": cov.matrix.tolist(),
    }

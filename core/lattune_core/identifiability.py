"""Which weight directions a drive determines, from the Gauss–Newton Hessian in log-weights.

The MPC's solution does not change when all five weights are multiplied by one
factor, so J is flat along log p + c·1 and a drive fixes the weights only up to
scale. More generally, the Gauss–Newton Hessian H = 2 JᵣᵀJᵣ of J with respect
to log p (Jᵣ = ∂r/∂log p, r the residuals) has one eigenvalue near zero per
direction the drive does not determine; its eigenvectors say which. Standard
errors of the free weights follow from the residual variance σ² = J/(M − k):
Cov(log p_free) = σ² (Jᵣ,freeᵀ Jᵣ,free)⁻¹, se(pᵢ) ≈ pᵢ·√Cov_ii.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .cost import Q_J
from .evaluate import Evaluator
from .settings import WEIGHT_NAMES


def residual_jacobian_log(
    evaluator: Evaluator, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Residuals r and ∂r/∂log p (M×5) over the evaluator's drives, exact."""
    evaluation = evaluator.evaluate(np.asarray(weights, dtype=float), sensitivities=True)[0]
    scale = np.sqrt(Q_J)[None, :, None]
    jac = [(s * scale).reshape(-1, 5) * weights[None, :] for s in evaluation.sensitivities or ()]
    return evaluation.residuals, np.vstack(jac)


def identifiability(evaluator: Evaluator, weights: np.ndarray, free: np.ndarray) -> dict[str, Any]:
    """Eigen-directions of the Gauss–Newton Hessian in log p and standard errors at ``weights``
    on the evaluator's drives."""
    if not evaluator.has_sensitivities:
        return {
            "available": False,
            "reason": f"the {evaluator.backend.name} backend computes no sensitivities",
        }
    r, jac = residual_jacobian_log(evaluator, weights)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(jac))):
        return {"available": False, "reason": "a closed-loop run failed at these weights"}
    hess = 2.0 * jac.T @ jac
    values, vectors = np.linalg.eigh(hess)
    order = np.argsort(values)[::-1]
    values, vectors = values[order], vectors[:, order]
    scale = np.ones(5) / np.sqrt(5.0)
    k = int(free.sum())
    sigma2 = float(r @ r) / max(r.size - k, 1)
    jf = jac[:, free]
    cov = sigma2 * np.linalg.pinv(jf.T @ jf)
    names = [n for n, f in zip(WEIGHT_NAMES, free, strict=True) if f]
    se_log = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return {
        "available": True,
        "eigenvalues": values.tolist(),
        "eigenvectors_log_weights": vectors.T.tolist(),
        "scale_direction_alignment": float(abs(vectors[:, -1] @ scale)),
        "relative_eigenvalues": (values / values[0]).tolist() if values[0] > 0 else [],
        "std_error": {
            n: float(weights[WEIGHT_NAMES.index(n)] * se)
            for n, se in zip(names, se_log, strict=True)
        },
        "std_error_log": dict(zip(names, se_log.tolist(), strict=True)),
    }

"""Derivative of a step that the reference planner took (softened bounds, or a QP that the
compiled solver could not certify), for the forward sensitivities.

The reference's answer U is given; the derivative of its u₀ with respect to
θ = (x₀, p) comes from the KKT system of the QP that produced it, on the
constraints active at U: the hard QP, the softened QP of ``Planner.solve_softened``
(inputs and one slack ε_c per state component, penalty ρ(ε² + ε) with
ρ = soft_penalty · max p), or its last resort with the input bounds alone. Which
one produced U is told by which one's KKT conditions U satisfies.
"""

from __future__ import annotations

import numpy as np

from ....reference import ReferencePath
from ..model import N_STATES
from ..planner import Plan, condense, horizon_reference, prediction_matrices
from ..settings import PlannerSettings

_ACTIVE = 1e-7  # relative slack below which a constraint counts as active at U
_KKT = 1e-6  # relative KKT residual and multiplier sign tolerance


def _kkt_derivative(
    hess: np.ndarray,
    lin: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    d_hess: list[np.ndarray],
    d_lin: np.ndarray,
    d_b: np.ndarray,
    y: np.ndarray,
) -> tuple[np.ndarray, bool]:
    """dy₀/dθ of min ½yᵀPy + cᵀy s.t. A y ≥ b on the constraints active at y, and whether y
    satisfies this QP's KKT conditions. d_hess[j] = ∂P/∂p_j (P does not depend on x₀)."""
    slack = a @ y - b
    act = slack <= _ACTIVE * (1.0 + np.abs(b) + np.abs(a) @ np.abs(y))
    aa = a[act]
    grad = hess @ y + lin
    lam = np.linalg.lstsq(aa.T, grad, rcond=None)[0] if aa.size else np.empty(0)
    size = 1.0 + np.abs(grad).max() + np.abs(lam).max(initial=0.0)
    consistent = bool(
        np.abs(grad - aa.T @ lam).max() <= _KKT * size and np.all(lam >= -_KKT * size)
    )
    # Jacobi-scale the variables and normalise the rows: unscaled, the KKT matrix spans
    # ~16 decades (H ~ 1e10, ρ ~ 1e6, unit rows) and a least-squares solve would cut it.
    dsc = 1.0 / np.sqrt(np.diag(hess))
    aa_s = aa * dsc[None, :]
    norms = np.linalg.norm(aa_s, axis=1)
    aa_s /= norms[:, None]
    ny, na = len(y), int(act.sum())
    kkt = np.zeros((ny + na, ny + na))
    kkt[:ny, :ny] = hess * dsc[:, None] * dsc[None, :]
    kkt[:ny, ny:] = -aa_s.T
    kkt[ny:, :ny] = aa_s
    rhs = np.zeros((ny + na, d_lin.shape[1]))
    rhs[:ny] = -d_lin
    for j, dh in enumerate(d_hess):
        rhs[:ny, 4 + j] -= dh @ y
    rhs[:ny] *= dsc[:, None]
    rhs[ny:] = d_b[act] / norms[:, None]
    try:
        sol = np.linalg.solve(kkt, rhs)
    except np.linalg.LinAlgError:  # dependent active rows (a degenerate vertex)
        sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
    return dsc[0] * sol[0], consistent


def step_derivative(
    x0: np.ndarray,
    v: float,
    s: float,
    reference: ReferencePath,
    weights: np.ndarray,
    settings: PlannerSettings,
    plan: Plan,
) -> tuple[np.ndarray, np.ndarray]:
    """(∂u₀/∂x₀, ∂u₀/∂p) of the reference planner's step ``plan`` from x₀."""
    n = settings.horizon
    qp = condense(x0, v, s, reference, weights, settings)
    phi, gamma, _ = prediction_matrices(v, settings.ts, n)
    _, r = horizon_reference(reference, s, v, settings)
    comp = np.arange(N_STATES * n) % N_STATES
    d_h = [2.0 * gamma[comp == c].T @ gamma[comp == c] for c in range(4)] + [2.0 * np.eye(n)]
    d_g = np.zeros((n, 9))
    d_g[:, :4] = 2.0 * gamma.T @ (np.asarray(weights[:4])[comp][:, None] * phi)
    for c in range(4):
        d_g[:, 4 + c] = 2.0 * gamma[comp == c].T @ (qp.free - r)[comp == c]
    eye = np.eye(n)
    box_a = np.vstack([eye, -eye])
    box_b = np.concatenate([qp.lb, -qp.ub])
    rows_a = np.vstack([gamma, -gamma])
    rows_b = np.concatenate([qp.lb_a, -qp.ub_a])
    rows_db = np.zeros((2 * len(comp), 9))
    rows_db[:, :4] = np.vstack([-phi, phi])
    u = plan.u

    def hard(with_rows: bool) -> tuple[np.ndarray, bool]:
        a = np.vstack([box_a, rows_a]) if with_rows else box_a
        b = np.concatenate([box_b, rows_b]) if with_rows else box_b
        db = np.vstack([np.zeros((2 * n, 9)), rows_db]) if with_rows else np.zeros((2 * n, 9))
        return _kkt_derivative(qp.h, qp.g, a, b, d_h, d_g, db, u)

    def soft() -> tuple[np.ndarray, bool]:
        rho = settings.soft_penalty * float(np.max(weights))
        d_rho = np.zeros(5)
        d_rho[int(np.argmax(weights))] = settings.soft_penalty
        ax = gamma @ u
        viol = np.maximum(qp.lb_a - ax, ax - qp.ub_a)
        eps = np.array([max(0.0, viol[comp == c].max()) for c in range(4)])
        sel = np.eye(4)[comp]
        hess = np.zeros((n + 4, n + 4))
        hess[:n, :n] = qp.h
        hess[n:, n:] = 2.0 * rho * np.eye(4)
        lin = np.concatenate([qp.g, np.full(4, rho)])
        d_hess = []
        for j in range(5):
            dh = np.zeros((n + 4, n + 4))
            dh[:n, :n] = d_h[j]
            dh[n:, n:] = 2.0 * d_rho[j] * np.eye(4)
            d_hess.append(dh)
        d_lin = np.zeros((n + 4, 9))
        d_lin[:n] = d_g
        d_lin[n:, 4:] = d_rho[None, :]
        a = np.block(
            [
                [box_a, np.zeros((2 * n, 4))],
                [np.zeros((4, n)), np.eye(4)],
                [rows_a, np.vstack([sel, sel])],
            ]
        )
        b = np.concatenate([box_b, np.zeros(4), rows_b])
        db = np.vstack([np.zeros((2 * n + 4, 9)), rows_db])
        return _kkt_derivative(hess, lin, a, b, d_hess, d_lin, db, np.concatenate([u, eps]))

    attempts = (soft, lambda: hard(False)) if plan.softened else (lambda: hard(True),)
    for attempt in attempts:
        du, consistent = attempt()
        if consistent:
            break
    # if U satisfies none of them to tolerance (an inexact solver answer), the last
    # structure's KKT solve on the constraints active at U is the best linearisation left
    return du[:4], du[4:]

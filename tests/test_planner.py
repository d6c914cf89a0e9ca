"""The MPC's solution is the QP's optimum: KKT conditions, and an independent solve agrees.

The independent solve uses the sparse (non-condensed) formulation, with states
as variables and the model as equality constraints, solved by quadprog
(Goldfarb–Idnani): neither the condensing code nor qpOASES is involved.
"""

import numpy as np
import pytest
import quadprog
from scipy.optimize import nnls

from lattune_core.components.paper_mpc.model import discretize
from lattune_core.components.paper_mpc.planner import Planner, condense, horizon_reference
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.reference import ReferencePath

SETTINGS = PlannerSettings()


def curve() -> ReferencePath:
    """A left curve, a hairpin tighter than the planner's κ bound (0.04), a long right curve."""
    s = np.linspace(0.0, 1500.0, 601)
    kappa = (
        np.where((s > 150) & (s < 400), 0.012, 0.0)
        + np.where((s > 450) & (s < 480), 0.06, 0.0)
        - np.where(s > 600, 0.006, 0.0)
    )
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * np.diff(s))])
    return ReferencePath(s, theta, kappa)


def start(d: float, s: float, dtheta: float = 0.0, kappa: float = 0.0) -> np.ndarray:
    """A start state at arc length s, heading relative to the reference's."""
    return np.array([d, float(curve().sample(np.array([s]))[0][0]) + dtheta, kappa, 0.0])


CASES = {
    # (x0, v, s, weights): no bound active / input bounds active / state (κ) bounds active
    "interior": (start(0.001, 10.0), 10.0, 10.0, P0),
    "input bounds": (start(1.2, 120.0, 0.05), 25.0, 120.0, P0),
    "state bounds": (start(0.0, 420.0, 0.0, 0.0), 10.0, 420.0, P0),
}


def independent_solve(x0, v, s, weights, settings: PlannerSettings) -> tuple[np.ndarray, float]:
    """Optimal U and cost of the sparse formulation, w = [x₁ … x_N, u₀ … u_{N−1}], by quadprog."""
    n = settings.horizon
    a, b, e = discretize(v, settings.ts)
    z, r = horizon_reference(curve(), s, v, settings)
    nx = 4 * n
    # cost Σ (xₙ − rₙ)ᵀ Q (xₙ − rₙ) + w_u uₙ²  =  ½ wᵀ P w − qᵀ w + const
    p_diag = 2.0 * np.concatenate([np.tile(weights[:4], n), np.full(n, weights[4])])
    q_lin = np.concatenate([2.0 * np.tile(weights[:4], n) * r, np.zeros(n)])
    # model: xₙ₊₁ − A xₙ − B uₙ = E zₙ (x₀ given)
    eq = np.zeros((nx, nx + n))
    rhs = np.zeros(nx)
    for k in range(n):
        eq[4 * k : 4 * k + 4, 4 * k : 4 * k + 4] = np.eye(4)
        if k > 0:
            eq[4 * k : 4 * k + 4, 4 * (k - 1) : 4 * k] = -a
        eq[4 * k : 4 * k + 4, nx + k] = -b
        rhs[4 * k : 4 * k + 4] = e * z[k] + (a @ x0 if k == 0 else 0.0)
    lo = np.concatenate([np.tile(settings.x_min, n), np.full(n, settings.u_min)])
    hi = np.concatenate([np.tile(settings.x_max, n), np.full(n, settings.u_max)])
    eye = np.eye(nx + n)
    # quadprog: min ½ wᵀ G w − aᵀ w  s.t.  Cᵀ w ≥ b, the first meq rows equalities
    c = np.vstack([eq, eye, -eye]).T
    bvec = np.concatenate([rhs, lo, -hi])
    w, cost, *_ = quadprog.solve_qp(np.diag(p_diag), q_lin, c, bvec, meq=nx)
    const = float(np.tile(weights[:4], n) @ (r * r))
    return w[nx:], cost + const


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner(SETTINGS)


@pytest.mark.parametrize("case", sorted(CASES))
def test_solution_satisfies_kkt(planner: Planner, case: str) -> None:
    x0, v, s, w = CASES[case]
    qp = condense(x0, v, s, curve(), w, SETTINGS)
    u = planner.solve_qp(qp, w).u
    gx = qp.gmat @ u
    tol = 1e-9
    assert np.all(u >= qp.lb - tol) and np.all(u <= qp.ub + tol)
    assert np.all(gx >= qp.lb_a - tol) and np.all(gx <= qp.ub_a + tol)
    # Multipliers of the active constraints by least squares on the stationarity condition,
    # H u + g + Gᵀ μ_a + μ_x = 0, with the sign each side requires.
    act_lo = np.isclose(gx, qp.lb_a, atol=1e-9)
    act_hi = np.isclose(gx, qp.ub_a, atol=1e-9)
    box_lo = np.isclose(u, qp.lb, atol=1e-12)
    box_hi = np.isclose(u, qp.ub, atol=1e-12)
    cols = [qp.gmat[i] for i in np.flatnonzero(act_lo | act_hi)]
    cols += [np.eye(len(u))[j] for j in np.flatnonzero(box_lo | box_hi)]
    grad = qp.h @ u + qp.g
    if cols:
        c = np.array(cols).T
        mu, *_ = np.linalg.lstsq(c, -grad, rcond=None)
        sign = np.concatenate(
            [
                np.where(act_hi, 1.0, -1.0)[act_lo | act_hi],
                np.where(box_hi, 1.0, -1.0)[box_lo | box_hi],
            ]
        )
        assert np.all(mu * sign >= -1e-8 * np.abs(grad).max())
        residual = grad + c @ mu
    else:
        residual = grad
    assert np.linalg.norm(residual) <= 1e-8 * max(1.0, np.linalg.norm(qp.g))
    if case == "interior":
        assert not cols
    else:
        assert cols, f"case {case!r} should have active bounds"


@pytest.mark.parametrize("case", sorted(CASES))
def test_matches_independent_sparse_solve(planner: Planner, case: str) -> None:
    x0, v, s, w = CASES[case]
    plan = planner.solve(x0, v, s, curve(), w)
    theirs, their_cost = independent_solve(x0, v, s, w, SETTINGS)
    _, r = horizon_reference(curve(), s, v, SETTINGS)
    err = plan.x.ravel() - r
    our_cost = float(err @ (np.tile(w[:4], SETTINGS.horizon) * err) + w[4] * plan.u @ plan.u)
    assert our_cost == pytest.approx(their_cost, rel=1e-9)
    # the first input is what the closed loop applies
    assert plan.u[0] == pytest.approx(theirs[0], abs=1e-7)
    np.testing.assert_allclose(plan.u, theirs, atol=1e-5)


def test_state_bounds_are_active_in_the_state_bound_case(planner: Planner) -> None:
    x0, v, s, w = CASES["state bounds"]
    x = planner.solve(x0, v, s, curve(), w).x
    hits = np.isclose(x, SETTINGS.x_max, atol=1e-9) | np.isclose(x, SETTINGS.x_min, atol=1e-9)
    assert hits.any()


def test_infeasible_start_is_softened_not_failed(planner: Planner) -> None:
    # |d| = 3 m is outside x_max: the hard QP is infeasible, the softened one is not.
    plan = planner.solve(np.array([3.0, 0.0, 0.0, 0.0]), 20.0, 50.0, curve(), P0)
    assert plan.softened
    assert np.all(np.isfinite(plan.u))
    assert np.all(plan.u <= SETTINGS.u_max + 1e-12) and np.all(plan.u >= SETTINGS.u_min - 1e-12)


# Starts outside the state bounds: off the road, and the UKF's sigma points (κ five times
# its bound, heading off), where a hot-started solver used to fail or depend on history.
INFEASIBLE = [
    (np.array([3.0, 0.0, 0.0, 0.0]), 20.0, 50.0),
    (start(0.3, 200.0, 0.02, 0.19), 25.0, 200.0),
    (start(-2.6, 430.0, -0.1, -0.12), 12.0, 430.0),
]


def softened_kkt_residual(x0, v, s, weights, u: np.ndarray) -> float:
    """Relative stationarity residual of the softened QP at U, with ε_c the largest violation
    of state component c, over multipliers λ ≥ 0 (non-negative least squares) of the
    constraints active there, written aᵢᵀy ≥ bᵢ in y = [U, ε]:
    min ½UᵀHU + gᵀU + ρ(εᵀε + Σε) s.t. x_min − ε ≤ x ≤ x_max + ε, ε ≥ 0, u_min ≤ U ≤ u_max."""
    qp = condense(x0, v, s, curve(), weights, SETTINGS)
    n = len(u)
    rho = SETTINGS.soft_penalty * float(np.max(weights))
    gx = qp.gmat @ u
    comp = np.arange(len(gx)) % 4
    viol = np.maximum(qp.lb_a - gx, gx - qp.ub_a)
    eps = np.array([max(0.0, viol[comp == c].max()) for c in range(4)])
    grad = np.concatenate([qp.h @ u + qp.g, rho * (2.0 * eps + 1.0)])
    sel = np.eye(4)[comp]
    eye = np.eye(n + 4)
    tol = 1e-9 * (1.0 + np.abs(gx) + eps[comp])  # ε reaches hundreds of metres here
    normals = [
        np.hstack([qp.gmat, sel])[np.abs(gx + eps[comp] - qp.lb_a) <= tol],
        np.hstack([-qp.gmat, sel])[np.abs(qp.ub_a + eps[comp] - gx) <= tol],
        eye[:n][u <= qp.lb + 1e-9 * np.abs(qp.lb)],
        -eye[:n][u >= qp.ub - 1e-9 * np.abs(qp.ub)],
        eye[n:][eps <= 0.0],
    ]
    a = np.vstack(normals)
    dsc = 1.0 / np.sqrt(np.concatenate([np.diag(qp.h), np.full(4, 2.0 * rho)]))
    _, residual = nnls((a * dsc[None, :]).T, grad * dsc)
    return residual / np.linalg.norm(grad * dsc)


def test_softened_plan_is_the_softened_qps_optimum_whatever_came_before() -> None:
    planner = Planner(SETTINGS)
    first = [planner.solve(x0, v, s, curve(), P0) for x0, v, s in INFEASIBLE]
    again = [planner.solve(x0, v, s, curve(), P0) for x0, v, s in reversed(INFEASIBLE)][::-1]
    for (x0, v, s), plan, repeat in zip(INFEASIBLE, first, again, strict=True):
        assert plan.softened
        np.testing.assert_array_equal(plan.u, repeat.u)
        assert np.all(plan.u >= SETTINGS.u_min - 1e-12) and np.all(plan.u <= SETTINGS.u_max + 1e-12)
        assert softened_kkt_residual(x0, v, s, P0, plan.u) <= 1e-7

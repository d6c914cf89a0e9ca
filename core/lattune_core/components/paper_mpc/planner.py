"""The lateral MPC planner as a condensed QP, and its CasADi/qpOASES reference solver.

Over N steps of Ts with v held, the predicted states X = [x₁ … x_N] are
X = Φ x₀ + Γ U + Λ Z (U the inputs u₀…u_{N−1}, Z the reference headings θ_r,n at
the predicted arc lengths s_n = s + n v Ts). The planner minimises

    Σₙ₌₁ᴺ (xₙ − x_r,ₙ)ᵀ Q (xₙ − x_r,ₙ) + w_u Σₙ₌₀ᴺ⁻¹ uₙ²,   Q = diag(w_d, w_θ, w_κ, w_κ̇)

with x_r,ₙ = [0, θ_r, κ_r, κ̇_r](s_n), subject to x_min ≤ xₙ ≤ x_max and
u_min ≤ uₙ ≤ u_max. The Hessian H = 2(Γᵀ Q̄ Γ + w_u I) is linear in the weights
and, with them, spans about twelve decades; the solver sees it scaled by
D = diag(H)^(-1/2) so that it stays accurate.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from ... import plants
from ...backends import Backend
from ...drive import DriveLog
from ...errors import SolverError
from ...reference import ReferencePath
from ...sim import Simulation, Stopped, Trace
from .checks import corridor, diverged
from .loop import advance, held_heading, initial_state
from .model import N_STATES, discretize
from .settings import PlannerSettings

if TYPE_CHECKING:
    import casadi as ca

# CasADi and quadprog are imported where a planner is built or a softened QP solved: the
# condensed QP above is shared with the fast backend, which needs neither.


@lru_cache(maxsize=256)
def _prediction(v: float, ts: float, horizon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a, b, e = discretize(v, ts)
    n = N_STATES
    phi = np.zeros((n * horizon, n))
    gamma = np.zeros((n * horizon, horizon))
    lam = np.zeros((n * horizon, horizon))
    a_pow = [np.eye(n)]
    for _ in range(horizon):
        a_pow.append(a_pow[-1] @ a)
    for i in range(horizon):
        phi[n * i : n * i + n] = a_pow[i + 1]
        for j in range(i + 1):
            gamma[n * i : n * i + n, j] = a_pow[i - j] @ b
            lam[n * i : n * i + n, j] = a_pow[i - j] @ e
    for m in (phi, gamma, lam):
        m.flags.writeable = False
    return phi, gamma, lam


def prediction_matrices(
    v: float, ts: float, horizon: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Φ (4N×4), Γ (4N×N), Λ (4N×N) of X = Φ x₀ + Γ U + Λ Z; they depend on v only."""
    return _prediction(float(v), float(ts), int(horizon))


def horizon_reference(
    reference: ReferencePath, s: float, v: float, settings: PlannerSettings
) -> tuple[np.ndarray, np.ndarray]:
    """Z (the headings θ_r each step holds) and R = x_r,1…x_r,N stacked (4N), s_n = s + n v Ts."""
    n_steps = settings.horizon
    s_pred = s + v * settings.ts * np.arange(n_steps + 1)
    theta, kappa, dkappa = reference.sample(s_pred)
    r = np.column_stack([np.zeros(n_steps), theta[1:], kappa[1:], v * dkappa[1:]]).ravel()
    if settings.heading_hold == "midstep":
        z = reference.sample(s_pred[:-1] + 0.5 * v * settings.ts)[0]
    else:
        z = theta[:-1]
    return z, r


@dataclass(frozen=True)
class CondensedQP:
    """min ½UᵀHU + gᵀU s.t. lb_a ≤ G U ≤ ub_a, u_min ≤ U ≤ u_max; free = Φx₀ + ΛZ."""

    h: np.ndarray
    g: np.ndarray
    gmat: np.ndarray
    lb_a: np.ndarray
    ub_a: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    free: np.ndarray


def condense(
    x0: np.ndarray,
    v: float,
    s: float,
    reference: ReferencePath,
    weights: np.ndarray,
    settings: PlannerSettings,
) -> CondensedQP:
    """The planner's QP in the inputs only, for one solve from x₀ at arc length s."""
    n_steps = settings.horizon
    phi, gamma, lam = prediction_matrices(v, settings.ts, n_steps)
    z, r = horizon_reference(reference, s, v, settings)
    q = np.tile(np.asarray(weights[:4], dtype=float), n_steps)
    free = phi @ x0 + lam @ z
    qg = gamma * q[:, None]
    h = 2.0 * (gamma.T @ qg + weights[4] * np.eye(n_steps))
    g = 2.0 * qg.T @ (free - r)
    x_lo = np.tile(settings.x_min, n_steps)
    x_hi = np.tile(settings.x_max, n_steps)
    return CondensedQP(
        h=h,
        g=g,
        gmat=gamma,
        lb_a=x_lo - free,
        ub_a=x_hi - free,
        lb=np.full(n_steps, settings.u_min),
        ub=np.full(n_steps, settings.u_max),
        free=free,
    )


@dataclass(frozen=True)
class Plan:
    """The optimal inputs U over the horizon, the predicted states (N×4), and whether the
    state bounds had to be softened to make the QP feasible."""

    u: np.ndarray
    x: np.ndarray
    softened: bool = False


def polish_on_active_set(
    qp: CondensedQP, scale: np.ndarray, u_scaled: np.ndarray, lam_a: np.ndarray, lam_x: np.ndarray
) -> np.ndarray | None:
    """Re-solve the QP's KKT system exactly on the active set the solver reported.

    An active-set solver stops within its tolerance and, when hot-started, at a
    point that depends on the previous solve; the equality-constrained KKT solve
    on the same active set gives the exact optimum, so a run is a pure function of
    its inputs. Returns None when the active set does not check out (then the
    solver's answer stands).
    """
    n = len(scale)
    h = qp.h * scale[:, None] * scale[None, :]
    g = qp.g * scale
    gm = qp.gmat * scale[None, :]
    lb, ub = qp.lb / scale, qp.ub / scale
    # qpOASES reports exact zeros for inactive constraints; any other multiplier marks its
    # working set, weakly active ones included, which keeps the KKT solve on the same face.
    box = lam_x != 0.0
    rows = np.flatnonzero(lam_a != 0.0)
    u = np.zeros(n)
    u[box] = np.where(lam_x[box] > 0, ub[box], lb[box])
    free = ~box
    rhs_rows = np.where(lam_a[rows] > 0, qp.ub_a[rows], qp.lb_a[rows])
    c = gm[np.ix_(rows, free)]
    nf, nr = int(free.sum()), len(rows)
    kkt = np.zeros((nf + nr, nf + nr))
    kkt[:nf, :nf] = h[np.ix_(free, free)]
    kkt[:nf, nf:] = c.T
    kkt[nf:, :nf] = c
    rhs = np.concatenate(
        [-(g[free] + h[np.ix_(free, box)] @ u[box]), rhs_rows - gm[np.ix_(rows, box)] @ u[box]]
    )
    try:
        sol = np.linalg.solve(kkt, rhs)
    except np.linalg.LinAlgError:
        return None
    u[free] = sol[:nf]
    mult = sol[nf:]
    box_mult = -(h @ u + g + gm[rows].T @ mult)[box]
    size = 1.0 + max(np.abs(mult).max(initial=0.0), np.abs(box_mult).max(initial=0.0))
    if np.any(mult * np.sign(lam_a[rows]) < -1e-7 * size):
        return None
    if np.any(box_mult * np.sign(lam_x[box]) < -1e-7 * size):
        return None
    ax = gm @ u
    slack = 1e-8 * (1.0 + np.abs(ax))
    if np.any(ax < qp.lb_a - slack) or np.any(ax > qp.ub_a + slack):
        return None
    if np.any(u[free] < lb[free] - 1e-8) or np.any(u[free] > ub[free] + 1e-8):
        return None
    if np.max(np.abs(u - u_scaled)) > 1e-3 * (1.0 + np.abs(u_scaled).max()):
        return None
    return u


_STDOUT_LOCK = threading.Lock()


@contextmanager
def _stdout_silenced() -> Iterator[None]:
    """qpOASES prints its banner to fd 1 whatever printLevel says; keep stdout clean for pipes."""
    with _STDOUT_LOCK:
        try:
            fd = os.dup(1)
        except OSError:
            yield
            return
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


def _qpoases(name: str, n: int, m: int) -> ca.Function:
    import casadi as ca

    with _stdout_silenced():
        return ca.conic(
            name,
            "qpoases",
            {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)},
            {"printLevel": "none", "error_on_fail": False, "sparse": False},
        )


class Planner:
    """Reference planner: the condensed QP, Jacobi-scaled, solved by qpOASES through CasADi.

    When the state bounds make the QP infeasible (a drive that starts outside
    them, a sensor spike), it solves again with the state bounds softened by one
    slack per state component, penalised by ``soft_penalty`` · max(w) · (ε² + ε)
    so that the penalty keeps its meaning when all weights are scaled. That QP is
    solved by quadprog (Goldfarb–Idnani, no state between calls), not qpOASES: a
    hot-started qpOASES failed on 334 of 400 softened QPs met by the UKF's sigma
    points, where a cold start failed on 2, so its answer depended on the previous
    solve; quadprog solved all 400, agreeing with the cold qpOASES to 6e−14.
    """

    def __init__(self, settings: PlannerSettings) -> None:
        self.settings = settings
        n = settings.horizon
        self._solver = _qpoases("lattune_mpc", n, N_STATES * n)

    def solve(
        self,
        x0: np.ndarray,
        v: float,
        s: float,
        reference: ReferencePath,
        weights: np.ndarray,
        *,
        infeasible: str | None = None,
    ) -> Plan:
        """Plan from x₀. ``infeasible`` (why) says the caller has already proved the hard QP
        infeasible, so the softened QP is solved straight away."""
        qp = condense(x0, v, s, reference, weights, self.settings)
        if infeasible is not None:
            return self.solve_softened(qp, weights, infeasible)
        return self.solve_qp(qp, weights)

    def solve_qp(self, qp: CondensedQP, weights: np.ndarray | None = None) -> Plan:
        scale = 1.0 / np.sqrt(np.diag(qp.h))
        sol = self._solver(
            h=qp.h * scale[:, None] * scale[None, :],
            g=qp.g * scale,
            a=qp.gmat * scale[None, :],
            lba=qp.lb_a,
            uba=qp.ub_a,
            lbx=qp.lb / scale,
            ubx=qp.ub / scale,
        )
        stats = self._solver.stats()
        if not stats.get("success", False):
            return self.solve_softened(qp, weights, str(stats.get("return_status", "failure")))
        u_scaled = np.asarray(sol["x"]).ravel()
        polished = polish_on_active_set(
            qp, scale, u_scaled, np.asarray(sol["lam_a"]).ravel(), np.asarray(sol["lam_x"]).ravel()
        )
        u = (u_scaled if polished is None else polished) * scale
        x = (qp.free + qp.gmat @ u).reshape(-1, N_STATES)
        return Plan(u=u, x=x)

    def solve_softened(self, qp: CondensedQP, weights: np.ndarray | None, why: str) -> Plan:
        """The QP with softened state bounds; ``why`` the hard QP failed (for the message)."""
        n = len(qp.lb)
        scale = 1.0 / np.sqrt(np.diag(qp.h))
        rho = self.settings.soft_penalty * (1.0 if weights is None else float(np.max(weights)))
        # slacks scaled like the inputs: ε = ε̃ / √(2ρ), so the Hessian keeps a unit diagonal
        eps_scale = 1.0 / np.sqrt(2.0 * rho)
        h = np.eye(n + N_STATES)
        h[:n, :n] = qp.h * scale[:, None] * scale[None, :]
        g = np.concatenate([qp.g * scale, np.full(N_STATES, rho * eps_scale)])
        gm = qp.gmat * scale[None, :]
        lo, hi = qp.lb / scale, qp.ub / scale
        # rows that no input in the box can violate stay slack whatever ε is: leave them out
        row_min = np.minimum(gm * lo, gm * hi).sum(axis=1)
        row_max = np.maximum(gm * lo, gm * hi).sum(axis=1)
        low = np.flatnonzero(row_min < qp.lb_a)
        high = np.flatnonzero(row_max > qp.ub_a)
        sel = np.eye(N_STATES)[np.arange(len(qp.lb_a)) % N_STATES] * eps_scale
        eye = np.eye(n + N_STATES)
        rows = np.vstack(
            [
                np.hstack([gm[low], sel[low]]),  # Γ_r U + ε_c ≥ x_min − free
                np.hstack([-gm[high], sel[high]]),  # −Γ_r U + ε_c ≥ free − x_max
                eye[:n],
                -eye[:n],
                eye[n:],  # ε ≥ 0
            ]
        )
        bound = np.concatenate([qp.lb_a[low], -qp.ub_a[high], lo, -hi, np.zeros(N_STATES)])
        import quadprog

        try:
            y = quadprog.solve_qp(h, -g, rows.T, bound)[0]
        except ValueError as exc:  # quadprog: "matrix G is not positive definite" and kin
            return self._solve_input_bounds_only(
                qp, scale, f"{why}; with softened state bounds: {exc}"
            )
        # quadprog meets the bounds of the scaled inputs to rounding; unscaled, clip that away
        u = np.clip(y[:n] * scale, qp.lb, qp.ub)
        x = (qp.free + qp.gmat @ u).reshape(-1, N_STATES)
        return Plan(u=u, x=x, softened=True)

    def _solve_input_bounds_only(self, qp: CondensedQP, scale: np.ndarray, why: str) -> Plan:
        """Last resort, where even the softened QP defeats the solver numerically: plan
        with the input bounds alone."""
        import quadprog

        n = len(scale)
        eye = np.eye(n)
        try:
            u_scaled = quadprog.solve_qp(
                qp.h * scale[:, None] * scale[None, :],
                -qp.g * scale,
                np.vstack([eye, -eye]).T,
                np.concatenate([qp.lb / scale, -qp.ub / scale]),
            )[0]
        except ValueError as exc:
            raise SolverError(f"{why}; with input bounds only: {exc}") from None
        u = np.clip(u_scaled * scale, qp.lb, qp.ub)
        return Plan(u=u, x=(qp.free + qp.gmat @ u).reshape(-1, N_STATES), softened=True)


@lru_cache(maxsize=8)
def reference_planner(settings: PlannerSettings) -> Planner:
    """One CasADi planner per settings: building the solver costs more than a solve."""
    return Planner(settings)


def run_reference(
    drive: DriveLog,
    sim: Simulation | PlannerSettings,
    theta: np.ndarray,
    should_stop: Callable[[], bool] | None = None,
) -> Trace:
    """One closed-loop run with the CasADi reference planner (the ``casadi`` backend's run).

    The weights at each sample come from the simulation's schedule, and the step from
    its plant (:mod:`.components.plants`), both written here again from their
    definitions rather than shared with the compiled backend's arrays.
    """
    sim = Simulation.of(sim)
    settings = sim.planner
    planner = reference_planner(settings)
    theta = np.asarray(theta, dtype=float)
    plant = sim.plant_for(theta)
    n = drive.n_samples
    hats = sim.schedule.hats(drive.v)
    weights = sim.schedule.per_sample(theta[None, :], hats, len(sim.weight_names))[0]
    zs = np.array([held_heading(drive, settings, k) for k in range(n - 1)])
    lag = None if plant.ideal else plant.prepare(drive, zs)
    states = np.full((n, 4), np.nan)  # the planner's: [d, θ, κ_p, κ̇_p] on a delay_lag plant
    vehicle = np.full((n, 4), np.nan)  # what the vehicle did: [d, θ, κ_a, κ̇_a]
    inputs = np.full(n - 1, np.nan)
    softened = np.zeros(n - 1, dtype=bool)
    x = initial_state(drive)
    states[0] = vehicle[0] = x
    dt = drive.dt
    bound = corridor(settings)
    for k in range(n - 1):
        if should_stop is not None and k % 64 == 0 and should_stop():
            raise Stopped
        ref = drive.reference_at(k)
        v, s = float(drive.v[k]), float(drive.s[k])
        try:
            plan = planner.solve(x, v, s, ref, weights[k if len(weights) > 1 else 0])
        except SolverError as exc:
            failure = f"sample {k} (t = {drive.t[k]:.2f} s): {exc}"
            return Trace(vehicle, inputs, np.flatnonzero(softened), failure)
        inputs[k] = plan.u[0]
        if lag is None:
            x = advance(x, plan.u[0], v, float(dt[k]), float(zs[k]))
            vehicle[k + 1] = x
        else:
            x, actual = plants.advance(
                lag, k, float(dt[k]), v, float(zs[k]), x, vehicle[k, 2:], states, inputs
            )
            vehicle[k + 1] = [x[0], x[1], *actual]
        states[k + 1] = x
        softened[k] = plan.softened
        if abs(x[0]) > bound:
            return Trace(
                vehicle, inputs, np.flatnonzero(softened), diverged(drive, settings, k + 1, x)
            )
    return Trace(vehicle, inputs, np.flatnonzero(softened))


def step_reference(
    drive: DriveLog,
    sim: Simulation | PlannerSettings,
    k: int,
    states: np.ndarray,
    theta: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """One closed-loop step for many (x, θ) pairs (ideal plant); failed QPs apply u = 0
    and are marked."""
    sim = Simulation.of(sim)
    if not sim.plant.ideal:
        raise ValueError("a single closed-loop step needs the ideal plant")
    settings = sim.planner
    planner = reference_planner(settings)
    hats = sim.schedule.hats(drive.v[k : k + 1])
    weights = sim.schedule.per_sample(theta, hats, len(sim.weight_names))[:, 0]
    ref = drive.reference_at(k)
    v, s, dt = float(drive.v[k]), float(drive.s[k]), float(drive.dt[k])
    z = held_heading(drive, settings, k)
    out = np.empty_like(states)
    failed = np.zeros(len(states), dtype=bool)
    for i, (x, w) in enumerate(zip(states, weights, strict=True)):
        try:
            u = planner.solve(x, v, s, ref, w).u[0]
        except SolverError:
            failed[i], u = True, 0.0
        out[i] = advance(x, u, v, dt, z)
    return out, failed


BACKEND = Backend(name="casadi", run=run_reference, step=step_reference)

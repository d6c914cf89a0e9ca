"""The fast (numba) backend against the CasADi reference on the sample logs.

Trajectories and costs agree to 1e−6 at p₀ and where input and state bounds are
active; single QPs agree and satisfy their KKT conditions; exact gradients agree
with central differences; batched runs equal separate ones; an infeasible start
is softened exactly where the reference softens it, and says so.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

from lattune_core.closed_loop import closed_loop, closed_loop_step
from lattune_core.components.paper_mpc import CHANNELS, Q_J, fast
from lattune_core.components.paper_mpc.planner import (
    condense,
    prediction_matrices,
    reference_planner,
)
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.cost import tracking_cost
from lattune_core.drive import DriveLog
from lattune_core.errors import ConfigError
from lattune_core.parameters import Schedule
from lattune_core.plants import Plant
from lattune_core.problem import TuningProblem
from lattune_core.reference import ReferencePath
from lattune_core.repair import segment
from lattune_core.sim import Simulation
from lattune_core.tuning import TuningSession, tune

DEFAULT = PlannerSettings()
# Tight input and κ̇ bounds with a 1.6 m start offset: the input bounds bind in hundreds of
# QPs along either log (u₀ itself at times), the κ̇ rows in dozens, and nothing is softened.
ACTIVE = PlannerSettings(
    x_min=(-2.0, -1000.0, -0.04, -0.01),
    x_max=(2.0, 1000.0, 0.04, 0.01),
    u_min=-0.03,
    u_max=0.03,
)
ACTIVE_OFFSET = 1.6
INFEASIBLE_OFFSET = 2.2  # beyond |d| ≤ 2 m: the first steps' QPs have no solution


def starting_at(drive: DriveLog, d0: float) -> DriveLog:
    """The drive with its first recorded offset (the closed loop's start) set to d0."""
    d = drive.d.copy()
    d[0] = d0
    return dataclasses.replace(drive, d=d)


@pytest.fixture(scope="module", params=["test_track", "planted"])
def log(request: pytest.FixtureRequest) -> DriveLog:
    return request.getfixturevalue(request.param)


@pytest.fixture(scope="module", params=["p0", "active"])
def case(request: pytest.FixtureRequest, log: DriveLog) -> tuple[DriveLog, PlannerSettings]:
    if request.param == "p0":
        return log, DEFAULT
    return starting_at(log, ACTIVE_OFFSET), ACTIVE


def test_importing_the_engine_does_not_load_numba() -> None:
    code = "import sys, lattune_core.closed_loop; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_condensed_matrices_scale_with_v_as_claimed() -> None:
    """Γ's rows are v²·, v·, 1·, 1·(Γ at v = 1), so H is a sum of four constant matrices."""
    n = DEFAULT.horizon
    consts = fast.constants(DEFAULT)
    straight = ReferencePath(s=np.array([0.0, 1e3]), theta=np.zeros(2), kappa=np.zeros(2))
    _, gamma1, _ = prediction_matrices(1.0, DEFAULT.ts, n)
    for v in (3.0, 14.0, 27.5):
        _, gamma, _ = prediction_matrices(v, DEFAULT.ts, n)
        scale = np.tile([v * v, v, 1.0, 1.0], n)
        np.testing.assert_allclose(gamma, scale[:, None] * gamma1, rtol=1e-13, atol=0.0)
        weights = np.array([3.0, 0.5, 0.7, 0.04, 2e-6])
        h = condense(np.zeros(4), v, 0.0, straight, weights, DEFAULT).h
        s2 = np.array([v**4, v**2, 1.0, 1.0])
        h_sum = 2 * np.einsum("c,cij->ij", weights[:4] * s2, consts.mats) + 2 * weights[4] * np.eye(
            n
        )
        np.testing.assert_allclose(h_sum, h, rtol=1e-12, atol=1e-12 * np.abs(h).max())


def test_trajectory_and_cost_match_the_reference(case: tuple[DriveLog, PlannerSettings]) -> None:
    drive, settings = case
    ref = closed_loop(drive, settings, P0, backend="casadi")
    run = closed_loop(drive, settings, P0, backend="fast")
    assert ref.ok and run.ok
    assert np.abs(run.states[:, 0] - ref.states[:, 0]).max() <= 1e-6
    assert abs(run.cost - ref.cost) <= 1e-6 * ref.cost
    np.testing.assert_array_equal(run.softened, ref.softened)
    if settings is ACTIVE:
        assert np.isclose(np.abs(run.inputs).max(), ACTIVE.u_max)  # u₀ itself saturates


def test_single_qps_match_the_reference_and_satisfy_kkt(log: DriveLog) -> None:
    """QPs along the active-bounds run where state rows bind: fast vs reference, and KKT."""
    drive, settings = starting_at(log, ACTIVE_OFFSET), ACTIVE
    trace = fast.run(drive, settings, P0)
    planner = reference_planner(settings)
    checked = 0
    for k in range(drive.n_samples - 1):
        x0, v, s, ref = trace.states[k], float(drive.v[k]), float(drive.s[k]), drive.reference_at(k)
        sol = fast.solve_qp(x0, v, s, ref, P0, settings)
        if not any(kind != "u" for kind, _, _ in sol.active):
            continue
        assert any(kind == "u" for kind, _, _ in sol.active)
        qp = condense(x0, v, s, ref, P0, settings)
        plan = planner.solve_qp(qp, P0)
        assert abs(sol.u[0] - plan.u[0]) <= 1e-9
        np.testing.assert_allclose(sol.x, plan.x, rtol=0.0, atol=1e-8)
        # KKT: H U + g = Σ λᵢ cᵢ, λ ≥ 0, feasible, active constraints met with equality
        normals = []
        for kind, n, side in sol.active:
            row = np.eye(len(sol.u))[n] if kind == "u" else qp.gmat[4 * n + kind]
            normals.append(-side * row)
            value = sol.u[n] if kind == "u" else row @ sol.u
            bound = (
                (settings.u_max if side > 0 else settings.u_min)
                if kind == "u"
                else (qp.ub_a if side > 0 else qp.lb_a)[4 * n + kind]
            )
            assert abs(value - bound) <= 1e-12 * (1.0 + abs(bound))
        assert np.all(sol.multipliers >= 0.0)
        stationarity = qp.h @ sol.u + qp.g - np.array(normals).T @ sol.multipliers
        assert np.abs(stationarity).max() <= 1e-9 * np.abs(qp.g).max()
        ax = qp.gmat @ sol.u
        assert np.all(ax >= qp.lb_a - 1e-12) and np.all(ax <= qp.ub_a + 1e-12)
        assert np.all(np.abs(sol.u) <= settings.u_max + 1e-15)
        checked += 1
        if checked == 3:
            break
    assert checked == 3


def test_the_riccati_path_is_the_condensed_solution_on_the_input_bounds(
    test_track: DriveLog,
) -> None:
    """Behind 0.03 s of dead time the paper's weights keep hitting the input bounds: on
    every step the Riccati active-set path solves, U and du₀/d[x₀, p] are the condensed
    dual active-set method's on the same working set, and it solves almost every step."""
    from lattune_core.components.paper_mpc.fast import kernels
    from lattune_core.plants import Plant
    from lattune_core.sim import Simulation

    settings = PlannerSettings()
    sim = Simulation(settings, Plant("delay_lag", 0.03, 0.02))
    states = fast.run(test_track, sim, P0).states
    data, consts = fast.drive_data(test_track, settings), fast.constants(settings)
    ric, dual = kernels.make_work(settings.horizon), kernels.make_work(settings.horizon)
    lanes = kernels.make_lanes(settings.horizon)
    warm, nwarm = np.zeros(settings.horizon, dtype=np.int64), 0
    solved = held = 0
    for k in range(test_track.n_samples - 1):
        x0, args = states[k].copy(), (data.v[k], data.zh[k], data.rh[k], P0, consts)
        ok, nwarm = kernels.riccati(x0, *args, ric, lanes, warm, nwarm)
        if not ok:
            continue
        solved += 1
        held += nwarm > 0
        status, m = kernels.plan(x0, *args, dual, np.zeros(settings.horizon, np.int64), 0)
        assert status == kernels.OPTIMAL
        u_r = kernels.lane_values(lanes, settings.horizon, kernels.LANE_U)
        u_d = dual.fv[kernels.U, : settings.horizon]
        scale = max(1e-3, np.abs(u_d).max())
        assert abs(u_r[0] - u_d[0]) <= 1e-9 * scale  # the input applied
        # the plan's far end moves along directions H hardly sees (cond(H) ≈ 1e12)
        assert np.abs(u_r - u_d).max() <= 1e-7 * scale
        kernels.riccati_derivative(settings.horizon, data.v[k], data.rh[k], consts, ric, lanes, 0)
        kernels.derivative(m, settings.horizon, data.v[k], data.rh[k], P0, consts, dual)
        d_r, d_d = ric.fv[kernels.DERIV, :9], dual.fv[kernels.DERIV, :9]
        assert np.abs(d_r - d_d).max() <= 1e-6 * np.abs(d_d).max() + 1e-300
    assert solved >= 0.95 * (test_track.n_samples - 1)
    assert held >= 50  # the steps with held inputs were checked, not only free ones


def _log_gradient(drive: DriveLog, settings: PlannerSettings, p: np.ndarray) -> np.ndarray:
    """p ⊙ ∇_p J from the forward sensitivities."""
    trace, sens = fast.run_with_sensitivities(drive, settings, p)
    err = (trace.states - drive.measured_states()) * Q_J
    return 2.0 * np.einsum("tc,tcj->j", err, sens) * p


def _central_log_gradient(
    drive: DriveLog, settings: PlannerSettings, p: np.ndarray, h: float
) -> np.ndarray:
    """Central differences of J in log p (step h)."""

    def cost(weights: np.ndarray) -> float:
        return tracking_cost(fast.run(drive, settings, weights).states, drive, CHANNELS)

    return np.array(
        [(cost(p * np.exp(h * e)) - cost(p * np.exp(-h * e))) / (2 * h) for e in np.eye(5)]
    )


def test_exact_gradient_matches_central_differences(log: DriveLog) -> None:
    """Where input and state bounds are active; in log-weights (step 1e−3), the coordinates
    the tanh substitution acts like. J is smooth there down to ~1e−13 (the solver refines
    every QP), so the differences resolve even w_u's slope of ~1e−7."""
    drive = starting_at(log, ACTIVE_OFFSET)
    exact = _log_gradient(drive, ACTIVE, P0)
    central = _central_log_gradient(drive, ACTIVE, P0, 1e-3)
    assert np.all(np.abs(exact - central) <= 1e-4 * np.linalg.norm(exact))
    # the planner ignores a common factor on all weights, so J is flat along log p + c·1
    assert abs(exact.sum()) <= 1e-6 * np.linalg.norm(exact)


@pytest.mark.parametrize("horizon", [1, 2])
def test_short_horizons_match_the_reference(planted: DriveLog, horizon: int) -> None:
    """N = 1 and 2 (the kernel's scratch is sized for its 9 derivative entries too); Ts = 1 s
    keeps such a short-sighted loop stable on the planted log."""
    settings = PlannerSettings(horizon=horizon, ts=1.0)
    ref = closed_loop(planted, settings, P0, backend="casadi")
    run = closed_loop(planted, settings, P0, backend="fast")
    assert ref.ok and run.ok and run.softened.size == 0
    assert np.abs(run.states - ref.states).max() <= 1e-6
    assert abs(run.cost - ref.cost) <= 1e-6 * ref.cost
    exact = _log_gradient(planted, settings, P0)
    # J is steeper here than at N = 20: a smaller step keeps the truncation below 1e-4
    central = _central_log_gradient(planted, settings, P0, 1e-4)
    assert np.all(np.abs(exact - central) <= 1e-4 * np.linalg.norm(exact))


@pytest.mark.slow
def test_short_horizon_kernels_stay_in_bounds_under_numba_boundscheck(
    tmp_path, pytestconfig: pytest.Config
) -> None:
    """The short-horizon tests and the softened start again, compiled with bounds checks.

    In a cache of their own, so the checked code is never reused elsewhere (numba's
    cache index does not record NUMBA_BOUNDSCHECK). That cache lives in pytest's cache
    directory, not the test's tmp_path: compiling every kernel with checks took a
    minute of the suite on each run, and numba recompiles them whenever kernels.py
    (which holds all the compiled code) changes, so reusing them checks the same code.
    """
    cache = getattr(pytestconfig, "cache", None)  # None under -p no:cacheprovider
    numba_cache = cache.mkdir("numba-boundscheck") if cache is not None else tmp_path
    env = {**os.environ, "NUMBA_BOUNDSCHECK": "1", "NUMBA_CACHE_DIR": str(numba_cache)}
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", __file__,
         "-k", "test_short_horizons_match_the_reference or test_an_infeasible_start_is_softened"],
        capture_output=True, text=True, env=env, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "3 passed" in proc.stdout


def test_session_gradient_and_jacobian_are_exact_and_count_one_run(log: DriveLog) -> None:
    problem = TuningProblem(log, backend="fast", held=("w_u",))
    session = TuningSession(problem)
    q = session.q0 + 0.05
    exact = session.gradient(q)
    assert session.nfev == 1 and session.njev == 1
    assert session.best_cost == pytest.approx(
        problem.evaluate(problem.weights_from_free(q))[0].cost
    )
    central = session.gradient(q, method="central", step=1e-3)
    assert exact.shape == (4,)
    np.testing.assert_allclose(exact, central, rtol=0, atol=1e-4 * np.linalg.norm(exact))
    jac = session.residual_jacobian(q)
    r = session.residuals(q)
    np.testing.assert_allclose(2 * jac.T @ r, exact, rtol=1e-12, atol=1e-15)


def test_casadi_sessions_fall_back_to_central_differences(planted: DriveLog) -> None:
    held = ("w_theta", "w_kappa", "w_kappa_dot", "w_u")
    session = TuningSession(TuningProblem(planted, backend="casadi", held=held))
    session.cost(session.q0)
    session.gradient(session.q0, method="exact")
    # the start, then θ ± step along the one free weight: a Jacobian, made numerically
    assert (session.nfev, session.njev, session.njev_numerical) == (1 + 2, 1, 1)
    for method in ("gd", "ml"):
        with pytest.raises(ConfigError, match="gradient must be"):
            tune(session.problem, method, {"gradient": "forward"})


def test_batched_runs_equal_separate_runs(log: DriveLog) -> None:
    drive = starting_at(log, ACTIVE_OFFSET)
    weights = P0 * np.array(
        [[1, 1, 1, 1, 1], [4, 1, 1, 1, 1], [1, 3, 1, 1, 1], [1, 1, 0.2, 5, 1], [1, 1, 1, 1, 8]]
    )
    separate = [fast.run(drive, ACTIVE, w) for w in weights]
    for threads in (1, 2):
        batched = fast.run_many(drive, ACTIVE, weights, threads=threads)
        for one, many in zip(separate, batched, strict=True):
            np.testing.assert_array_equal(one.states, many.states)
            np.testing.assert_array_equal(one.softened, many.softened)
    session = TuningSession(TuningProblem(drive, settings=ACTIVE, backend="fast"))
    qs = [session.problem.free_from_weights(w) for w in weights]
    np.testing.assert_array_equal(session.costs(qs), [session.cost(q) for q in qs])


def test_batched_step_matches_the_reference_step(log: DriveLog) -> None:
    """The UKF's process model: all sigma points of a sample in one call, some infeasible."""
    rng = np.random.default_rng(7)
    k = 40
    x = np.array([log.d[k], log.theta[k], log.kappa[k], 0.0])
    states = x + rng.normal(scale=[0.3, 0.002, 2e-4, 1e-3], size=(11, 4))
    states[0, 0] = INFEASIBLE_OFFSET + 0.5
    weights = P0 * np.exp(rng.normal(scale=0.5, size=(11, 5)))
    for _ in range(2):  # the second call starts warm from the first's working sets
        fast_next, fast_failed = closed_loop_step(log, DEFAULT, k, states, weights, backend="fast")
        ref_next, ref_failed = closed_loop_step(log, DEFAULT, k, states, weights, backend="casadi")
        np.testing.assert_allclose(fast_next, ref_next, rtol=0, atol=1e-8)
        assert not fast_failed.any() and not ref_failed.any()


def test_an_infeasible_start_is_softened_and_reported(planted: DriveLog) -> None:
    drive = starting_at(planted, INFEASIBLE_OFFSET)
    x0 = np.array([drive.d[0], drive.theta[0], drive.kappa[0], 0.0])
    sol = fast.solve_qp(
        x0, float(drive.v[0]), float(drive.s[0]), drive.reference_at(0), P0, DEFAULT
    )
    assert sol.status == "infeasible"
    ref = closed_loop(drive, DEFAULT, P0, backend="casadi")
    run = closed_loop(drive, DEFAULT, P0, backend="fast")
    assert run.ok and run.softened.size > 0
    np.testing.assert_array_equal(run.softened, ref.softened)
    assert any("softened" in note for note in run.notes)
    assert np.abs(run.states[:, 0] - ref.states[:, 0]).max() <= 1e-6
    assert abs(run.cost - ref.cost) <= 1e-6 * ref.cost
    gradient = _log_gradient(drive, DEFAULT, P0)
    assert abs(gradient.sum()) <= 1e-6 * np.linalg.norm(gradient)
    # through the softened steps too; their QPs (quadprog) are solved less finely, so the
    # step is 1e-3 (they agree to ~5e-6 of |∇J| there, and smaller steps resolve only noise)
    central = _central_log_gradient(drive, DEFAULT, P0, 1e-3)
    assert np.all(np.abs(gradient - central) <= 1e-4 * np.linalg.norm(gradient))


def test_only_the_free_tangents_are_carried_and_each_is_the_full_jacobians(
    planted: DriveLog,
) -> None:
    """Want.columns on the paper planner: with some weights held, only the free weights'
    tangents (and the tuned plant's) are carried, each equal to the full Jacobian's column
    to 1e-12, the held ones 0; on scheduled weights, a lagged plant with a tuned dead time,
    and an infeasible start whose softened steps the reference takes (its derivative path)."""
    drive = segment(starting_at(planted, INFEASIBLE_OFFSET), 0, 120, ())
    plant = Plant("delay_lag", delay_s=0.05, tau_s=0.1, tuned=("delay_s",))
    sim = Simulation(DEFAULT, plant=plant, schedule=Schedule((14.0, 20.0)))
    assert fast.BACKEND.sensitivity_columns
    theta = np.concatenate([sim.schedule.expand(P0, 5) * [1, 2, 1, 1, 3, 1, 1, 1, 1, 2], [0.05]])
    names = list(sim.parameter_names)
    [(trace, full)] = fast.BACKEND.sensitivities(drive, sim, theta[None, :], None)
    assert trace.softened.size > 0 and trace.failure is None
    for held in (("w_kappa",), ("w_theta", "w_kappa_dot", "w_u")):
        free = [i for i, n in enumerate(names) if n.split("@")[0] not in held]
        [(same, some)] = fast.BACKEND.sensitivities(drive, sim, theta[None, :], None, columns=free)
        np.testing.assert_array_equal(same.states, trace.states)
        scale = np.abs(full).max()
        np.testing.assert_allclose(some[:, :, free], full[:, :, free], rtol=0, atol=1e-12 * scale)
        out = [i for i in range(len(names)) if i not in free]
        assert np.all(some[:, :, out] == 0.0) and np.any(full[:, :, out] != 0.0)
    ideal = Simulation(DEFAULT)  # nothing asked has a tangent: a plain run, dx/dθ all 0
    [(plain, none)] = fast.BACKEND.sensitivities(drive, ideal, P0[None, :], None, columns=[])
    np.testing.assert_array_equal(plain.states, fast.run(drive, ideal, P0).states)
    assert none.shape == (drive.n_samples, 4, 5) and not none.any()


@pytest.mark.slow
def test_a_population_in_lockstep_is_bit_for_bit_its_lone_runs(test_track: DriveLog) -> None:
    """More weight sets than one lockstep group holds (a full group and a partial one).
    Behind 0.03 s of dead time the held inputs change on about a fifth of the steps, so
    sets continue alone from a copy of their lane; behind 0.1 s and the tight bounds,
    sets need softened QPs at different samples (solved alone, in the compiled loop)
    and diverge at different points. Each set's run, sensitivities and failure are
    those of its lone run."""
    from lattune_core.components.paper_mpc.fast import kernels
    from lattune_core.plants import Plant
    from lattune_core.sim import Simulation

    rng = np.random.default_rng(7)
    cases = [
        (test_track, Simulation(DEFAULT, Plant("delay_lag", 0.03, 0.02)), 0.5),
        (starting_at(test_track, ACTIVE_OFFSET), Simulation(ACTIVE, Plant("delay_lag", 0.1, 0.1)),
         1.5),
    ]  # fmt: skip
    for drive, sim, spread in cases:
        sets = P0 * np.exp(rng.normal(0.0, spread, (kernels.LANES + 2, 5)))
        together = fast.run_many_with_sensitivities(drive, sim, sets)
        if sim.planner == ACTIVE:
            softened = [trace.softened.size for trace, _ in together]
            assert min(softened) > 0 and len(set(softened)) > 1
        for w, (trace, sens) in zip(sets, together, strict=True):
            alone, alone_sens = fast.run_with_sensitivities(drive, sim, w)
            np.testing.assert_array_equal(trace.states, alone.states)
            np.testing.assert_array_equal(sens, alone_sens)
            assert trace.failure == alone.failure

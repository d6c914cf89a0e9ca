"""Drives outside the planner's envelope: said before tuning; a run that leaves the road ends."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lattune_bench.samples import clothoid_road
from lattune_bench.suite import CITY_PLANNER
from lattune_bench.suite import city_drive as bench_city_drive
from lattune_core import TuningProblem, tune
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.checks import corridor
from lattune_core.components.paper_mpc.envelope import envelope, envelope_warnings
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.io import drive_from_arrays, write_drive_log

from cli_process import lattune
from conftest import fastest_backend


@pytest.fixture(scope="module")
def city_drive():
    """90° corners of 7 m radius at 8 m/s (κ = 0.14 1/m, as KITTI 00's corners), recorded
    from a planner with a car's bounds (the bench's drive); the paper's planner bounds κ
    at 0.04 1/m."""
    return dataclasses.replace(bench_city_drive(), source="city.mcap")


def test_the_warning_names_the_time_the_recorded_kappa_and_the_bound(city_drive) -> None:
    found = {e.quantity: e for e in envelope(city_drive, PlannerSettings())}
    kappa = found["kappa"]
    first = float(city_drive.t[np.flatnonzero(np.abs(city_drive.kappa) > 0.04)[0]])
    assert kappa.first_t == first and kappa.bound in (0.04, -0.04)
    assert abs(kappa.worst) == pytest.approx(np.abs(city_drive.kappa).max())
    assert kappa.fit == pytest.approx(1.1 * np.abs(city_drive.kappa).max())
    assert "kappa_r" in found  # the road itself turns tighter than the bound
    sentence = envelope_warnings([city_drive], PlannerSettings())[0]
    assert sentence == (
        f"city.mcap: the recorded κ goes beyond the planner's bound of {kappa.bound:g} 1/m from "
        f"t = {first:.2f} s ({kappa.samples} sample(s)), up to {kappa.worst:.3g} 1/m at "
        f"t = {kappa.worst_t:.2f} s: the planner cannot follow it there; a bound of "
        f"±{kappa.fit:.3g} 1/m would fit ([planner] x_min[2], x_max[2])"
    )
    assert envelope_warnings([city_drive], CITY_PLANNER) == []


def test_with_bounds_that_fit_it_tunes(city_drive) -> None:
    fits: dict[int, float] = {}
    for e in envelope(city_drive, PlannerSettings()):
        fits[e.state] = max(e.fit, fits.get(e.state, 0.0))
    lo, hi = list(CITY_PLANNER.x_min), list(CITY_PLANNER.x_max)
    settings = PlannerSettings(
        x_min=tuple(-fits.get(i, -x) for i, x in enumerate(lo)),  # type: ignore[arg-type]
        x_max=tuple(fits.get(i, x) for i, x in enumerate(hi)),  # type: ignore[arg-type]
        u_min=CITY_PLANNER.u_min,
        u_max=CITY_PLANNER.u_max,
    )
    assert envelope_warnings([city_drive], settings) == []
    result = tune(
        TuningProblem(city_drive, settings=settings, backend=fastest_backend()), "lm", max_iter=5
    )
    assert np.isfinite(result.cost_final) and result.cost_final < result.cost_initial


@pytest.mark.parametrize("backend", ["fast", "casadi"])
def test_a_run_that_leaves_the_corridor_ends_at_once_with_its_cause(backend: str) -> None:
    """6.5 m left of a straight road, heading away from it at 10 m/s: the first step leaves
    the corridor (the bound on d, 2 m, plus 5 m), and the run ends there as diverged."""
    road = clothoid_road([(400.0, 0.0)])
    t = np.arange(0.0, 30.0, 0.1)
    s = 5.0 + 10.0 * t
    d = np.full_like(t, 6.5)
    drive = drive_from_arrays(t, s, np.full_like(t, 10.0), d, np.full_like(t, 0.3), 0 * t, road)
    settings = PlannerSettings()
    assert corridor(settings) == 7.0
    run = closed_loop(drive, settings, P0, backend=backend)
    assert run.cost == float("inf")
    k = int(np.flatnonzero(np.abs(run.states[:, 0]) > 7.0)[0])
    assert run.failure == (
        f"sample {k} (t = {t[k]:.2f} s): diverged: the simulated vehicle is "
        f"{run.states[k, 0]:+.1f} m from the reference, beyond the corridor of ±7 m (the bound "
        "on d plus 5 m)"
    )
    assert k < 5 and np.all(np.isnan(run.states[k + 1 :]))  # nothing run after it


@pytest.mark.slow
def test_batch_warns_and_with_strict_envelope_refuses(city_drive, tmp_path) -> None:
    log = tmp_path / "city.mcap"
    first = slice(0, 120)  # up to the second corner: enough to warn about, quick to tune
    d = city_drive
    corner = drive_from_arrays(
        d.t[first], d.s[first], d.v[first], d.d[first], d.theta[first], d.kappa[first],
        d.references[0],
    )  # fmt: skip
    write_drive_log(log, corner)
    common = ["--tuner", "gd", "--max-iter", "1", "--backend", fastest_backend()]
    warned = lattune("--batch", str(log), "--out", str(tmp_path / "w.json"), *common)
    assert warned.returncode == 0, warned.stderr
    assert f"warning: {log}: the recorded κ goes beyond the planner's bound of" in warned.stderr
    refused = lattune(
        "--batch", str(log), "--out", str(tmp_path / "r.json"), "--strict-envelope", *common
    )
    assert refused.returncode == 2
    assert "(refused: --strict-envelope)" in refused.stderr
    assert not (tmp_path / "r.json").exists()


def test_the_app_says_on_the_drive_summary_where_the_drive_leaves_the_envelope(
    city_drive, tmp_path
) -> None:
    """The same warning as --batch, on the summary the log opens to (a ⚠ note)."""
    import asyncio

    from lattune_tui.screens.drive import DriveScreen

    from pilot_helpers import SIZE, make_app, until

    log = tmp_path / "city.mcap"
    write_drive_log(log, city_drive)

    async def run() -> str:
        app = make_app(tmp_path, log)
        async with app.run_test(size=SIZE) as pilot:
            await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the summary")
            return str(app.screen.query_one("#drive-notes-text").content)

    notes = asyncio.run(run())
    assert "⚠" in notes and "the recorded κ goes beyond the planner's bound of" in notes


# Beyond the envelope on the compiled backend: the paper planner's bounds on the city drive's
# first corners, where 69 of its 70 steps need softened state bounds.
PAPER = PlannerSettings()


@pytest.fixture(scope="module")
def corners(city_drive):
    from lattune_core.repair import segment

    return segment(city_drive, 90, 160, ())


def _soft_objective(qp, u: np.ndarray) -> tuple[float, float]:
    """½UᵀHU + gᵀU + ρ(εᵀε + 1ᵀε) with each ε_c the least slack U needs (ρ as the
    reference's), and the size of its terms (what its rounding is relative to)."""
    ax = qp.gmat @ u
    viol = np.maximum(qp.lb_a - ax, ax - qp.ub_a).reshape(-1, 4).max(axis=0)
    eps = np.maximum(viol, 0.0)
    rho = PAPER.soft_penalty * float(np.max(P0))
    terms = np.array([0.5 * u @ qp.h @ u, qp.g @ u, rho * (eps @ eps + eps.sum())])
    return float(terms.sum()), float(np.abs(terms).sum())


def test_each_softened_qp_is_the_references_and_so_is_its_derivative(corners) -> None:
    """The compiled softened QP against ``Planner.solve_softened`` (quadprog) at every softened
    step: the objective never higher, equal to 1e-9 of its terms' size, and U to 1e-8 of |U|
    (most to 1e-9) except where quadprog stopped short of the optimum (its objective the
    higher): the Hessian's condition number of ~1e12 lets two backward-stable solvers
    differ by up to ~1e-4 of |U| along its weakest directions for an objective change of
    ~1e-12 of its terms. u₀'s derivative against central differences of the compiled
    solve, at every other one."""
    from lattune_core.components.paper_mpc import fast
    from lattune_core.components.paper_mpc.planner import condense, reference_planner

    run = fast.run(corners, PAPER, P0)
    assert run.softened.size >= 60
    planner = reference_planner(PAPER)
    tight, exact, central = 0, [], []
    for i, k in enumerate(run.softened):
        x, ref = run.states[k], corners.reference_at(k)
        v, s = float(corners.v[k]), float(corners.s[k])
        qp = condense(x, v, s, ref, P0, PAPER)
        quadprog = planner.solve_softened(qp, P0, "test").u
        mine = fast.solve_softened_qp(x, v, s, ref, P0, PAPER)
        assert mine.status == "optimal"
        assert np.all((qp.lb <= mine.u) & (mine.u <= qp.ub)) and np.all(mine.eps >= 0.0)
        (f_mine, size), (f_ref, _) = _soft_objective(qp, mine.u), _soft_objective(qp, quadprog)
        assert f_mine <= f_ref + 1e-11 * size and f_ref - f_mine <= 1e-9 * size
        off = np.abs(mine.u - quadprog).max() / np.abs(quadprog).max()
        assert off <= 1e-8 or f_mine < f_ref
        tight += off <= 1e-9
        if i % 2:
            continue  # u₀'s derivative at every other softened step
        hx, hp = 1e-6, 1e-4  # in x₀, and in log p (w_d … w_κ̇)
        du = [
            fast.solve_softened_qp(x + hx * e, v, s, ref, P0, PAPER).u[0]
            - fast.solve_softened_qp(x - hx * e, v, s, ref, P0, PAPER).u[0]
            for e in np.eye(4)
        ]
        du += [
            (hx / hp)
            * (
                fast.solve_softened_qp(x, v, s, ref, P0 * np.exp(hp * e), PAPER).u[0]
                - fast.solve_softened_qp(x, v, s, ref, P0 * np.exp(-hp * e), PAPER).u[0]
            )
            for e in np.eye(5)[:4]
        ]
        central.append(np.array(du) / (2 * hx))
        exact.append(np.concatenate([mine.du_dx0, mine.du_dp[:4] * P0[:4]]))
    assert tight >= 0.9 * run.softened.size
    exact_a, central_a = np.array(exact), np.array(central)
    scale = np.abs(exact_a).max(axis=0)
    # beyond the bounds u₀ hangs on the active rows: its slope in p is ~1e-7 of that in x₀,
    # which differences of U (accurate to ~1e-12 of it) resolve to a few 1e-4; w_u's
    # (~1e-13) they cannot, and J's gradient checks it (the next test)
    assert np.all(np.abs(exact_a[:, :4] - central_a[:, :4]) <= 1e-5 * scale[:4])
    assert np.all(np.abs(exact_a[:, 4:] - central_a[:, 4:]) <= 2e-3 * scale[4:])
    assert np.count_nonzero(exact_a[:, 4:]) > 0


def test_the_softened_multipliers_prove_infeasible_only_what_the_hard_solver_cannot_solve(
    city_drive, corners
) -> None:
    """After a softened step the compiled loop takes the softened QP's multipliers as proof
    that the hard QP is infeasible, in place of the hard solve. Along the corners' run,
    each softened QP warm from the last (as the loop has it), they prove it at every
    softened step that follows a softened one, and the hard dual method finds no optimum
    there either. Where the hard QP is feasible with a state bound active (the city
    drive's steps before its corners and a few after), a softened QP whose slacks cost
    next to nothing (soft_penalty 1e-6) leaves its bounds (ε > 0) and proves nothing."""
    from lattune_core.components.paper_mpc import fast
    from lattune_core.components.paper_mpc.fast import kernels

    n = PAPER.horizon
    w, ws = kernels.make_work(n), kernels.make_work(n + kernels.N_SLACKS)

    def along(drive, run, soft_settings):
        """(k, proved, hard status, the hard QP held a state row, max ε) at each step."""
        data, consts = fast.drive_data(drive, PAPER), fast.constants(PAPER)
        soft_consts = fast.constants(soft_settings)
        warm, nwarm, out = np.zeros(n + kernels.N_SLACKS, dtype=np.int64), 0, []
        for k in range(drive.n_samples - 1):
            qp = (run.states[k], data.v[k], data.zh[k], data.rh[k], P0)
            held = np.zeros(n, dtype=np.int64)
            hard, m = kernels.plan(*qp, consts, w, held, 0)
            status, nwarm = kernels.plan_soft(*qp, soft_consts, ws, warm, nwarm)
            assert status == kernels.OPTIMAL
            eps = ws.fv[kernels.U, n : n + kernels.N_SLACKS].max()
            proved = kernels.proves_infeasible(nwarm, n, ws)
            out.append((k, proved, hard, bool(np.any(held[:m] >= 2 * n)), eps))
        return out

    run = fast.run(corners, PAPER, P0)
    steps = along(corners, run, PAPER)
    softened = set(run.softened.tolist())
    after = [s for s in steps if s[0] in softened and s[0] - 1 in softened]
    assert len(after) >= 60 and all(proved for _, proved, *_ in after)
    assert all(hard != kernels.OPTIMAL for _, proved, hard, *_ in steps if proved)
    cheap = dataclasses.replace(PAPER, soft_penalty=1e-6)
    feasible = [
        s for s in along(city_drive, fast.run(city_drive, PAPER, P0), cheap)
        if s[2] == kernels.OPTIMAL and s[3]
    ]  # fmt: skip
    assert len(feasible) >= 20 and all(eps > 1e-3 for *_, eps in feasible)
    assert not any(proved for _, proved, *_ in feasible)


def test_beyond_the_envelope_the_run_cost_and_gradient_are_the_references(corners) -> None:
    """The compiled loop solves the softened QPs itself: the same softened steps, states and
    J as the CasADi reference, the sensitivities' run bit-for-bit the plain run, and the
    exact gradient equal to central differences (step 1e-3 in log p: the softened QPs are
    not refined, so J is smooth only to ~1e-10 there)."""
    from lattune_core.components.paper_mpc import CHANNELS, Q_J, fast
    from lattune_core.cost import tracking_cost

    ref = closed_loop(corners, PAPER, P0, backend="casadi")
    run = closed_loop(corners, PAPER, P0, backend="fast")
    assert run.ok and run.softened.size >= 60
    np.testing.assert_array_equal(run.softened, ref.softened)
    assert np.abs(run.states - ref.states).max() <= 1e-6
    assert abs(run.cost - ref.cost) <= 1e-6 * ref.cost
    trace, sens = fast.run_with_sensitivities(corners, PAPER, P0)
    np.testing.assert_array_equal(trace.states, run.states)
    err = (trace.states - corners.measured_states()) * Q_J
    exact = 2.0 * np.einsum("tc,tcj->j", err, sens) * P0

    def cost(p: np.ndarray) -> float:
        return tracking_cost(fast.run(corners, PAPER, p).states, corners, CHANNELS)

    h = 1e-3
    central = np.array(
        [(cost(P0 * np.exp(h * e)) - cost(P0 * np.exp(-h * e))) / (2 * h) for e in np.eye(5)]
    )
    assert np.all(np.abs(exact - central) <= 1e-4 * np.linalg.norm(exact))

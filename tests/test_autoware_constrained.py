"""The fast backend's osqp: the steering limit and rate rows solved exactly on the structured QP.

The NumPy reference runs OSQP itself. At Autoware's tolerance (1e-4) OSQP stops near the
optimum, up to a few 1e-3 rad off in u_0 on stiff weights, so the loops are compared with
OSQP run to 1e-7, where its polish lands on the optimum the active-set method finds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_autoware_mpc import PLANT, busy_weights, chicane

from lattune_core.components.autoware_mpc.kernels import (
    gradient,
    held_rows,
    kernel_inputs,
    kernel_loop,
    kernel_run,
    kernel_sensitivities,
    models,
    multipliers,
    solve_constrained,
    solve_on_working_set,
)
from lattune_core.components.autoware_mpc.params import read_params
from lattune_core.components.autoware_mpc.port import (
    DEFAULT_FREE,
    DelayLagPlant,
    MpcSettings,
    generate_mpc_matrix,
    prepare_reference,
    qp_terms,
    reference_loop,
    solve_osqp,
    steer_rate_limits,
    weight_vector,
)
from lattune_core.io import drive_from_arrays
from lattune_core.reference import ReferencePath

# With a 1 m offset the rate rows bind on a quarter of the steps (the unconstrained loop
# then steers at up to 170 °/s, where the file's rows allow 40 to 60).
STIFF = {"lat_error": 100.0, "heading_error": 5.0, "steering_input_squared_vel": 0.05}


@pytest.fixture(scope="module")
def params(shared_data):
    return read_params(shared_data / "autoware" / "lateral_controller_defaults.param.yaml")


def stiff_weights(params) -> dict[str, float]:
    return {**busy_weights(params), **STIFF}


def saturating(params) -> tuple[MpcSettings, DelayLagPlant]:
    """A steering limit of 0.03 rad and 2 °/s: both kinds of row bind, often together."""
    rates = {
        "steer_rate_lim_dps_list_by_velocity": [2.0] * 3,
        "steer_rate_lim_dps_list_by_curvature": [2.0] * 3,
    }
    settings = dataclasses.replace(MpcSettings.from_params(params.replace(rates)), steer_lim=0.03)
    return settings, DelayLagPlant(dead_time=0.25, rate_limit=0.5, max_steer=0.03)


def curvature_step(seconds: float, offset: float, speed: float = 8.0):
    """A straight, then a 20 m circle (κ 0.05 1/m) from s = 30 m, at ``speed``, ``offset``
    m left of it: the steering must move 0.14 rad at once, and the rate rows hold it."""
    grid = np.arange(0.0, 30.0 + speed * seconds + 60.0, 0.5)
    kappa = np.where(grid < 30.0, 0.0, 0.05)
    theta = np.concatenate([[0.0], np.cumsum(0.25 * (kappa[1:] + kappa[:-1]))])
    road = ReferencePath(s=grid, theta=theta, kappa=kappa)
    t = 0.1 * np.arange(round(seconds / 0.1) + 1)
    s = 10.0 + speed * t
    theta_r, kappa_r, _ = road.sample(s)
    d = np.zeros_like(t)
    d[0] = offset
    return drive_from_arrays(
        t, s=s, v=np.full_like(t, speed), d=d, theta=theta_r, kappa=kappa_r, reference=road
    )


def cases(params) -> dict[str, tuple[MpcSettings, DelayLagPlant, float]]:
    """(settings, plant, start offset) of the drives below; settings from the file: osqp."""
    return {
        "rate rows": (MpcSettings.from_params(params), PLANT, 1.0),
        "limit and rate rows": (*saturating(params), 0.5),
    }


@pytest.mark.parametrize("case", ["rate rows", "limit and rate rows"])
def test_the_kernel_runs_osqps_loop_where_the_rows_bind(params, case) -> None:
    settings, plant, offset = cases(params)[case]
    assert settings.qp_solver_type == "osqp"
    drive = chicane(seconds=4.0, offset=offset)
    weights = stiff_weights(params)
    osqp = reference_loop(drive, dataclasses.replace(settings, osqp_eps=1e-7), weights, plant)
    fast = kernel_loop(kernel_inputs(drive, settings, plant), weights)
    free_settings = dataclasses.replace(settings, qp_solver_type="unconstraint_fast")
    free = kernel_loop(kernel_inputs(drive, free_settings, plant), weights)
    assert not osqp.failures and not fast.failures
    rows = held_rows(kernel_inputs(drive, settings, plant), weights)
    assert (rows > 0).mean() > 0.2, rows  # steps whose optimum holds a row at its bound
    # to a tenth of the 1e-4 rad asked for (OSQP's polish does not always land at 1e-7)
    np.testing.assert_allclose(fast.commands, osqp.commands, rtol=0, atol=1e-5)
    np.testing.assert_allclose(fast.grid, osqp.grid, rtol=0, atol=1e-5)
    assert np.abs(free.commands - osqp.commands).max() > 0.01  # the rows changed the run


def steps(drive, settings, weights, plant):
    """Every step of the reference's loop as the QP it solved: (j, z0, H, f, rates, OSQP's U)."""
    from lattune_core.components.autoware_mpc import port

    seen: list[tuple] = []
    terms, solve = port.qp_terms, port.solve_osqp

    def spy_terms(m, x0, dt, s, w, prev, pprev):
        h, f = terms(m, x0, dt, s, w, prev, pprev)
        seen.append((np.r_[x0, prev, pprev], h, f))
        return h, f

    def spy_solve(h, f, s, rates, dt, prev):
        u = solve(h, f, s, rates, dt, prev)
        seen[-1] = (*seen[-1], rates, u)
        return u

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(port, "qp_terms", spy_terms)
        patch.setattr(port, "solve_osqp", spy_solve)
        reference_loop(drive, settings, weights, plant)
    return [(j, *step) for j, step in enumerate(seen)]


class Step:
    """One control step's kernel arrays, for calling the compiled solves directly."""

    def __init__(self, inputs, weights, j: int, z0: np.ndarray) -> None:
        ref, n = inputs.ref, inputs.ref.vx.shape[1]
        self.n = n
        self.args = (z0, ref.dt[j], ref.vx[j], ref.k[j], weight_vector(weights), inputs.cfg)
        self.ur, self.ad = np.empty(n), np.empty((n, 3, 3))
        self.bd, self.wd = np.empty((n, 3)), np.empty((n, 3))
        assert models(
            *self.args[1:4], ref.smooth_k[j], *self.args[4:], self.ur, self.ad, self.bd, self.wd
        )
        cp = inputs.cfg[5]
        self.width = inputs.ref.rate_limits[j] * np.r_[cp, np.full(n - 1, ref.dt[j])]
        self.box, self.rate = np.zeros(n, np.int8), np.zeros(n, np.int8)
        self.gains, self.quz = np.empty((n, 6)), np.empty((n, 5))
        self.quu, self.held, self.uu = np.empty(n), np.zeros(n, np.int8), np.empty(n)
        self.work = np.empty(10 * n + 140)

    @property
    def model(self):
        return (*self.args, self.ur, self.ad, self.bd, self.wd)

    def on_working_set(self) -> float:
        return solve_on_working_set(
            *self.model,
            self.box,
            self.rate,
            self.width,
            self.gains,
            self.quz,
            self.quu,
            self.held,
            self.uu,
            self.work,
        )

    def constrained(self) -> bool:
        return solve_constrained(
            *self.model,
            self.width,
            self.box,
            self.rate,
            self.gains,
            self.quz,
            self.quu,
            self.held,
            self.uu,
            self.work,
        )

    def gradient(self) -> np.ndarray:
        g = np.empty(self.n)
        gradient(*self.model, self.uu, g, np.empty(10 * self.n + 140))
        return g


@pytest.mark.slow
def test_every_step_is_osqps_optimum_and_its_gradient_is_h_u_plus_f(params) -> None:
    settings, plant = saturating(params)
    settings = dataclasses.replace(settings, osqp_eps=1e-7)
    drive = chicane(seconds=3.0, offset=0.5)
    weights = stiff_weights(params)
    inputs = kernel_inputs(drive, settings, plant)
    held_rows = 0
    for j, z0, h, f, rates, u in steps(drive, settings, weights, plant):
        step = Step(inputs, weights, j, z0)
        np.testing.assert_array_equal(step.width[1:], rates[1:] * inputs.ref.dt[j])
        assert step.constrained()
        scale = np.abs(u).max()
        np.testing.assert_allclose(step.uu, u, rtol=0, atol=1e-7 * max(scale, 1.0))
        g = h @ step.uu + f
        np.testing.assert_allclose(step.gradient(), g, rtol=0, atol=1e-9 * np.abs(g).max())
        held_rows += np.count_nonzero(step.box) + np.count_nonzero(step.rate)
    assert held_rows > 100  # the working sets were far from empty


@pytest.mark.slow
def test_a_working_set_is_the_dense_equality_qp_with_its_multipliers(params) -> None:
    """A set with a stage holding both rows (its pin reaching down a chain of rate rows to
    a free stage), solved against H, f of mpc.cpp and the KKT system written out densely."""
    settings = MpcSettings.from_params(params)
    drive = chicane(seconds=2.0, offset=0.5)
    weights = stiff_weights(params)
    inputs = kernel_inputs(drive, settings, PLANT)
    j, z0 = 4, np.array([0.4, -0.02, 0.01, 0.012, 0.011])
    step = Step(inputs, weights, j, z0)
    step.box[[12, 30]] = [1, -1]
    step.rate[[0, 9, 10, 11, 12, 40]] = [1, 1, -1, 1, 1, -1]
    assert step.on_working_set() > -np.inf
    ref = prepare_reference(drive, settings)
    m = generate_mpc_matrix(ref.step(j), settings, weights)
    h, f = qp_terms(m, z0[:3], float(ref.dt[j]), settings, weights, z0[3], z0[4])
    rows, bounds = [], []
    for i in np.flatnonzero(step.box):
        rows.append(np.eye(step.n)[i])
        bounds.append(step.box[i] * settings.steer_lim)
    for i in np.flatnonzero(step.rate):
        row = np.eye(step.n)[i] - (np.eye(step.n)[i - 1] if i else 0.0)
        rows.append(row)
        bounds.append(step.rate[i] * step.width[i] + (z0[3] if i == 0 else 0.0))
    a = np.array(rows)
    kkt = np.block([[h, a.T], [a, np.zeros((len(rows), len(rows)))]])
    solution = np.linalg.solve(kkt, np.r_[-f, bounds])
    np.testing.assert_allclose(step.uu, solution[: step.n], rtol=0, atol=1e-9)
    lam_box, lam_rate = np.empty(step.n), np.empty(step.n)
    multipliers(step.box, step.rate, step.gradient(), lam_box, lam_rate)
    nu = -solution[step.n :]  # H U + f = Σ λ n, with the KKT system's −ν
    expected = np.r_[lam_box[step.box != 0], lam_rate[step.rate != 0]]
    np.testing.assert_allclose(expected, nu, rtol=0, atol=1e-7 * np.abs(nu).max())


@pytest.mark.slow
def test_a_dependent_working_set_is_refused(params) -> None:
    settings = MpcSettings.from_params(params)
    drive = chicane(seconds=2.0, offset=0.5)
    step = Step(kernel_inputs(drive, settings, PLANT), busy_weights(params), 0, np.zeros(5))
    step.box[[5, 8]] = 1
    step.rate[[6, 7, 8]] = 1  # u_8 = u_5 + three rate widths, and both fixed
    assert step.on_working_set() == -np.inf


def test_the_rows_widths_are_calcsteerratelimitontrajectorys(params) -> None:
    drive = chicane(seconds=3.0, offset=0.5)
    settings = MpcSettings.from_params(params)
    inputs = kernel_inputs(drive, settings, PLANT)
    for j in range(inputs.ref.rate_limits.shape[0]):
        expected = steer_rate_limits(inputs.ref.step(j), settings, float(inputs.ref.v_now[j]))
        np.testing.assert_array_equal(inputs.ref.rate_limits[j], expected)
    assert np.ptp(inputs.ref.rate_limits) > 0  # the table's speeds and curvatures were crossed


@pytest.mark.slow
def test_osqp_at_autowares_tolerance_stops_near_the_optimum(params) -> None:
    """Why the loops above run OSQP to 1e-7: at 1e-4 its first input is off by more than
    the 1e-4 rad the two solvers' commands are held to, on steps with no row active."""
    settings = MpcSettings.from_params(params)
    drive = chicane(seconds=2.0, offset=1.0)
    weights = stiff_weights(params)
    inputs = kernel_inputs(drive, settings, PLANT)
    worst = 0.0
    for j, z0, h, f, rates, u in steps(drive, settings, weights, PLANT):
        step = Step(inputs, weights, j, z0)
        assert step.constrained()
        tight = solve_osqp(
            h,
            f,
            dataclasses.replace(settings, osqp_eps=1e-7),
            rates,
            float(inputs.ref.dt[j]),
            z0[3],
        )
        np.testing.assert_allclose(step.uu, tight, rtol=0, atol=1e-7)
        worst = max(worst, abs(u[0] - step.uu[0]))
    assert worst > 1e-4


def test_the_constrained_sensitivities_are_the_central_differences(params) -> None:
    """With the working sets of the run fixed (no step changes its set within ±h here);
    where one does, the run has a kink and the derivative is that of the set in use at p."""
    settings = dataclasses.replace(MpcSettings.from_params(params), float32_command=False)
    drive = chicane(seconds=4.0, offset=1.0)
    weights = stiff_weights(params)
    inputs = kernel_inputs(drive, settings, PLANT)
    names = [*DEFAULT_FREE, "steer_rate", "steer_acc"]
    _, _, sens, failure = kernel_sensitivities(drive, inputs, weights, names)
    assert failure is None
    for j, name in enumerate(names):
        h = 1e-5 * weights[name]
        runs = []
        for sign in (1.0, -1.0):
            shifted = {**weights, name: weights[name] + sign * h}
            run_states, run_steer, _ = kernel_run(drive, inputs, shifted)
            runs.append(np.column_stack([run_states, run_steer]))
        central = (runs[0] - runs[1]) / (2 * h)
        scale = np.abs(central).max()
        assert scale > 0
        assert np.abs(sens[:, :, j] - central).max() <= 1e-5 * scale, name

"""Plants and parameterisations: the delay_lag plant's exact maps, speed schedules, both
backends agreeing, exact sensitivities through both, and their config's bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc import CHANNELS, Q_J, fast
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings, weight_bounds
from lattune_core.config import config_from_dict
from lattune_core.cost import tracking_cost
from lattune_core.drive import DriveLog
from lattune_core.errors import ConfigError
from lattune_core.parameters import Schedule
from lattune_core.plants import Plant
from lattune_core.sim import Simulation

from cli_process import lattune

SETTINGS = PlannerSettings()
# small enough for the paper planner's default weights to stay stable on the samples: it
# has no dead-time compensation, and on test_track its default weights oscillate (±0.3 m)
# behind a 0.1 s dead time and diverge behind 0.3 s
GENTLE = Plant("delay_lag", delay_s=0.03, tau_s=0.02)


# The zero plant's maps equal the ideal ones to a few ulps (the fast loop's states agree to
# 8e-15). qpOASES's active-set solves repeat a QP to about its termination tolerance, not
# to the ulp: on an AMD EPYC with AVX-512 those ulps moved d by 1.3e-9 m at step 51 of the
# CasADi loop (cost 2.5e-10 relative), where another machine had kept under 1e-9.
STATE_TOLERANCE = {"fast": 1e-12, "casadi": 1e-8}


def test_zero_delay_and_lag_is_the_ideal_plant(test_track: DriveLog) -> None:
    ideal = closed_loop(test_track, SETTINGS, P0)
    for backend in ("fast", "casadi"):
        run = closed_loop(test_track, Simulation(SETTINGS, Plant("delay_lag")), P0, backend=backend)
        reference = (
            ideal if backend == "fast" else closed_loop(test_track, SETTINGS, P0, backend="casadi")
        )
        assert np.abs(run.states - reference.states).max() <= STATE_TOLERANCE[backend]
        assert abs(run.cost - reference.cost) <= 1e-9 * reference.cost


def test_delay_lag_maps_match_an_ode_of_the_delayed_lagged_command() -> None:
    """Random quadratic commands through the per-step maps against scipy's integration of
    τ κ̇_a + κ_a = κ_c(t − T_d), θ̇ = v κ_a, ḋ = v (θ − z); the rate row against κ̇_a."""
    rng = np.random.default_rng(4)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.05, 0.12, 30)])
    v, z, delay, tau = 12.0, 0.03, 0.17, 0.21
    commands = rng.normal(0.0, 0.01, (len(t), 3))
    kappa0 = 0.004
    drive = DriveLog(
        t=t, s=v * t, v=np.full(len(t), v), d=np.zeros(len(t)), theta=np.zeros(len(t)),
        kappa=np.full(len(t), kappa0), references=(), reference_index=np.zeros(len(t), int),
    )  # fmt: skip
    data = Plant("delay_lag", delay, tau).prepare(drive, np.full(len(t) - 1, z))

    def command(time: float) -> float:
        if time < 0:
            return kappa0
        j = min(int(np.searchsorted(t, time, side="right")) - 1, len(t) - 1)
        c, s = commands[j], time - t[j]
        return c[0] + c[1] * s + c[2] * s * s / 2

    def rhs(time: float, y: np.ndarray) -> list[float]:
        return [v * (y[1] - z), v * y[2], (command(time - delay) - y[2]) / tau]

    x = np.array([0.1, 0.01, kappa0, 0.0])
    for k in range(len(t) - 1):
        nxt = data.f[k] @ x + data.const[k]
        for lidx, j in enumerate(data.src[k]):
            if j >= 0:
                nxt += data.g[k, lidx] @ commands[j]
        x = nxt
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.1, 0.01, kappa0], rtol=1e-11, atol=1e-13,
                    max_step=0.002)  # fmt: skip
    assert np.abs(x[:3] - sol.y[:, -1]).max() <= 1e-8
    assert abs(x[3] - (command(t[-1] - delay) - x[2]) / tau) <= 1e-9


@pytest.mark.parametrize(
    "sim",
    [
        Simulation(SETTINGS, GENTLE),
        Simulation(SETTINGS, schedule=Schedule((18.0, 21.0, 24.0))),
        Simulation(SETTINGS, GENTLE, Schedule((18.0, 24.0))),
    ],
    ids=["delay_lag", "schedule", "both"],
)
def test_compiled_and_reference_backends_agree(test_track: DriveLog, sim: Simulation) -> None:
    theta = sim.schedule.expand(P0, 5)
    theta = theta * np.exp(np.random.default_rng(2).normal(0.0, 0.3, len(theta)))
    run = closed_loop(test_track, sim, theta, backend="fast")
    ref = closed_loop(test_track, sim, theta, backend="casadi")
    assert run.ok and ref.ok
    # as close as the two backends' QP solutions allow on the ideal plant (~1e-9)
    assert abs(run.cost - ref.cost) <= 1e-8 * ref.cost
    assert np.abs(run.states - ref.states).max() <= 1e-6


def _log_gradient(drive: DriveLog, sim: Simulation, theta: np.ndarray) -> np.ndarray:
    trace, sens = fast.run_with_sensitivities(drive, sim, theta)
    err = (trace.states - drive.measured_states()) * Q_J
    return 2.0 * np.einsum("tc,tcj->j", err, sens) * theta


def _central_log_gradient(
    drive: DriveLog, sim: Simulation, theta: np.ndarray, h: float
) -> np.ndarray:
    def cost(values: np.ndarray) -> float:
        return tracking_cost(fast.run(drive, sim, values).states, drive, CHANNELS)

    return np.array(
        [
            (cost(theta * np.exp(h * e)) - cost(theta * np.exp(-h * e))) / (2 * h)
            for e in np.eye(len(theta))
        ]
    )


@pytest.mark.parametrize(
    "sim",
    [
        Simulation(SETTINGS, GENTLE),
        Simulation(SETTINGS, schedule=Schedule((5.0, 10.0, 15.0))),
    ],
    ids=["delay_lag", "schedule"],
)
def test_exact_sensitivities_match_central_differences(planted: DriveLog, sim: Simulation) -> None:
    """Through the plant's maps and the schedule's log-linear interpolation, as the
    paper planner's own test does (log-θ, step 1e−4, relative to the gradient's norm)."""
    theta = sim.schedule.expand(P0, 5)
    exact = _log_gradient(planted, sim, theta)
    central = _central_log_gradient(planted, sim, theta, 1e-4)
    assert np.all(np.abs(exact - central) <= 1e-4 * np.linalg.norm(exact))


def test_tuned_plant_parameters_get_exact_derivatives(planted: DriveLog) -> None:
    """dx/dT_d and dx/dτ from the plant maps' own derivatives, propagated in the same pass
    as the weights': equal to central differences of whole runs to 1e−5 relative."""
    sim = Simulation(SETTINGS, Plant("delay_lag", 0.03, 0.02, tuned=("delay_s", "tau_s")))
    theta = np.r_[P0, 0.03, 0.02]
    trace, sens = fast.run_with_sensitivities(planted, sim, theta)
    assert sens.shape == (planted.n_samples, 4, 7)
    assert np.array_equal(trace.states, fast.run(planted, sim, theta).states)
    h = 1e-6
    for col in (5, 6):
        step = h * np.eye(7)[col]
        up = fast.run(planted, sim, theta + step).states
        down = fast.run(planted, sim, theta - step).states
        central = (up - down) / (2 * h)
        assert np.abs(sens[..., col] - central).max() <= 1e-5 * np.abs(central).max()


def test_schedule_interpolates_log_linearly_and_holds_outside() -> None:
    schedule = Schedule((5.0, 15.0))
    theta = np.r_[np.repeat(P0[:4], 2), 1e-4, 1e-6]
    theta[0], theta[1] = 1.0, 100.0  # w_d: 1 at 5 m/s, 100 at 15 m/s
    v = np.array([0.0, 5.0, 10.0, 15.0, 40.0])
    w = schedule.per_sample(theta, schedule.hats(v), 5)[0]
    assert np.allclose(w[:, 0], [1.0, 1.0, 10.0, 100.0, 100.0])
    assert np.allclose(w[:, 4], [1e-4, 1e-4, 1e-5, 1e-6, 1e-6])
    assert schedule.names(("w_d",)) == ("w_d@5", "w_d@15")


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"schedule": {"speeds": [15.0, 5.0]}}, "strictly increasing"),
        ({"schedule": {"speeds": [5.0, 15.0], "start": {"w_d": [1.0]}}}, "1 values for 2 knots"),
        ({"schedule": {"start": {"w_d": 1.0}}}, "needs schedule.speeds"),
        ({"plant": {"model": "delay_lag", "delay_s": -0.1}}, "delay_s must be a number ≥ 0"),
        ({"plant": {"model": "delay_lag", "tau_s": -1.0}}, "tau_s must be a number ≥ 0"),
        ({"plant": {"model": "ackermann"}}, "unknown plant 'ackermann'"),
        ({"component": "pure_pursuit"}, "unknown component 'pure_pursuit'"),
        ({"weights": {"start": {"weight_lat_error": 0.1}}}, "unknown weight(s) weight_lat_error"),
        (
            {"schedule": {"speeds": [5.0, 9.0], "start": {"weight_lat_error": 1.0}}},
            "of component paper_mpc",
        ),
    ],
)
def test_bad_component_plant_and_schedule_settings_say_what_is_wrong(
    table: dict, message: str
) -> None:
    with pytest.raises(ConfigError, match=None) as caught:
        config_from_dict(table)
    assert message in str(caught.value)


def test_batch_refuses_a_bad_schedule_with_exit_2_and_writes_nothing(
    tmp_path: Path, test_track_path: Path
) -> None:
    config = tmp_path / "bad.toml"
    config.write_text("[schedule]\nspeeds = [20.0, 10.0]\n")
    out = tmp_path / "out.json"
    proc = lattune("--batch", test_track_path, "--config", config, "--out", out)
    assert proc.returncode == 2
    assert "strictly increasing" in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


def test_a_scheduled_config_round_trips_and_builds_its_problem(test_track: DriveLog) -> None:
    config = config_from_dict(
        {
            "plant": {"model": "delay_lag", "delay_s": 0.01, "tau_s": 0.005},
            "schedule": {"speeds": [18.0, 24.0], "start": {"w_d": [5.0, 0.5]}},
        }
    )
    again = config_from_dict(config.to_dict())
    assert again.plant == config.plant and again.schedule == config.schedule
    problem = again.problem((test_track,))
    assert problem.names[:2] == ("w_d@18", "w_d@24")
    assert problem.bounds.p0[:2].tolist() == [5.0, 0.5]
    # w_u is held at both knots by default: one weight per knot fixes that knot's scale
    assert problem.free_mask.tolist() == [True] * 8 + [False, False]


def test_the_plant_samples_are_told_apart_by_the_right_model(tmp_path: Path) -> None:
    """The sample generators' drives (README's examples): the planted parameters with the
    right model explain each drive far better than with the constant, ideal model."""
    from lattune_bench import samples_plants as sp
    from lattune_core.io import load_drive_log
    from lattune_core.problem import TuningProblem

    paths = sp.write_plant_samples(tmp_path)
    assert [p.name for p in paths] == [
        "speed1.mcap", "speed2.mcap", "speed3.mcap", "manifest.toml", "delay_drive.mcap",
    ]  # fmt: skip
    campaign = tuple(load_drive_log(p) for p in paths[:3])
    scheduled = TuningProblem(campaign, schedule=Schedule(sp.SCHEDULE_SPEEDS))
    j_planted = sum(r.cost for r in scheduled.evaluate(sp.SCHEDULED_THETA))
    # the recorded noise alone: 601 samples × 3 drives × (σ_d² + σ_θ² + σ_κ²)
    floor = 3 * 601 * (0.01**2 + 0.001**2 + 1e-5**2)
    assert 0.9 * floor < j_planted < 1.1 * floor
    at_knot = {n: float(v) for n, v in zip(scheduled.names, sp.SCHEDULED_THETA, strict=True)}
    middle = np.array([at_knot[f"{w}@15"] for w in ("w_d", "w_theta", "w_kappa", "w_kappa_dot",
                                                     "w_u")])  # fmt: skip
    j_constant = sum(r.cost for r in TuningProblem(campaign).evaluate(middle))
    assert j_constant > 1.3 * j_planted
    delay = load_drive_log(paths[-1])
    right = TuningProblem((delay,), plant=sp.DELAY_PLANT).evaluate(sp.DELAY_WEIGHTS)[0].cost
    ideal = TuningProblem((delay,)).evaluate(sp.DELAY_WEIGHTS)[0].cost
    assert ideal > 10 * right


def test_a_knot_without_samples_near_it_is_reported(test_track: DriveLog) -> None:
    from lattune_core.explain.diagnosis import knot_warnings
    from lattune_core.problem import TuningProblem

    near = TuningProblem((test_track,), schedule=Schedule((18.0, 24.0)))
    assert knot_warnings(near) == []
    far = TuningProblem((test_track,), schedule=Schedule((18.0, 24.0, 40.0)))
    (warning,) = knot_warnings(far)
    assert "40 m/s has almost no samples" in warning and "16.7 to 25 m/s" in warning


def test_a_tuned_plant_parameter_is_near_a_bound_only_linearly(planted: DriveLog) -> None:
    """A dead time of 0.06 s in (0, 1) s is in the middle, not near both ends (its lower
    bound of 0 has no logarithm); 0.999 s is near the upper one."""
    from lattune_core.explain.diagnosis import diagnose
    from lattune_core.problem import TuningProblem

    problem = TuningProblem((planted,), plant=Plant("delay_lag", 0.03, 0.02, tuned=("delay_s",)))
    middle = diagnose(problem, np.r_[P0, 0.06], 1.0, 0.5, {}, None)
    assert not [w for w in middle.warnings if "delay_s" in w]
    edge = diagnose(problem, np.r_[P0, 0.999], 1.0, 0.5, {}, None)
    (warning,) = [w for w in edge.warnings if "delay_s" in w]
    assert "upper bound (1)" in warning


@pytest.mark.slow
def test_a_scheduled_result_and_its_config_score_again_with_evaluate(
    tmp_path: Path, planted_path: Path
) -> None:
    """The YAML (arrays over schedule_speeds), the JSON and the config TOML of a scheduled
    run all give --evaluate the same parameters, so the same cost as the run's."""
    import json

    config = tmp_path / "scheduled.toml"
    config.write_text(
        "[schedule]\nspeeds = [14.0, 20.0]\n[schedule.start]\nw_d = [5.0, 1.0]\n"
        '[plant]\nmodel = "delay_lag"\ndelay_s = 0.03\ntau_s = 0.02\n'
    )
    yaml_out, json_out = tmp_path / "tuned.yaml", tmp_path / "tuned.json"
    for out in (yaml_out, json_out):
        proc = lattune("--batch", planted_path, "--config", config, "--tuner", "lm",
                        "--max-iter", "3", "--out", out)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
    assert "# re-simulated behind a delay_lag plant: dead time 0.03 s, lag 0.02 s" in (
        yaml_out.read_text()
    )
    tuned = json.loads(json_out.read_text())
    assert tuned["parameters"]["speeds"] == [14.0, 20.0]
    assert tuned["plant"]["model"] == "delay_lag"
    assert len(tuned["parameters"]["weights"]["w_d"]) == 2
    costs = []
    for source in (yaml_out, json_out, config):
        report = tmp_path / f"eval-{source.suffix[1:]}.json"
        proc = lattune("--batch", planted_path, "--config", config, "--evaluate", source,
                        "--out", report)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        costs.append(json.loads(report.read_text())["evaluate"]["cost"])
    assert costs[0] == pytest.approx(tuned["cost_final"], rel=1e-9)
    assert costs[1] == pytest.approx(tuned["cost_final"], rel=1e-9)
    assert costs[2] == pytest.approx(tuned["cost_initial"], rel=1e-9)


def test_folds_and_validation_keep_the_schedule_and_the_plant(
    tmp_path: Path, planted_path: Path, test_track_path: Path
) -> None:
    import json

    config = tmp_path / "model.toml"
    config.write_text(
        '[schedule]\nspeeds = [15.0, 20.0]\n[plant]\nmodel = "delay_lag"\ndelay_s = 0.03\n'
    )
    out = tmp_path / "campaign.json"
    held_out = tmp_path / "held_out.mcap"
    held_out.write_bytes(planted_path.read_bytes())
    proc = lattune("--batch", planted_path, "--batch", test_track_path, "--validate",
                    held_out, "--folds", "2", "--config", config, "--tuner", "lm",
                    "--max-iter", "2", "--out", out)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert set(doc["folds"]["folds"][0]["weights"]) >= {"w_d@15", "w_d@20"}
    assert "w_kappa@20" in doc["folds"]["spread"]["std_log10"]
    # the validation drive is scored on the same model: at the start weights its J is
    # the planted drive's J at the start on the delay_lag plant with the schedule
    problem = config_from_dict(
        {"schedule": {"speeds": [15.0, 20.0]}, "plant": {"model": "delay_lag", "delay_s": 0.03}}
    )
    from lattune_core.io import load_drive_log

    start = problem.problem((load_drive_log(held_out),))
    expected = start.evaluate(start.bounds.p0)[0].cost
    assert doc["validation"]["cost_initial"] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize(
    ("method", "options"),
    [
        ("gd", {"max_iter": 2}),
        ("lm", {"max_nfev": 4}),
        ("ml", {"max_iter": 2}),
        ("ukf", {"passes": 1, "checkpoints": 1}),
        ("de", {"max_evaluations": 24, "popsize": 4, "polish": False}),
        ("cmaes", {"max_evaluations": 24, "popsize": 4, "polish": False}),
    ],
)
def test_every_tuner_takes_a_schedule_and_a_delay_plant(
    planted: DriveLog, method: str, options: dict
) -> None:
    from lattune_core.problem import TuningProblem
    from lattune_core.tuning import tune

    short = _first(planted, 120)
    scheduled = TuningProblem((short,), schedule=Schedule((15.0, 18.0)))
    result = tune(scheduled, method, options, explain=False)
    assert result.names[:2] == ("w_d@15", "w_d@18") and result.weights.shape == (10,)
    assert result.cost_final <= result.cost_initial
    delayed = TuningProblem((short,), plant=GENTLE)
    result = tune(delayed, method, options, explain=False)
    assert result.simulation["plant"]["model"] == "delay_lag"
    assert result.cost_final <= result.cost_initial


def test_the_ukf_process_model_behind_a_delay_plant_is_the_closed_loop(planted: DriveLog) -> None:
    """One sigma point stepped sample by sample (its own commands as the delayed ones)
    retraces the compiled closed loop's vehicle behind the plant; a tuned actuator is
    refused with the tuners that can tune it."""
    from lattune_core.components.paper_mpc.filter import delayed_step
    from lattune_core.problem import TuningProblem
    from lattune_core.tuning import tune

    short = _first(planted, 150)
    sim = Simulation(SETTINGS, Plant("delay_lag", 0.12, 0.08))
    trace = fast.run(short, sim, P0)
    assert trace.failure is None
    x = np.r_[short.d[0], short.theta[0], short.kappa[0], 0.0, short.kappa[0], 0.0][None, :]
    commands = np.full((short.n_samples - 1, 3), np.nan)
    for k in range(short.n_samples - 1):
        x, failed = delayed_step(fast.BACKEND, short, sim, k, x, P0[None, :], commands, np.ones(1))
        assert not failed.any()
        vehicle = trace.states[k + 1]
        assert np.allclose(x[0, [0, 1, 4, 5]], vehicle, rtol=0, atol=1e-9 * (1 + np.abs(vehicle)))
    tuned = TuningProblem((short,), plant=Plant("delay_lag", 0.12, 0.08, tuned=("tau_s",)))
    with pytest.raises(ConfigError, match="tune tau_s with gd, lm, ml, de or cmaes"):
        tune(tuned, "ukf", {"checkpoints": 1}, explain=False)


def _first(drive: DriveLog, n: int) -> DriveLog:
    import dataclasses

    arrays = {k: getattr(drive, k)[:n] for k in ("t", "s", "v", "d", "theta", "kappa")}
    return dataclasses.replace(drive, **arrays, reference_index=drive.reference_index[:n])


def test_a_loop_that_diverges_behind_a_slow_actuator_ends_there_with_its_cause(
    test_track: DriveLog,
) -> None:
    """The paper planner's default weights behind 0.3 s of dead time leave the road on the
    test track (a real divergence, not a planted start off the road): the run ends at the
    first sample beyond the corridor, with the time and the cause, on both backends."""
    from lattune_core.components.paper_mpc.checks import corridor

    sim = Simulation(SETTINGS, Plant("delay_lag", delay_s=0.3))
    runs = {b: closed_loop(test_track, sim, P0, backend=b) for b in ("fast", "casadi")}
    for backend, run in runs.items():
        assert run.failure is not None and "diverged" in run.failure, backend
        k = int(run.failure.split()[1])
        assert abs(run.states[k, 0]) > corridor(SETTINGS) >= np.abs(run.states[:k, 0]).max()
        assert k < test_track.n_samples - 1 and np.isnan(run.states[k + 1 :]).all()
    assert runs["fast"].failure == runs["casadi"].failure


@pytest.mark.slow
def test_tuning_the_actuator_recovers_the_planted_dead_time_and_lag() -> None:
    """The delay sample drive, from its weights and an actuator guessed at half the
    planted one: lm with the exact plant derivatives finds T_d and τ within 10 % each
    (README: 0.05 % and 0.5 %), at a cost no higher than the planted parameters'."""
    from lattune_bench import samples_plants as sp
    from lattune_core.problem import TuningProblem
    from lattune_core.tuning import tune

    drive = sp.build_delay_drive()
    guess = Plant("delay_lag", 0.04, 0.05, tuned=("delay_s", "tau_s"))
    problem = TuningProblem((drive,), plant=guess, bounds=weight_bounds(p0=sp.DELAY_WEIGHTS))
    result = tune(problem, "lm", {"max_nfev": 600}, explain=False)
    found = result.parameters
    assert abs(found["delay_s"] / sp.DELAY_PLANT.delay_s - 1.0) < 0.1
    assert abs(found["tau_s"] / sp.DELAY_PLANT.tau_s - 1.0) < 0.1
    planted = TuningProblem((drive,), plant=sp.DELAY_PLANT).evaluate(sp.DELAY_WEIGHTS)[0].cost
    assert result.cost_final <= planted
    assert result.simulation["plant"]["delay_s"] == found["delay_s"]  # the tuned actuator

"""Limits on KPIs (lattune_core.limits): the smooth surrogates' exact gradients, the one place
the penalty enters every evaluation, and tunings within a lateral-jerk limit held to a dense
scan of the limiting weight."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from planted_jerk import JERK, jerky_drive, problem_on

from lattune_core.config import config_from_dict
from lattune_core.drive import DriveLog
from lattune_core.errors import ConfigError
from lattune_core.evaluate.evaluator import (
    COST,
    GRADIENT,
    JACOBIAN,
    NORMAL,
    RESIDUALS,
    RUNS,
    SerialEvaluator,
)
from lattune_core.explain.kpis import NAMES, kpis_of, motion_of, series_of
from lattune_core.explain.surrogates import smooth_kpi
from lattune_core.export import kpi_comments
from lattune_core.io import load, write_drive_log
from lattune_core.limits import (
    COUNTED,
    INNER_SETTLED,
    INNER_WINDOW,
    TOLERANCE,
    Limit,
    Penalty,
    Term,
    limits_section,
    parse_limit,
    stalled,
)
from lattune_core.problem import TuningProblem
from lattune_core.reference import ReferencePath
from lattune_core.sim import content_id
from lattune_core.tuning import Settled, Status, TuningSession, _spec, _tune, make_options, tune

from cli_process import lattune
from conftest import fastest_backend

LIMITED = [name for name in NAMES if name not in COUNTED]


# --- the surrogates ---------------------------------------------------------------------


def wavy_drive() -> tuple[DriveLog, dict[str, np.ndarray]]:
    """6 s at 10 m/s on a straight reference, uneven sample spacing, and a run whose every
    series is a sum of sines (the recording another), so that each KPI has one clear peak."""
    rng = np.random.default_rng(11)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.04, 0.06, 119)])
    s = 10.0 * t
    zeros = np.zeros_like(t)
    ref = ReferencePath(s=s, theta=zeros, kappa=zeros)
    rec = 0.01 * np.sin(1.3 * t)
    drive = DriveLog(t, s, np.full_like(t, 10.0), rec, rec, 0.1 * rec, (ref,), zeros.astype(int))
    series = {
        "d": 0.2 * np.sin(0.9 * t) + 0.05 * np.sin(3.1 * t),
        "theta": 0.02 * np.sin(1.1 * t + 0.3) + 0.004 * np.cos(4.0 * t),
        "kappa": 0.01 * np.sin(1.7 * t) + 0.002 * np.sin(5.3 * t + 1.0),
        "kappa_dot": zeros,
    }
    return drive, series


@pytest.mark.parametrize("name", LIMITED)
def test_surrogate_gradients_are_exact(name: str) -> None:
    """Each surrogate's gradient by the series against central differences of the surrogate
    along a random direction of every series."""
    drive, series = wavy_drive()
    heading = np.zeros(drive.n_samples)
    exact = smooth_kpi(name, drive, series, heading, 1.0).exact
    tau = 0.05 * exact
    kpi = smooth_kpi(name, drive, series, heading, tau)
    rng = np.random.default_rng(5)
    for key in ("d", "theta", "kappa"):
        u = rng.standard_normal(drive.n_samples) * np.abs(series[key]).max()
        h = 1e-6

        def at(step: float, key: str = key, u: np.ndarray = u) -> float:
            moved = {**series, key: series[key] + step * u}
            return smooth_kpi(name, drive, moved, heading, tau).value

        numeric = (at(h) - at(-h)) / (2 * h)
        analytic = float(kpi.gradient.get(key, np.zeros(drive.n_samples)) @ u)
        assert analytic == pytest.approx(numeric, rel=1e-5, abs=1e-9 * abs(kpi.value)), key


@pytest.mark.parametrize("name", ["lateral_error_max", "lateral_jerk_max", "lateral_error_p95"])
def test_surrogates_tend_to_the_statistic(name: str) -> None:
    """Log-sum-exp lies within [max, max + τ log 2n]; the smooth quantile, at a small τ,
    within the gap between the order statistics around the 95th percentile's rank."""
    drive, series = wavy_drive()
    heading = np.zeros(drive.n_samples)
    exact = smooth_kpi(name, drive, series, heading, 1.0).exact
    for share in (0.1, 0.01, 1e-4):
        tau = share * exact
        kpi = smooth_kpi(name, drive, series, heading, tau)
        if name.endswith("_max"):
            n = drive.n_samples
            assert exact <= kpi.value <= exact + tau * math.log(2 * n) + 1e-15
        elif share == 1e-4:
            a = np.sort(np.abs(motion_of(drive, series, heading).d))
            rank = math.floor(0.95 * (a.size - 1))
            assert a[rank - 1] - tau <= kpi.value <= a[rank + 2] + tau


# --- the penalty in the evaluation path -----------------------------------------------------


@pytest.fixture(scope="module")
def jerky() -> DriveLog:
    return jerky_drive()


def values_of(drive: DriveLog, run) -> dict[str, float | None]:
    return kpis_of([motion_of(drive, series_of(run, "paper_mpc"))]).values


def values_of_run(drive: DriveLog, run, component: str) -> dict[str, float | None]:
    return kpis_of([motion_of(drive, series_of(run, component))]).values


def jerk_of(drive: DriveLog, runs) -> float:
    return kpis_of([motion_of(drive, series_of(runs[0], "paper_mpc"))]).values["lateral_jerk_max"]


def test_the_penalty_enters_every_evaluation(jerky: DriveLog) -> None:
    """With an active term, the cost a derivative-free tuner sees (costs only) is the one
    the gradient tuners see, J + ‖r_c‖², and the residuals, gradient, Jacobian and normal
    equations all carry r_c; the gradient matches central differences of that cost."""
    plain = problem_on(jerky)
    p = plain.bounds.p0
    (run,) = plain.evaluate(p)
    term = Term(Limit("lateral_jerk_max", JERK), content_id(jerky), multiplier=0.3)
    penalty = Penalty((term,), 1000.0, run.cost, "paper_mpc")
    limited = dataclasses.replace(plain, penalty=penalty)
    evaluator = SerialEvaluator()
    evaluator.prepare(limited.drives, limited.simulation, limited.backend)
    cost, grad, jac, normal, res = (
        evaluator.evaluate(p, want=want)[0]
        for want in (COST, GRADIENT, JACOBIAN, NORMAL, RESIDUALS)
    )
    r = res.residuals
    assert r.size == 4 * jerky.n_samples + 1 and r[-1] > 0
    assert cost.cost == grad.cost == pytest.approx(float(r @ r), rel=1e-12)
    assert cost.cost > run.cost
    assert jac.jacobian.shape == (r.size, p.size)
    assert np.allclose(grad.gradient, 2 * jac.jacobian.T @ jac.residuals, rtol=1e-10)
    assert np.allclose(normal.normal.jtr, jac.jacobian.T @ jac.residuals, rtol=1e-10)
    h = 1e-5 * p[0]
    e0 = np.eye(p.size)[0]
    up, down = (evaluator.evaluate(p + s * h * e0)[0].cost for s in (1, -1))
    assert grad.gradient[0] == pytest.approx((up - down) / (2 * h), rel=1e-3)


def test_a_limit_holds_on_every_drive(jerky: DriveLog) -> None:
    """Two drives (the second from half the offset, so its KPIs differ): each gets its own
    residual per limit, and the result's value is the larger drive's."""
    short = jerky_drive(0.1)
    plain = dataclasses.replace(problem_on(jerky), drives=(jerky, short))
    runs = plain.evaluate(plain.bounds.p0)
    limits = (Limit("lateral_error_rms", 0.01), Limit("lateral_jerk_max", JERK))
    terms = tuple(Term(limit, content_id(d), 0.1) for limit in limits for d in (jerky, short))
    penalty = Penalty(terms, 1000.0, 1.0, "paper_mpc")
    evaluator = SerialEvaluator()
    limited = dataclasses.replace(plain, penalty=penalty)
    evaluator.prepare(limited.drives, limited.simulation, limited.backend)
    (evaluation,) = evaluator.evaluate(plain.bounds.p0, want=RESIDUALS)
    assert [d.residuals.size for d in evaluation.per_drive] == [
        4 * jerky.n_samples + 2, 4 * short.n_samples + 2,
    ]  # fmt: skip
    section = limits_section(limits, plain.drives, runs, "paper_mpc")
    for limit in limits:
        each = [values_of(d, r)[limit.name] for d, r in zip(plain.drives, runs, strict=True)]
        assert each[0] != each[1]
        assert section[limit.name]["value"] == max(each)


def test_ml_reads_its_covariance_past_the_penaltys_rows(jerky: DriveLog) -> None:
    """Within a limit each drive's residuals end with its penalty's rows, which measure
    nothing: ml's covariance report leaves them out of the informative rows and of every
    series, on each drive (a limited ml run ended in an IndexError, seen on Apollo's record)."""
    from lattune_core.evaluate.finite_differences import STEP
    from lattune_core.explain.identifiability import informative_rows, residual_series
    from lattune_core.tuners.ml import covariance_report

    short = jerky_drive(0.1)
    plain = dataclasses.replace(problem_on(jerky), drives=(jerky, short))
    limit = Limit("lateral_error_rms", 0.01)
    penalty = Penalty(tuple(Term(limit, content_id(d), 0.1) for d in (jerky, short)), 1e3, 1.0,
                      "paper_mpc")  # fmt: skip
    limited = dataclasses.replace(plain, penalty=penalty)
    session = TuningSession(limited)
    r = session.residuals(session.q0)
    appended = [penalty.rows(drive) for drive in limited.drives]
    assert appended == [1, 1] and r.size == 4 * (jerky.n_samples + short.n_samples) + 2
    channels = limited.simulation.channels
    mask = informative_rows(limited.drives, channels, appended)
    series = residual_series(limited.drives, channels, appended)
    rows = [4 * jerky.n_samples, r.size - 1]  # each drive's penalty row
    assert mask.size == r.size and not mask[rows].any() and r[rows[0]] > 0
    assert not any(np.isin(rows, s).any() for s in series)
    assert sorted(np.concatenate(series)) == sorted(np.flatnonzero(mask))
    report = covariance_report(session, session.q0, STEP, "exact")
    assert report["covariance_names"] == [n for n, f in zip(limited.names, limited.free_mask,
                                                            strict=True) if f]  # fmt: skip


def test_a_steering_limit_on_a_component_that_steers(autoware_sample) -> None:
    """Autoware's MPC commands a steering angle: its steering-rate limit reads the steer
    series (rad/s), and the penalised gradient by every free weight is exact (the command
    kept double: the node's float32 cast is a step of ~1e-8 rad the differences would see)."""
    from lattune_core.components.autoware_mpc.port import MpcSettings

    (drive,) = load(autoware_sample(15.0)[1])
    settings = MpcSettings(float32_command=False)
    plain = TuningProblem(drive, component="autoware_mpc", settings=settings)
    p = plain.bounds.p0
    (run,) = plain.evaluate(p)
    value = values_of_run(drive, run, "autoware_mpc")["steering_rate_max"]
    limit = Limit("steering_rate_max", 0.8 * value)
    term = Term(limit, content_id(drive), multiplier=0.2)
    penalty = Penalty((term,), 1000.0, run.cost, "autoware_mpc")
    limited = dataclasses.replace(plain, penalty=penalty)
    evaluator = SerialEvaluator()
    evaluator.prepare(limited.drives, limited.simulation, limited.backend)
    cost, grad = (evaluator.evaluate(p, want=w)[0] for w in (COST, GRADIENT))
    assert cost.cost == grad.cost > run.cost
    for i in np.flatnonzero(plain.free_mask):
        h = 1e-5 * max(abs(p[i]), 1e-3)
        e = np.eye(p.size)[i]
        up, down = (evaluator.evaluate(p + s * h * e)[0].cost for s in (1, -1))
        assert grad.gradient[i] == pytest.approx((up - down) / (2 * h), rel=2e-3, abs=1e-9)
    section = limits_section((limit,), [drive], [run], "autoware_mpc")
    assert section["steering_rate_max"]["unit"] == "rad/s"
    assert section["steering_rate_max"]["value"] == pytest.approx(value, rel=1e-12)


# --- tuning within a limit ----------------------------------------------------------------


@pytest.fixture(scope="module")
def scan(jerky: DriveLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """w_d on a dense log grid around where the jerk crosses the limit: J and the jerk."""
    plain = problem_on(jerky)
    grid = np.geomspace(0.05, 0.8, 241)
    weights = np.tile(plain.bounds.p0, (grid.size, 1))
    weights[:, 0] = grid
    evaluator = SerialEvaluator()
    evaluator.prepare(plain.drives, plain.simulation, plain.backend)
    done = evaluator.evaluate(weights, want=RUNS)
    costs = np.array([e.cost for e in done])
    jerks = np.array([jerk_of(jerky, e.runs) for e in done])
    return grid, costs, jerks


@pytest.mark.parametrize("method", ["lm", "gd"])
def test_a_limit_is_met_at_the_smallest_cost(jerky: DriveLog, scan, method: str) -> None:
    """Unlimited, the tuner lands where the jerk is above the limit; limited, it meets it
    to 1 % at a J no grid point that meets it beats (to the grid's resolution) and none
    within 1 % undercuts, and the result names the active limit."""
    _, costs, jerks = scan
    free = tune(problem_on(jerky), method, explain=False)
    assert jerk_of(jerky, free.runs_final) > JERK * (1 + TOLERANCE)
    result = tune(problem_on(jerky, Limit("lateral_jerk_max", JERK)), method, explain=False)
    jerk = jerk_of(jerky, result.runs_final)
    assert jerk <= JERK * (1 + TOLERANCE)
    best_met = costs[jerks <= JERK].min()
    best_near = costs[jerks <= JERK * (1 + TOLERANCE)].min()
    assert best_near * (1 - 1e-3) <= result.cost_final <= best_met * (1 + 1e-3)
    assert result.cost_final > free.cost_final
    assert result.success and result.status == Status.DONE
    assert "active limit: lateral_jerk_max" in result.message
    entry = result.extra["limits"]["lateral_jerk_max"]
    assert entry == {
        "limit": JERK, "value": pytest.approx(jerk, rel=1e-12), "unit": "m/s³",
        "active": True, "violated": False,
    }  # fmt: skip
    assert result.cost_final == pytest.approx(sum(r.cost for r in result.runs_final), rel=1e-12)


def test_an_infeasible_limit_keeps_the_least_violating_weights(jerky: DriveLog) -> None:
    """Every run starts at the recording's first state, 0.2 m off the path, so no weights
    keep the lateral error under 0.1 m: not a success, a message that says which limit and
    by how much, and the weights of the round that came closest, no farther off than the
    start's."""
    d0 = abs(float(jerky.d[0]))
    problem = problem_on(jerky, Limit("lateral_error_max", d0 / 2))
    result = tune(problem, "lm", explain=False)
    assert not result.success and result.status == Status.LIMITS
    assert "cannot be met: lateral_error_max" in result.message
    entry = result.extra["limits"]["lateral_error_max"]
    assert entry["violated"] and entry["value"] >= d0
    rounds = result.extra["limit_rounds"]
    assert entry["value"] == pytest.approx(d0 / 2 * (1 + min(r["violation"] for r in rounds)))
    plain = problem_on(jerky)
    start = kpis_of([motion_of(jerky, series_of(plain.evaluate(plain.bounds.p0)[0], "paper_mpc"))])
    assert entry["value"] <= start.values["lateral_error_max"]


def test_a_round_ends_at_its_inner_tolerance(jerky: DriveLog) -> None:
    """The stall rule holds once the best fell by less than its share over the window, and
    not while it falls faster; a session given a rule ends at the first report where it
    holds, and ``tune``'s round reports that as done, marked ``settled``, with its best."""
    falling = [(i, 0.0, 10.0 * (1 - 2 * INNER_SETTLED) ** i) for i in range(INNER_WINDOW + 3)]
    assert not any(stalled(falling[: k + 1]) for k in range(len(falling)))
    flat = [*falling, *((i, 0.0, falling[-1][2]) for i in range(INNER_WINDOW))]
    held = [stalled(flat[: k + 1]) for k in range(len(flat))]
    assert held.index(True) == len(flat) - 1  # the window spans only the flat reports
    slow = [(i, 0.0, 10.0 * (1 - 0.5 * INNER_SETTLED / INNER_WINDOW) ** i) for i in range(9)]
    assert stalled(slow)
    session = TuningSession(problem_on(jerky), settled=lambda history: len(history) == 3)
    session.report(2.0, session.q0)
    session.report(1.0, session.q0)
    with pytest.raises(Settled):
        session.report(0.5, session.q0)
    plain = problem_on(jerky)
    free = _tune(plain, "gd", _spec("gd"), make_options("gd", None), None, None, None,
                 SerialEvaluator(), explain=False)  # fmt: skip
    cut = _tune(plain, "gd", _spec("gd"), make_options("gd", None), None, None, None,
                SerialEvaluator(), explain=False, settled=lambda h: len(h) == 2)  # fmt: skip
    assert free.nit > 2 and "settled" not in free.extra
    assert cut.nit == 2 and cut.extra["settled"] and cut.status == Status.DONE
    assert "settled" in cut.message and cut.cost_final >= free.cost_final
    assert cut.cost_final == pytest.approx(min(best for _, _, best in cut.history), rel=1e-12)


@pytest.mark.slow
def test_a_steering_rate_limit_costs_at_most_three_unlimited_tunings(autoware_sample) -> None:
    """Autoware's MPC on 20 s of its example drive, lm within steering_rate_max at 90 % of
    what the unlimited lm reaches (J rises several times over: the limit binds hard): the
    limited tuning meets the limit on the re-simulated KPI, names it active, and takes at
    most 3× the unlimited tuning's closed-loop runs (issue 28's bench target)."""
    (drive,) = load(autoware_sample(20.0)[1])
    plain = TuningProblem(drive, component="autoware_mpc")
    free = tune(plain, "lm", explain=False)
    reached = values_of_run(drive, free.runs_final[0], "autoware_mpc")["steering_rate_max"]
    limit = Limit("steering_rate_max", 0.9 * reached)
    result = tune(dataclasses.replace(plain, limits=(limit,)), "lm", explain=False)
    (run,) = plain.evaluate(result.weights)
    value = values_of_run(drive, run, "autoware_mpc")["steering_rate_max"]
    assert value <= limit.value * (1 + TOLERANCE)
    entry = result.extra["limits"]["steering_rate_max"]
    assert entry["active"] and not entry["violated"]
    assert entry["value"] == pytest.approx(value, rel=1e-9)
    assert result.cost_final > free.cost_final
    assert result.nfev <= 3 * free.nfev, result.extra["limit_rounds"]


# --- configs and the command line -------------------------------------------------------


def test_limits_in_a_config_and_on_the_command_line() -> None:
    config = config_from_dict({"limits": {"lateral_jerk_max": 2.5, "lateral_error_max": 0.3}})
    assert config.limits == (Limit("lateral_jerk_max", 2.5), Limit("lateral_error_max", 0.3))
    assert config_from_dict(config.to_dict()).limits == config.limits
    assert config.problem((wavy_drive()[0],)).limits == config.limits
    assert parse_limit(" lateral_jerk_rms = 1.5") == Limit("lateral_jerk_rms", 1.5)
    for bad, words in (
        ({"max_lateral_jerk": 2.5}, "no KPI 'max_lateral_jerk'"),
        ({"steering_reversals_per_km": 3}, "counts events"),
        ({"lateral_jerk_max": -1}, "positive"),
        ({"lateral_jerk_max": "2"}, "must be a number"),
    ):
        with pytest.raises(ConfigError, match=words):
            config_from_dict({"limits": bad})
    with pytest.raises(ConfigError, match="NAME=VALUE"):
        parse_limit("lateral_jerk_max")


def test_the_batch_reports_its_limits(jerky: DriveLog, tmp_path: Path) -> None:
    """``--limit`` twice: the document's ``limits`` section holds each, its value the KPI
    of the tuned weights re-simulated here, stdout says each; a limit that cannot be met
    (the lateral error under the first sample's 0.2 m) makes the run a failure (exit 1,
    success false)."""
    log = tmp_path / "jerky.mcap"
    write_drive_log(log, jerky)
    out = tmp_path / "r.json"
    proc = lattune(
        "--batch", log, "--tuner", "lm", "--backend", fastest_backend(), "--out", out,
        "--limit", "lateral_jerk_max=1.9", "--limit", "lateral_error_max=0.5",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["success"] and doc["config"]["limits"] == {
        "lateral_jerk_max": 1.9, "lateral_error_max": 0.5,
    }  # fmt: skip
    runs = problem_on(jerky).evaluate(np.array(list(doc["weights"].values())))
    values = kpis_of([motion_of(jerky, series_of(runs[0], "paper_mpc"))]).values
    for name, limit in (("lateral_jerk_max", 1.9), ("lateral_error_max", 0.5)):
        entry = doc["limits"][name]
        assert entry["limit"] == limit and not entry["violated"]
        assert entry["value"] == pytest.approx(values[name], rel=1e-9)
        assert entry["value"] <= limit * (1 + TOLERANCE)
        assert f"limit {name} ≤ {limit:.4g}" in proc.stdout
    assert doc["limits"]["lateral_jerk_max"]["active"]
    assert not doc["limits"]["lateral_error_max"]["active"]
    header = kpi_comments(doc)  # an export's header comment: every KPI, then the limits
    assert len(header) == 1 + len(NAMES) + 2
    for name, line in zip(NAMES, header[1:], strict=False):
        start, tuned = doc["kpis"]["start"][name], doc["kpis"]["tuned"][name]
        assert line.split()[:4] == [f"{name}:", f"{start:.4g}", "->", f"{tuned:.4g}"]
    assert header[-2].startswith("limit lateral_jerk_max <= 1.9 m/s³: ")
    proc = lattune(
        "--batch", log, "--tuner", "lm", "--backend", fastest_backend(), "--out", out,
        "--force", "--max-iter", "2", "--limit", "lateral_error_max=0.1",
    )  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    doc = json.loads(out.read_text())
    assert not doc["success"] and doc["status_name"] == "limits"
    assert "VIOLATED" in proc.stdout

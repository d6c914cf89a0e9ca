"""The KPI objective (lattune_core.objective): Apollo-style grades relative to the start,
minimised by gradient tuners to the minimum a dense scan finds, from configs and the CLI."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from planted_jerk import jerky_drive, problem_on

from lattune_core.config import config_from_dict
from lattune_core.drive import DriveLog
from lattune_core.errors import ConfigError
from lattune_core.evaluate.evaluator import COST, GRADIENT, JACOBIAN, RUNS, SerialEvaluator
from lattune_core.explain.kpis import kpis_of, motion_of, series_of
from lattune_core.io import write_drive_log
from lattune_core.objective import DEFAULT_WEIGHTS, ObjectiveSpec, graded, objective_value
from lattune_core.tuning import tune

from cli_process import lattune
from conftest import fastest_backend

GRADED = (("lateral_error_rms", 1.0), ("lateral_jerk_max", 2.0))


@pytest.fixture(scope="module")
def jerky() -> DriveLog:
    return jerky_drive()


def kpi_problem(drive: DriveLog):
    return dataclasses.replace(problem_on(drive), objective=ObjectiveSpec("kpi", GRADED))


def values_of(drive: DriveLog, run) -> dict[str, float]:
    return kpis_of([motion_of(drive, series_of(run, "paper_mpc"))]).values


def test_the_start_scores_the_weights_and_every_evaluation_grades(jerky: DriveLog) -> None:
    """At the start J_kpi is Σ ωₖ; elsewhere each grade is ωₖ (sₖ/sₖ(θ₀))², the surrogates
    within 1 % of the KPIs; the gradient is 2 Jᵀr and matches central differences."""
    problem = graded(kpi_problem(jerky))
    p0 = problem.bounds.p0
    evaluator = SerialEvaluator()
    evaluator.prepare(problem.drives, problem.simulation, problem.backend)
    assert evaluator.evaluate(p0)[0].cost == pytest.approx(3.0, rel=1e-12)
    p = p0.copy()
    p[0] = 0.02
    start, here = (values_of(jerky, problem.evaluate(w)[0]) for w in (p0, p))
    cost, grad, jac = (evaluator.evaluate(p, want=w)[0] for w in (COST, GRADIENT, JACOBIAN))
    want = sum(w * (here[k] / start[k]) ** 2 for k, w in GRADED)
    assert cost.cost == pytest.approx(want, rel=2e-2)
    assert grad.cost == cost.cost
    assert np.allclose(grad.gradient, 2 * jac.jacobian.T @ jac.residuals, rtol=1e-10)
    h = 1e-5 * p[0]
    e0 = np.eye(p.size)[0]
    up, down = (evaluator.evaluate(p + s * h * e0)[0].cost for s in (1, -1))
    assert grad.gradient[0] == pytest.approx((up - down) / (2 * h), rel=1e-3)


@pytest.mark.parametrize("method", ["lm", "gd"])
def test_gradient_tuners_reach_the_scans_minimum(jerky: DriveLog, method: str) -> None:
    """w_d alone free: the tuned J_kpi is no higher than at any point of a dense scan of
    w_d (gd with an ε of 1e-7: its rule compares steps, not the distance to the minimum),
    and within 0.5 % of the scan's least grade of the exact KPIs; J stays the imitation
    cost of the runs, J_kpi is in the result's ``objective``."""
    problem = graded(kpi_problem(jerky))
    options = {"tolerance": 1e-7} if method == "gd" else None
    result = tune(problem, method, options=options, explain=False)
    section = result.extra["objective"]
    assert section["mode"] == "kpi" and section["weights"] == dict(GRADED)
    assert section["initial"] == pytest.approx(3.0, rel=1e-12)
    grid = np.geomspace(1e-3, 5.0, 161)
    weights = np.tile(problem.bounds.p0, (grid.size, 1))
    weights[:, 0] = grid
    evaluator = SerialEvaluator()
    evaluator.prepare(problem.drives, problem.simulation, problem.backend)
    done = evaluator.evaluate(weights, want=RUNS)
    assert section["final"] <= min(e.cost for e in done) * (1 + 1e-6)
    start = values_of(jerky, result.runs_initial[0])
    exact = [
        sum(w * (values_of(jerky, e.runs[0])[k] / start[k]) ** 2 for k, w in GRADED) for e in done
    ]
    tuned = values_of(jerky, result.runs_final[0])
    assert sum(w * (tuned[k] / start[k]) ** 2 for k, w in GRADED) <= min(exact) * 1.005
    assert result.cost_final == pytest.approx(sum(r.cost for r in result.runs_final))
    assert section["final"] == pytest.approx(objective_value(problem, result.runs_final))


def test_objective_in_a_config() -> None:
    config = config_from_dict({"objective": {"mode": "kpi", "lateral_jerk_max": 4}})
    assert config.objective == ObjectiveSpec("kpi", (("lateral_jerk_max", 4.0),))
    assert config_from_dict(config.to_dict()).objective == config.objective
    assert "objective" not in config_from_dict({}).to_dict()
    assert ObjectiveSpec("kpi").graded == tuple(DEFAULT_WEIGHTS.items())
    for bad, words in (
        ({"mode": "grade"}, "choose imitate or kpi"),
        ({"mode": "kpi", "jerk": 1}, "no KPI 'jerk'"),
        ({"steering_reversals_per_km": 1}, "counts events"),
        ({"lateral_jerk_max": -2}, "0 or more"),
    ):
        with pytest.raises(ConfigError, match=words):
            config_from_dict({"objective": bad})


def test_the_batch_grades_kpis(jerky: DriveLog, tmp_path: Path) -> None:
    """``--objective kpi`` over a config's weights: the document's ``objective`` has the
    grade at the start (Σ ω) and lower at the tuned weights, stdout says both."""
    log, config, out = tmp_path / "jerky.mcap", tmp_path / "c.toml", tmp_path / "r.json"
    write_drive_log(log, jerky)
    config.write_text("[objective]\nlateral_error_rms = 1.0\nlateral_jerk_max = 2.0\n")
    proc = lattune(
        "--batch", log, "--config", config, "--objective", "kpi", "--tuner", "lm",
        "--backend", fastest_backend(), "--out", out,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["config"]["objective"] == {"mode": "kpi", **dict(GRADED)}
    section = doc["objective"]
    assert section["initial"] == pytest.approx(3.0, rel=1e-12)
    assert section["final"] < section["initial"]
    assert f"{section['initial']:.6g} → {section['final']:.6g}" in proc.stdout
    tuned = doc["kpis"]["tuned"]
    start = doc["kpis"]["start"]
    assert tuned["lateral_jerk_max"] < start["lateral_jerk_max"]

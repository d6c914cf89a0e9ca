"""Tuned weights explained on real results: bounds, undetermined weights, noise; tune()'s guard."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml

from lattune_core import TuningProblem, tune
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import (
    P0,
    P_MAX,
    P_MIN,
    WEIGHT_NAMES,
    PlannerSettings,
    weight_bounds,
)
from lattune_core.config import TuningConfig
from lattune_core.evaluate import evaluator as evaluate
from lattune_core.explain.diagnosis import BUDGET
from lattune_core.export import write_result
from lattune_core.io import load_drive_segments
from lattune_core.tuning import IterationInfo

from conftest import fastest_backend

NARROW = weight_bounds(p0=P0, p_min=np.array([1e-5, *P_MIN[1:]]), p_max=P_MAX)


@pytest.fixture(scope="module")
def on_bound(planted):
    """lm on the planted log with w_d's lower bound (1e-5) above its planted value (2.2e-6)."""
    return tune(TuningProblem(planted, bounds=NARROW, backend=fastest_backend()), "lm")


def test_a_weight_on_its_bound_is_warned_about_with_what_to_do(on_bound) -> None:
    assert on_bound.weights[0] == pytest.approx(1e-5, rel=1e-3)
    (warning,) = [w for w in on_bound.diagnosis.warnings if w.startswith("w_d ")]
    assert "w_d = 1e-05 is on its lower bound (1e-05)" in warning
    assert "wants less of it than the bounds allow" in warning and "hold w_d" in warning
    bounds = on_bound.diagnosis.details["bounds"]
    assert {"weight": "w_d", "side": "lower", "on": True, "bound": 1e-5} in bounds


def test_weights_inside_their_bounds_get_no_bound_warning(planted_lm) -> None:
    result = planted_lm
    assert not any("bound" in w for w in result.diagnosis.warnings)
    assert "w_d matters most" in " ".join(result.diagnosis.explanations)
    assert not result.diagnosis.details["noise"]["below_noise"]


def test_an_undetermined_weight_gets_a_range_that_closed_loop_runs_confirm(
    test_track, test_track_lm
) -> None:
    diagnosis = test_track_lm.diagnosis
    (sentence,) = [e for e in diagnosis.explanations if e.startswith("w_kappa ")]
    assert sentence.startswith("w_kappa is not determined by this drive: anything from ")
    assert "fits within 1 % of the cost" in sentence
    low, high = diagnosis.details["weights"]["w_kappa"]["fits_within_1pct"]
    assert high / low > 100  # many decades: the drive cannot see w_kappa
    # w_kappa's null direction moves it alone; both ends really fit within 1 %
    for value in (low, high):
        weights = test_track_lm.weights.copy()
        weights[WEIGHT_NAMES.index("w_kappa")] = value
        cost = closed_loop(test_track, PlannerSettings(), weights, backend=fastest_backend()).cost
        assert cost <= 1.01 * test_track_lm.cost_final
    assert diagnosis.details["checked"] and 0 < diagnosis.details["evaluations"] <= BUDGET
    assert "determines 2 of the 4 directions" in diagnosis.explanations[0]


def test_a_gain_below_the_noise_is_flagged(bad_logs: Path) -> None:
    """--use-intact on the damaged log: lm lowers J by 0.2 %, less than 4·σ²."""
    drives = load_drive_segments(bad_logs / "crc_mismatch.mcap", use_intact=True)
    result = tune(TuningProblem(tuple(drives), backend=fastest_backend()), "lm")
    noise = result.diagnosis.details["noise"]
    assert noise["below_noise"] and noise["gain"] < noise["expected_from_noise"]
    assert any(
        "less than fitting 4 free weights to noise alone would" in w
        for w in result.diagnosis.warnings
    )


def test_a_failing_report_never_discards_the_result(test_track, monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("singular")

    monkeypatch.setattr("lattune_core.tuning.identifiability", broken)
    monkeypatch.setattr("lattune_core.tuning.diagnose", broken)
    result = tune(TuningProblem(test_track, backend=fastest_backend()), "lm", max_iter=2)
    assert result.cost_final < result.cost_initial
    assert result.extra["identifiability"] == {
        "available": False,
        "reason": "failed: RuntimeError: singular",
    }
    assert result.diagnosis is None and result.extra["diagnosis_failed"] == "RuntimeError: singular"


def test_a_run_that_did_not_move_says_so(test_track) -> None:
    stop = threading.Event()
    stop.set()  # stopped before the tuner's first step
    result = tune(TuningProblem(test_track, backend=fastest_backend()), "lm", stop=stop)
    assert result.cost_final == result.cost_initial
    assert "The tuning did not lower the cost: the start weights are kept." in (
        result.diagnosis.warnings
    )


def test_without_a_report_the_diagnosis_still_warns_and_checks(planted, monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("singular")

    monkeypatch.setattr("lattune_core.tuning.identifiability", broken)
    result = tune(TuningProblem(planted, bounds=NARROW, backend=fastest_backend()), "lm")
    assert any(w.startswith("w_d = 1e-05 is on its lower bound") for w in result.diagnosis.warnings)
    assert result.diagnosis.details["weights"]["w_d"]["determined"] is None
    assert "(moved alone)" in " ".join(result.diagnosis.explanations)


def test_after_a_stop_no_further_closed_loop_run_is_made(test_track, monkeypatch) -> None:
    stop = threading.Event()
    after_stop: list[evaluate.Want] = []  # what each evaluation after the stop asked for
    original = evaluate.evaluate_drive

    def counted(*args, **kwargs):
        if stop.is_set():
            after_stop.append(kwargs.get("want", evaluate.COST))
        return original(*args, **kwargs)

    monkeypatch.setattr(evaluate, "evaluate_drive", counted)

    def on_iteration(info: IterationInfo) -> None:
        stop.set()

    problem = TuningProblem(test_track, backend=fastest_backend())
    result = tune(problem, "gd", callback=on_iteration, stop=stop)
    assert result.interrupted and result.iterations == 1
    # only the runs at the best weights, once, for the result (the line search kept costs)
    assert after_stop == [evaluate.RUNS]
    assert sum(run.cost for run in result.runs_final) == result.cost_final
    assert result.extra["identifiability"]["reason"] == "not computed: the run was stopped"
    assert not result.diagnosis.details["checked"]
    assert "not checked: the run was stopped" in result.diagnosis.explanations[-1]


def test_json_carries_warnings_and_diagnosis_and_yaml_the_provenance(
    tmp_path: Path, on_bound, planted
) -> None:
    doc = json.loads(
        write_result(tmp_path / "r.json", on_bound, [planted], TuningConfig()).read_text()
    )
    assert doc["warnings"] == list(on_bound.diagnosis.warnings)
    assert doc["diagnosis"]["bounds"][0]["weight"] == "w_d"
    assert doc["diagnosis"]["explanations"] == list(on_bound.diagnosis.explanations)
    text = write_result(tmp_path / "r.yaml", on_bound, [planted], TuningConfig()).read_text()
    comments = [line for line in text.splitlines() if line.startswith("#")]
    assert comments[0].startswith("# tuned by lattune ") and comments[0].endswith("with lm")
    assert f"(sha256 {planted.sha256})" in comments[1] and str(planted.source) in comments[1]
    assert comments[2].startswith("# cost J: ")
    assert any(line.startswith("# warning: w_d = 1e-05 is on its lower bound") for line in comments)
    params = yaml.safe_load(text)
    assert list(params["lateral_planner"]["ros__parameters"]) == list(WEIGHT_NAMES)

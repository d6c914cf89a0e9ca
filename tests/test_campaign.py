"""Campaigns: the planted campaign generalises, folds keep groups whole, --evaluate agrees."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from lattune_bench.samples import PLANTED_WEIGHTS, build_planted_campaign
from lattune_core import TuningProblem, tune
from lattune_core.campaign import (
    CampaignDrive,
    FoldOutcome,
    cross_validate,
    evaluate_weights,
    expand_logs,
    fold_splits,
    read_weights,
    validation_report,
)
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import (
    P0,
    WEIGHT_NAMES,
    PlannerSettings,
    weight_bounds,
)
from lattune_core.errors import ConfigError
from lattune_core.evaluate.evaluator import SerialEvaluator
from lattune_core.io import write_drive_log

from cli_process import lattune
from conftest import SAMPLES

SETTINGS = PlannerSettings()


@pytest.fixture(scope="module")
def campaign() -> list[CampaignDrive]:
    drives = build_planted_campaign(3, 30.0, seed=7)
    return [
        CampaignDrive(d, f"road{i}.mcap", f"road{i}", "validation" if i == 2 else "train")
        for i, d in enumerate(drives)
    ]


def test_weights_tuned_on_two_planted_roads_fit_the_third(campaign) -> None:
    """The planner with one weight set on three roads, sensor noise: tuned on two, the third
    drive's J is within 2 % of its J at the planted weights (its noise floor)."""
    train, validation = campaign[:2], campaign[2:]
    result = tune(TuningProblem(tuple(d.drive for d in train)), "lm")
    floor = closed_loop(validation[0].drive, SETTINGS, PLANTED_WEIGHTS).cost
    with SerialEvaluator() as evaluator:
        report = validation_report(
            evaluator, train, validation, SETTINGS, "fast", result.initial_weights,
            result.weights, result.cost_final,
        )  # fmt: skip
    assert report["cost_final"] <= 1.02 * floor < report["cost_initial"]
    assert report["drives"][0]["role"] == "validation"
    # the campaign's cost is the sum over its drives, and each drive's J is reported
    assert result.cost_final == pytest.approx(float(np.sum(result.costs_final)), rel=1e-12)
    n = [d.drive.n_samples for d in train]
    np.testing.assert_allclose(result.costs_per_sample, result.costs_final / n, rtol=1e-15)
    assert 0.5 < report["gap"] < 2.0


def test_folds_never_split_a_group_and_repeat_with_their_seed() -> None:
    groups = ["a", "a", "b", "c", "c", "c", "d", "e"]
    samples = [100, 50, 300, 20, 20, 20, 200, 80]
    splits = fold_splits(groups, samples, 3, seed=4)
    assert sorted(i for fold in splits for i in fold) == list(range(len(groups)))
    for fold in splits:
        inside = {groups[i] for i in fold}
        outside = {groups[i] for f in splits if f is not fold for i in f}
        assert fold and not inside & outside
    assert fold_splits(groups, samples, 3, seed=4) == splits
    assert any(fold_splits(groups, samples, 3, seed=s) != splits for s in range(5, 15))
    with pytest.raises(ConfigError, match="only 5 group"):
        fold_splits(groups, samples, 6, seed=0)


def test_cross_validation_tunes_each_fold_from_the_same_start(campaign) -> None:
    drives = [
        CampaignDrive(d.drive, d.path, "one" if i < 2 else "two", "train")
        for i, d in enumerate(campaign)
    ]
    starts = []

    def tune_on(fit):
        problem = TuningProblem(tuple(d.drive for d in fit))
        starts.append(problem.bounds.p0.copy())
        result = tune(problem, "lm", max_iter=2)
        return FoldOutcome(result.weights, result.cost_initial, result.cost_final)

    with SerialEvaluator() as evaluator:
        report = cross_validate(drives, 2, 0, tune_on, evaluator, SETTINGS, "fast", P0)
    assert len(report["folds"]) == 2 and all(np.array_equal(s, P0) for s in starts)
    for fold in report["folds"]:
        assert not set(fold["train"]) & set(fold["validation"])
        assert fold["validation_cost_final"] > 0 and fold["train_cost_final"] > 0
    assert set(report["spread"]["range_log10"]) == set(WEIGHT_NAMES)


def test_weights_files_are_read_and_bad_ones_refused(tmp_path: Path) -> None:
    good = tmp_path / "w.yaml"
    good.write_text(
        "lateral_planner:\n  ros__parameters:\n"
        + "".join(f"    {n}: {w}\n" for n, w in zip(WEIGHT_NAMES, P0, strict=True))
    )
    np.testing.assert_array_equal(read_weights(good, weight_bounds(), "paper_mpc"), P0)
    missing = tmp_path / "m.json"
    missing.write_text(json.dumps({"weights": {"w_d": 1.0}}))
    with pytest.raises(ConfigError, match="missing weight"):
        read_weights(missing, weight_bounds(), "paper_mpc")
    nan = tmp_path / "n.json"
    nan.write_text(
        '{"weights": {"w_d": NaN, "w_theta": 1, "w_kappa": 1, "w_kappa_dot": 1, "w_u": 1}}'
    )
    with pytest.raises(ConfigError, match="w_d = nan is not a finite"):
        read_weights(nan, weight_bounds(), "paper_mpc")


def test_a_manifest_names_logs_with_groups_and_roles(tmp_path: Path, planted_path: Path) -> None:
    (tmp_path / "a.mcap").write_bytes(planted_path.read_bytes())
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"path,group,role\na.mcap,car1,\n{planted_path},car2,validation\n")
    entries = expand_logs([manifest])
    assert [(e.path.name, e.group, e.role) for e in entries] == [
        ("a.mcap", "car1", "train"),
        ("planted.mcap", "car2", "validation"),
    ]
    assert [e.path.name for e in expand_logs([tmp_path])] == ["a.mcap"]


def test_a_folders_campaign_is_its_mcap_logs_without_its_apollo_record(
    tmp_path: Path, planted_path: Path
) -> None:
    """The file browser lists Apollo records, but a folder opened as a campaign is still its
    .mcap logs: sample_logs holds a record beside them, and taking it as one more drive
    made `lattune-tui sample_logs` refuse the whole campaign on a base install (seen in
    tmux) and changed what --batch sample_logs tunes on."""
    (tmp_path / "a.mcap").write_bytes(planted_path.read_bytes())
    shutil.copyfile(SAMPLES / "apollo_lqr.record", tmp_path / "drive.record")
    assert [e.path for e in expand_logs([tmp_path])] == [tmp_path / "a.mcap"]


def test_evaluate_gives_the_per_drive_costs_of_a_tuning_run(tmp_path: Path, campaign) -> None:
    logs = []
    for d in campaign:
        logs += ["--batch", str(tmp_path / d.path)]
        write_drive_log(tmp_path / d.path, d.drive)
    tuned = tmp_path / "tuned.json"
    proc = lattune(*logs, "--tuner", "lm", "--max-iter", "2", "--out", str(tuned))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(tuned.read_text())
    assert [e["role"] for e in doc["drives"]] == ["train"] * 3
    assert sum(e["cost_final"] for e in doc["drives"]) == pytest.approx(doc["cost_final"])
    scored = tmp_path / "scored.json"
    proc = lattune(*logs, "--evaluate", str(tuned), "--out", str(scored))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(scored.read_text())["evaluate"]
    assert [e["cost"] for e in report["drives"]] == [e["cost_final"] for e in doc["drives"]]
    assert "J/sample" in proc.stdout
    # and the same through the engine
    weights = np.array([doc["weights"][n] for n in WEIGHT_NAMES])
    with SerialEvaluator() as evaluator:
        direct = evaluate_weights(evaluator, campaign, SETTINGS, "fast", weights)
    assert [e["cost"] for e in direct["drives"]] == [e["cost_final"] for e in doc["drives"]]


def test_starts_and_validation_reach_the_result_document(tmp_path: Path, campaign) -> None:
    paths = []
    for d in campaign:
        write_drive_log(tmp_path / d.path, d.drive)
        paths.append(str(tmp_path / d.path))
    out = tmp_path / "r.json"
    proc = lattune(
        "--batch", paths[0], "--batch", paths[1], "--validate", paths[2], "--tuner", "lm",
        "--max-iter", "2", "--starts", "2", "--seed", "5", "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert [s["start"] for s in doc["starts"]] == [0, 1, 2]
    assert doc["cost_final"] == min(s["cost"] for s in doc["starts"])
    assert [e["role"] for e in doc["drives"]] == ["train", "train", "validation"]
    val = doc["validation"]
    assert val["cost_final"] == doc["drives"][2]["cost_final"]
    assert val["gap"] == pytest.approx(
        (val["cost_final"] / doc["drives"][2]["samples"])
        / (doc["cost_final"] / (doc["drives"][0]["samples"] + doc["drives"][1]["samples"]))
    )
    assert "generalisation gap" in proc.stdout

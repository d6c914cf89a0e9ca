"""What a day of headless use tripped over (issue 18), through the CLI's entry point."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from cli_process import lattune
from conftest import ROOT, SAMPLES, fastest_backend

# An interpreter where Dask is not installed: its packages cannot be found, as without the extra.
WITHOUT_DASK = """
import importlib.abc, runpy, sys

class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in ("dask", "distributed"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, NotInstalled())
sys.argv[0] = "lattune-tui"
runpy.run_module("lattune_tui", run_name="__main__")
"""


def test_dask_without_the_extra_is_one_line_with_the_install_hint(tmp_path) -> None:
    out = tmp_path / "w.json"
    proc = subprocess.run(
        [sys.executable, "-c", WITHOUT_DASK, "--batch", str(SAMPLES / "planted.mcap"),
         "--dask", "local:2", "--out", str(out)],
        capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    (line,) = [x for x in proc.stderr.splitlines() if x.startswith("lattune-tui:")]
    assert "Dask is not installed" in line and f"pip install -e '{ROOT}[dask]'" in line
    assert not out.exists()


def test_a_scheduler_address_where_nothing_listens_is_refused_as_such(tmp_path) -> None:
    with socket.socket() as probe:  # a port that was free a moment ago: nothing listens
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = tmp_path / "w.json"
    proc = lattune(
        "--batch", str(SAMPLES / "planted.mcap"), "--dask", f"tcp://127.0.0.1:{port}",
        "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert f"connection refused at 127.0.0.1:{port}" in proc.stderr  # not "timed out after 30 s"
    assert not out.exists()


def test_a_validation_that_gets_worse_than_its_start_is_warned_of(tmp_path) -> None:
    out = tmp_path / "w.json"
    proc = lattune(
        "--batch", str(SAMPLES / "test_track.mcap"), "--validate", str(SAMPLES / "planted.mcap"),
        "--tuner", "lm", "--max-iter", "5", "--backend", fastest_backend(), "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    validation = doc["validation"]
    assert validation["cost_final"] > 10 * validation["cost_initial"]  # fit to the track only
    assert validation["change"] == pytest.approx(
        validation["cost_final"] / validation["cost_initial"] - 1
    )
    warned = [line for line in proc.stdout.splitlines() if line.startswith("warning:")]
    assert any("worse than the start on the validation drives" in line for line in warned)
    assert validation["warning"] in doc["warnings"]
    assert f"{100 * validation['change']:+.1f} % against its start" in " ".join(proc.stdout.split())


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("campaign")
    subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "make_campaign.py"), "--out", str(out)],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    return out


def test_tables_at_80_columns_keep_every_number_whole(tmp_path, campaign_dir, monkeypatch) -> None:
    monkeypatch.setenv("COLUMNS", "80")
    out = tmp_path / "w.json"
    proc = lattune(
        "--batch", str(campaign_dir / "manifest.toml"), "--tuner", "lm", "--max-iter", "1",
        "--backend", fastest_backend(), "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "…" not in proc.stdout
    assert max(len(line) for line in proc.stdout.splitlines() if "│" in line) <= 80
    doc = json.loads(out.read_text())
    for entry in doc["drives"]:
        row = next(line for line in proc.stdout.splitlines() if Path(entry["path"]).name in line)
        for key in ("cost_initial", "cost_final"):
            assert f"{entry[key]:.6g}" in row.split(), (key, row)
    assert "(left out at 80 columns: group; --format json has everything)" in proc.stdout


def test_format_json_prints_the_result_document_for_scripts(tmp_path) -> None:
    out = tmp_path / "w.json"
    common = ("--tuner", "lm", "--max-iter", "1", "--backend", fastest_backend())
    proc = lattune("--batch", str(SAMPLES / "planted.mcap"), *common, "--format", "json")
    assert proc.returncode == 0, proc.stderr
    printed = json.loads(proc.stdout)  # stdout is the document alone
    lattune("--batch", str(SAMPLES / "planted.mcap"), *common, "--out", str(out))
    written = json.loads(out.read_text())
    assert printed["weights"] == written["weights"] and printed["nfev"] == written["nfev"]
    assert set(printed) == set(written)


def test_the_missing_log_is_said_before_the_missing_out() -> None:
    proc = lattune("--batch", "nonexist.mcap")
    assert proc.returncode == 2
    assert proc.stderr.strip() == "lattune-tui: nonexist.mcap: no such log"


def test_tuner_with_evaluate_is_refused_not_ignored(tmp_path) -> None:
    weights = tmp_path / "w.yaml"
    weights.write_text("lateral_planner:\n  ros__parameters:\n    w_d: 1.0\n")
    proc = lattune("--batch", str(SAMPLES / "planted.mcap"), "--evaluate", str(weights),
                   "--tuner", "de")  # fmt: skip
    assert proc.returncode == 2
    assert "--tuner has no use" in proc.stderr


@pytest.mark.parametrize("method", ["de", "cmaes"])
def test_a_global_budget_is_one_for_the_whole_tuning_and_the_gaps_are_said(
    tmp_path, method
) -> None:
    """The budget counts every run, the polish's included; the progress is the budget spent;
    after the last iteration stderr says what follows (explaining, scoring validation)."""
    config = tmp_path / "c.toml"
    config.write_text(f"[tuners.{method}]\nmax_evaluations = 150\n")
    out = tmp_path / "w.json"
    proc = lattune(
        "--batch", str(SAMPLES / "planted.mcap"), "--validate", str(SAMPLES / "test_track.mcap"),
        "--tuner", method, "--config", str(config), "--backend", fastest_backend(),
        "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["nfev"] <= 150 and "polish" in doc["message"]
    lines = proc.stderr.splitlines()
    progress = [line for line in lines if line.startswith("iteration ")]
    assert progress and all(line.endswith("%") for line in progress), progress
    said = [lines.index(line) for line in lines if "explaining the result" in line]
    scoring = [lines.index(line) for line in lines if "scoring the 1 validation drive" in line]
    assert said and scoring and lines.index(progress[-1]) < said[0] < scoring[0]

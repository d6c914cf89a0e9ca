"""The ``--batch`` contract: output keys, exit codes, no FILE on bad input, Ctrl-C."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from lattune_core.components.paper_mpc.settings import P_MAX, P_MIN, WEIGHT_NAMES
from lattune_core.io import file_sha256

from cli_process import lattune
from conftest import SAMPLES, fastest_backend

KEYS = {
    "weights", "initial_weights", "cost_initial", "cost_final", "deviations", "tuner",
    "iterations", "evaluations", "interrupted", "log", "config", "version",
}  # fmt: skip


@pytest.fixture(scope="module")
def batch_json(tmp_path_factory: pytest.TempPathFactory, test_track_path: Path):
    out = tmp_path_factory.mktemp("batch") / "result.json"
    proc = lattune(
        "--batch", str(test_track_path), "--tuner", "gd", "--out", str(out),
        "--max-iter", "2", "--backend", fastest_backend(),
    )  # fmt: skip
    return proc, out


def test_batch_writes_the_documented_json(batch_json, test_track_path: Path) -> None:
    proc, out = batch_json
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert set(doc) >= KEYS
    for key in ("weights", "initial_weights"):
        assert list(doc[key]) == list(WEIGHT_NAMES)
    for i, name in enumerate(WEIGHT_NAMES):
        assert P_MIN[i] <= doc["weights"][name] <= P_MAX[i]
    assert doc["cost_final"] < doc["cost_initial"]
    for part in ("initial", "final"):
        assert set(doc["deviations"][part]) == {"d", "theta", "kappa"}
    total = sum(doc["deviations"]["final"].values())
    assert total == pytest.approx(doc["cost_final"], rel=1e-6)
    assert doc["tuner"] == "gd" and doc["iterations"] == 2 and doc["interrupted"] is False
    assert doc["evaluations"] > doc["iterations"]
    assert doc["log"]["sha256"] == file_sha256(test_track_path)
    assert doc["log"]["samples"] > 100 and doc["log"]["duration_s"] > 10
    config = doc["config"]
    assert config["planner"]["horizon"] == 20 and config["planner"]["ts"] == 0.3
    assert config["tuner_options"]["learning_rate"] == 0.002
    assert isinstance(doc["version"], str) and doc["version"]


def test_batch_prints_the_paper_tables_and_plain_progress(batch_json) -> None:
    proc, _ = batch_json
    for label in ("w_d", "w_u", "Σ Δd²", "Σ Δθ²", "Σ Δκ²", "cost J"):
        assert label in proc.stdout
    assert "iteration 1" in proc.stderr and "best" in proc.stderr
    assert "\x1b[" not in proc.stderr  # not a terminal: plain lines, no escape codes


def test_hold_none_tunes_all_five_weights_as_in_the_paper(tmp_path: Path, test_track_path: Path):
    out = tmp_path / "r.json"
    proc = lattune(
        "--batch", str(test_track_path), "--tuner", "lm", "--out", str(out), "--max-iter", "2",
        "--hold", "none",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["config"]["held"] == []
    assert doc["weights"]["w_u"] != doc["initial_weights"]["w_u"]


def test_by_default_w_u_holds_the_scale(batch_json) -> None:
    _, out = batch_json
    doc = json.loads(out.read_text())
    assert doc["config"]["held"] == ["w_u"]
    assert doc["weights"]["w_u"] == doc["initial_weights"]["w_u"]
    ident = doc["details"]["identifiability"]
    assert ident["scale_direction_alignment"] > 0.999  # the undetermined direction: scale
    assert set(ident["std_error"]) == {"w_d", "w_theta", "w_kappa", "w_kappa_dot"}


def test_yaml_is_a_ros2_parameter_file(tmp_path: Path, test_track_path: Path) -> None:
    out = tmp_path / "weights.yaml"
    proc = lattune(
        "--batch", str(test_track_path), "--tuner", "gd", "--out", str(out),
        "--max-iter", "1", "--backend", fastest_backend(),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    params = yaml.safe_load(out.read_text())
    (node,) = params.values()
    assert list(node["ros__parameters"]) == list(WEIGHT_NAMES)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--batch", "missing.mcap"], "missing.mcap"),
        (["--batch", "{log}", "--tuner", "nope"], "unknown tuner"),
        (["--batch", "{log}", "--config", "{bad_config}"], "w_d"),
        (["--batch", "{log}", "--config", "{missing}"], "cannot read config"),
        (["--batch", "{log}", "--backend", "gpu"], "unknown backend"),
        (["--batch", "{log}", "--hold", "w_x"], "--hold w_x"),
        (["--batch", "{log}", "--hold", "w_u", "--hold", "none"], "--hold none"),
        (["--batch", "{log}", "--max-iter", "zero"], "max-iter"),
        (["--batch", "{log}", "--max-iter", "-5"], "--max-iter must be at least 1"),
        (["--batch", "--tuner", "lm"], "--batch needs the drive log"),
        (["--batch", "{bad_log}"], "not a valid MCAP file"),
        (["--batch", "{manifest}"], "gone.mcap, which does not exist"),
        (["--batch", "{log}", "--validate", "{log}"], "both for training and for validation"),
        (["--batch", "{log}", "--folds", "2"], "only 1 group"),
        (["--batch", "{log}", "--evaluate", "{few_weights}"], "missing weight(s) w_theta"),
        (["--batch", "{log}", "--evaluate", "{inf_weights}"], "w_d = inf is not a finite"),
        (["--batch", "{log}", "--config", "{words_for_bounds}"], "planner.x_min[0]"),
        (["--batch", "{log}", "--config", "{float_horizon}"], "planner.horizon must be an int"),
        (["--batch", "{log}", "--config", "{held_and_fixed}"], "not both"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_no_file(
    tmp_path: Path, test_track_path: Path, args: list[str], message: str
) -> None:
    bad_config = tmp_path / "bad.toml"
    bad_config.write_text("[weights.lower]\nw_d = 10.0\n")  # above the start value 3.443
    bad_log = tmp_path / "other.mcap"
    bad_log.write_bytes((Path(__file__).parent / "test_cli.py").read_bytes())
    out = tmp_path / "result.json"
    manifest = tmp_path / "campaign.toml"
    manifest.write_text(f'[[drive]]\npath = "{test_track_path}"\n[[drive]]\npath = "gone.mcap"\n')
    few = tmp_path / "few.json"
    few.write_text('{"weights": {"w_d": 1.0}}')
    inf = tmp_path / "inf.yaml"
    inf.write_text("n:\n  ros__parameters:\n" + "".join(f"    {w}: .inf\n" for w in WEIGHT_NAMES))
    values = {
        "log": str(test_track_path),
        "bad_config": str(bad_config),
        "missing": str(tmp_path / "nope.toml"),
        "bad_log": str(bad_log),
        "manifest": str(manifest),
        "few_weights": str(few),
        "inf_weights": str(inf),
    }
    for name, text in BAD_CONFIGS.items():
        (tmp_path / f"{name}.toml").write_text(text)
        values[name] = str(tmp_path / f"{name}.toml")
    proc = lattune(*[a.format(**values) for a in args], "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert not out.exists()


BAD_CONFIGS = {
    "words_for_bounds": '[planner]\nx_min = ["a", -1000.0, -0.04, -0.15]\n',
    "float_horizon": "[planner]\nhorizon = 20.0\n",
    "held_and_fixed": 'held = ["w_u"]\nfixed = ["w_u"]\n',
}


def test_batch_explains_the_weights_and_the_yaml_says_where_they_come_from(
    tmp_path: Path, planted_path: Path
) -> None:
    config = tmp_path / "narrow.toml"
    config.write_text("[weights.lower]\nw_d = 1e-5\n")  # above the planted w_d (2.2e-6)
    out = tmp_path / "weights.yaml"
    proc = lattune(
        "--batch", str(planted_path), "--tuner", "lm", "--config", str(config), "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    after_tables = proc.stdout[proc.stdout.index("cost J") :]
    assert "warning: w_d = 1e-05 is on its lower bound (1e-05)" in after_tables
    assert "matters most" in after_tables and "fits within 1 % of the cost" in after_tables
    text = out.read_text()
    assert f"# log: {planted_path} (sha256 {file_sha256(planted_path)})" in text
    assert "# warning: w_d = 1e-05 is on its lower bound" in text
    (node,) = yaml.safe_load(text).values()
    assert list(node["ros__parameters"]) == list(WEIGHT_NAMES)


def test_existing_output_is_refused_without_force(tmp_path: Path, test_track_path: Path) -> None:
    out = tmp_path / "result.json"
    out.write_text("keep me")
    proc = lattune("--batch", str(test_track_path), "--out", str(out), "--max-iter", "1")
    assert proc.returncode == 2 and "--force" in proc.stderr
    assert out.read_text() == "keep me"


def test_ctrl_c_writes_the_best_weights_and_exits_130(
    tmp_path: Path, test_track_path: Path
) -> None:
    out = tmp_path / "result.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "lattune_tui", "--batch", str(test_track_path), "--tuner", "gd",
         "--out", str(out), "--backend", fastest_backend()],
        stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert proc.stderr is not None
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if line.startswith("iteration"):
            break
        assert line or proc.poll() is None, "batch ended before its first iteration"
    proc.send_signal(signal.SIGINT)
    _, rest = proc.communicate(timeout=240)
    assert proc.returncode == 130, rest
    doc = json.loads(out.read_text())
    assert doc["interrupted"] is True
    assert doc["cost_final"] <= doc["cost_initial"]
    assert doc["iterations"] >= 1


@pytest.mark.skipif(os.name != "posix", reason="signals")
def test_second_ctrl_c_exits_at_once(tmp_path: Path, test_track_path: Path) -> None:
    out = tmp_path / "result.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "lattune_tui", "--batch", str(test_track_path), "--tuner", "ukf",
         "--out", str(out), "--backend", "casadi"],
        stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert proc.stderr is not None
    while not proc.stderr.readline().startswith("tuning"):
        assert proc.poll() is None
    # Both arrive during the initial closed-loop run (about a second with CasADi), which a
    # first Ctrl-C lets finish; the second, sent once the first is acknowledged, must not
    # wait for it: exit at once, no file.
    proc.send_signal(signal.SIGINT)
    while not proc.stderr.readline().startswith("interrupted: stopping"):
        assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=20) == 130
    assert not out.exists()


def test_a_foreign_mcap_file_is_not_a_drive_log(tmp_path: Path, shared_data: Path) -> None:
    out = tmp_path / "result.json"
    proc = lattune("--batch", str(shared_data / "rosbag2-mcap" / "talker.mcap"), "--out", str(out))
    assert proc.returncode == 2
    assert "no pose topic" in proc.stderr and len(proc.stderr.splitlines()) == 1
    assert not out.exists()
    proc = lattune(
        "--batch",
        str(
            shared_data
            / "mcap-conformance"
            / "OneMessage"
            / "OneMessage-ch-chx-mx-pad-rch-rsh-st-sum.mcap"
        ),
        "--out",
        str(out),
    )
    assert proc.returncode == 2
    assert "not a lattune drive log" in proc.stderr and len(proc.stderr.splitlines()) == 1


def test_a_truncated_log_is_tuned_on_what_was_recovered(tmp_path: Path, bad_logs: Path) -> None:
    out = tmp_path / "r.json"
    proc = lattune(
        "--batch", str(bad_logs / "truncated.mcap"), "--out", str(out), "--max-iter", "1"
    )
    assert proc.returncode == 0, proc.stderr
    assert "recovered 70 complete samples" in proc.stderr
    doc = json.loads(out.read_text())
    assert doc["log"]["samples"] == 70
    assert any("truncated at byte" in note for note in doc["log"]["notes"])


def test_a_log_damaged_mid_file_needs_use_intact(tmp_path: Path, bad_logs: Path) -> None:
    out = tmp_path / "r.json"
    log = str(bad_logs / "crc_mismatch.mcap")
    proc = lattune("--batch", log, "--out", str(out), "--max-iter", "1")
    assert proc.returncode == 2 and "t = 3.200…4.720 s" in proc.stderr
    assert "--use-intact" in proc.stderr and not out.exists()
    proc = lattune("--batch", log, "--out", str(out), "--max-iter", "1", "--use-intact")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out.read_text())["log"]["segments"] == 2


def test_a_gap_splits_the_drive_into_segments_tuned_together(tmp_path: Path, bad_logs: Path):
    # A long path, as in CI checkouts: piped messages must stay one line each.
    deep = tmp_path / ("a_rather_long_directory_name_" * 3)
    deep.mkdir()
    log = deep / "gap.mcap"
    shutil.copyfile(bad_logs / "gap.mcap", log)
    out = tmp_path / "r.json"
    proc = lattune("--batch", str(log), "--out", str(out), "--max-iter", "1")
    assert proc.returncode == 0, proc.stderr
    tuning = [line for line in proc.stderr.splitlines() if line.startswith("tuning ")]
    assert len(tuning) == 1 and tuning[0].endswith(" in 2 segments) with gd on the fast backend")
    doc = json.loads(out.read_text())
    assert doc["log"]["segments"] == 2 and doc["evaluations"] % 2 == 0


@pytest.mark.parametrize(
    "args",
    [
        ("--version",),
        ("--batch", "/nonexistent/drive.mcap", "--out", "never.json"),
        ("--batch", str(SAMPLES / "planted.mcap"), "--tuner", "no-such-tuner"),
    ],
    ids=["version", "missing-log", "unknown-tuner"],
)
def test_a_forked_command_is_the_command_run_from_a_shell(args: tuple[str, ...]) -> None:
    """The suite's commands run forked from a preloaded server (cli_process): the same
    output, errors and exit status as the command started afresh."""
    forked = lattune(*args)
    shell = subprocess.run(
        [sys.executable, "-m", "lattune_tui", *args],
        capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert (forked.returncode, forked.stdout, forked.stderr) == (
        shell.returncode,
        shell.stdout,
        shell.stderr,
    )

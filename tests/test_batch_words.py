"""What --batch says and how: prose wrapped at 80 columns without cutting a number, a live
progress line on a terminal and plain lines in a pipe, a folder's manifest honoured and
said, "1 iteration", the reason for a missing diagnosis, --params choosing a component."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import itertools
import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from rich.console import Console

from lattune_core.campaign import cost_channels, expand_logs
from lattune_core.components.paper_mpc.settings import P0, WEIGHT_NAMES
from lattune_core.config import TuningConfig
from lattune_core.export import log_line, log_provenance, write_result
from lattune_core.io import file_sha256, load, write_drive_log
from lattune_core.tuning import IterationInfo
from lattune_tui.batch import _print_tables, _Progress, wrap_prose
from lattune_tui.cli import _config
from lattune_tui.exits import BatchError

from cli_process import lattune
from conftest import SAMPLES

AUTOWARE_PARAMS = SAMPLES / "autoware" / "lateral_controller_defaults.param.yaml"
DIGIT_CUT = re.compile(r"[\d.]$")  # a line that ends inside a number …
DIGIT_START = re.compile(r"^\s*[\d.%]")  # … when the next one goes on with it


def terminal(width: int = 80) -> tuple[Console, io.StringIO]:
    out = io.StringIO()
    return Console(file=out, width=width, force_terminal=True, color_system=None), out


def test_the_prose_wraps_at_word_boundaries_and_never_inside_a_number(
    test_track, test_track_lm
) -> None:
    result = test_track_lm
    sections = {
        "cost_channels": cost_channels(result, [test_track], TuningConfig().simulation().channels)
    }
    console, out = terminal(80)
    _print_tables(console, result, [{}], sections, [], False)
    lines = out.getvalue().splitlines()
    assert max(len(line) for line in lines) <= 80
    for before, after in itertools.pairwise(lines):
        assert not (DIGIT_CUT.search(before) and DIGIT_START.search(after)), (before, after)
    text = " ".join(line.strip() for line in lines)
    for sentence in result.diagnosis.explanations:  # each said whole, only reflowed
        assert sentence in text
    (most,) = [e for e in result.diagnosis.explanations if "matters most" in e]
    assert len(most) > 80  # the sentence that was cut at "(w_kappa 2." / "4 %"


def test_wrapping_keeps_a_number_with_its_percent_sign() -> None:
    lines = wrap_prose("w_d matters most: changing it raises the cost by 25 % (w_kappa 2.4 %)", 44)
    assert lines == ["w_d matters most: changing it raises the", "  cost by 25 % (w_kappa 2.4 %)"]


def test_piped_the_prose_stays_whole_lines(test_track, test_track_lm) -> None:
    result = test_track_lm
    sections = {
        "cost_channels": cost_channels(result, [test_track], TuningConfig().simulation().channels)
    }
    out = io.StringIO()
    _print_tables(Console(file=out, width=80), result, [{}], sections, [], False)
    for sentence in result.diagnosis.explanations:
        assert sentence in out.getvalue().splitlines()


def info(i: int) -> IterationInfo:
    w = np.ones(5)
    return IterationInfo(i, 10.0 - i, w, 10.0 - i, w, 3 * i, 0.1 * i)


def test_progress_is_one_live_line_on_a_terminal_and_plain_lines_in_a_pipe() -> None:
    console, out = terminal(80)
    with _Progress(console) as progress:
        for i in range(1, 4):
            progress(info(i))
    shown = out.getvalue()
    assert shown.startswith("\x1b[?25l")  # rich's live display (the cursor hidden meanwhile)
    assert [line for line in shown.splitlines() if "iteration" in line] == [
        "\x1b[?25literation 3  cost 7  best 7  evaluations 9  0.3 s"
    ]  # one line, redrawn: only the last state was drawn
    assert shown.endswith("\x1b[1A\x1b[2K")  # and erased once the run is over
    piped = io.StringIO()
    with _Progress(Console(file=piped), interval_s=0.0) as progress:
        for i in range(1, 4):
            progress(info(i))
    assert piped.getvalue().splitlines()[0].startswith("iteration 1  cost 9  best 9  evaluations 3")
    assert len(piped.getvalue().splitlines()) == 3 and "\x1b" not in piped.getvalue()


def test_a_folders_manifest_is_read_in_its_place_by_batch_and_said(
    tmp_path: Path, test_track, planted
) -> None:
    folder = tmp_path / "campaign"
    folder.mkdir()
    write_drive_log(folder / "a.mcap", planted)
    write_drive_log(folder / "b.mcap", planted)
    (folder / "manifest.toml").write_text(
        '[[drive]]\npath = "a.mcap"\ngroup = "day1"\n\n'
        '[[drive]]\npath = "b.mcap"\ngroup = "day2"\nrole = "validation"\n'
    )
    assert [e.path.name for e in expand_logs([folder])] == ["a.mcap", "b.mcap"]  # the app's d
    weights = tmp_path / "w.json"
    weights.write_text(json.dumps({"weights": dict(zip(WEIGHT_NAMES, P0.tolist(), strict=True))}))
    proc = lattune("--batch", str(folder), "--evaluate", str(weights), "--format", "json")
    assert proc.returncode == 0, proc.stderr
    assert f"note: {folder}: its manifest.toml names the drives" in proc.stderr
    drives = json.loads(proc.stdout)["evaluate"]["drives"]
    assert [(Path(d["path"]).name, d["group"], d["role"]) for d in drives] == [
        ("a.mcap", "day1", "train"),
        ("b.mcap", "day2", "validation"),
    ]


def test_one_iteration_is_said_in_the_singular(tmp_path: Path, test_track, test_track_lm) -> None:
    result = dataclasses.replace(test_track_lm, nit=1)
    path = write_result(tmp_path / "r.yaml", result, [test_track], TuningConfig())
    header = path.read_text().splitlines()
    (line,) = [h for h in header if h.startswith("# cost J:")]
    assert line.endswith(", 1 iteration")
    assert yaml.safe_load(path.read_text())  # still a ROS 2 parameter file


def test_a_missing_diagnosis_says_why(test_track, test_track_lm) -> None:
    failed = dataclasses.replace(
        test_track_lm, diagnosis=None, extra={"diagnosis_failed": "RuntimeError: singular"}
    )
    assert failed.no_diagnosis == "The diagnosis could not be made: RuntimeError: singular."
    assert test_track_lm.no_diagnosis is None
    sections = {
        "cost_channels": cost_channels(failed, [test_track], TuningConfig().simulation().channels)
    }
    out = io.StringIO()
    _print_tables(Console(file=out, width=80), failed, [{}], sections, [], False)
    assert out.getvalue().splitlines()[-1] == failed.no_diagnosis


def test_params_of_another_component_is_said_or_refused(tmp_path: Path, test_track_path) -> None:
    """On a lattune-layout log --params chooses autoware_mpc: a warning line says so, on
    the component's own kind of drive nothing does."""
    out = tmp_path / "r.json"
    proc = lattune(
        "--batch", str(test_track_path), "--params", str(AUTOWARE_PARAMS),
        "--evaluate", str(AUTOWARE_PARAMS), "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (
        f"lattune-tui: warning: --params {AUTOWARE_PARAMS} is autoware_mpc's parameter file, "
        "so autoware_mpc is tuned, but the drive is in lattune's own layout, paper_mpc's kind: "
        "--component paper_mpc tunes paper_mpc"
    ) in proc.stderr.splitlines()
    # on an Autoware bag the file's component is the drive's own: nothing to say
    proc = lattune(
        "--batch", str(SAMPLES / "autoware_mpc"), "--params", str(AUTOWARE_PARAMS),
        "--evaluate", str(AUTOWARE_PARAMS), "--out", str(out), "--force",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "warning: --params" not in proc.stderr
    with pytest.raises(
        BatchError, match="autoware_mpc's parameter file, which --component paper_mpc"
    ):
        _config(None, None, None, None, None, {}, None, "paper_mpc", AUTOWARE_PARAMS)
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        _config(None, None, None, None, None, {}, None, "autoware_mpc", AUTOWARE_PARAMS)
    assert not [w for w in said if "parameter file: tuning" in str(w.message)]  # asked for


def test_a_folders_sha256_is_documented_and_each_file_listed() -> None:
    """A rosbag2 folder's sha256 matches none of its files: what it is of is in the result."""
    folder = SAMPLES / "nav2_twin"
    (drive,) = load(folder)
    entry = log_provenance([drive])
    files = {"nav2_twin.mcap": file_sha256(folder / "nav2_twin.mcap")}
    assert entry["files_sha256"] == files
    lines = "".join(f"{name}:{sha}\n" for name, sha in files.items())
    assert entry["sha256"] == hashlib.sha256(lines.encode()).hexdigest()
    assert "import_files_sha256" not in entry["import"]
    assert log_line(entry) == (
        f"log: {folder} (folder sha256 {entry['sha256']}, the sha256 of its files' lines "
        f"'NAME:SHA256', in metadata.yaml's order: nav2_twin.mcap {files['nav2_twin.mcap']})"
    )

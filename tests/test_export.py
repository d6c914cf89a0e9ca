"""Export is atomic: never half a file, never over an existing one unless forced, and a
failed write (unwritable directory, full disk) says so and leaves the earlier file intact."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from lattune_core import TuningProblem, tune
from lattune_core.atomic import atomic_write
from lattune_core.config import TuningConfig
from lattune_core.export import ExportError, write_result
from lattune_core.io import file_sha256, load_drive_segments


@pytest.fixture(scope="module")
def result(planted):
    return tune(TuningProblem(planted), "lm", max_iter=1)


def test_json_and_yaml_hold_the_tuned_weights(tmp_path: Path, result, planted) -> None:
    doc_path = write_result(tmp_path / "r.json", result, [planted], TuningConfig())
    doc = json.loads(doc_path.read_text())
    assert list(doc["weights"].values()) == pytest.approx(result.weights.tolist())
    params = yaml.safe_load(
        write_result(tmp_path / "r.yaml", result, [planted], TuningConfig()).read_text()
    )
    assert list(params["lateral_planner"]["ros__parameters"].values()) == pytest.approx(
        result.weights.tolist()
    )


def test_existing_file_is_kept_unless_forced(tmp_path: Path, result, planted) -> None:
    out = tmp_path / "r.json"
    out.write_text("earlier")
    with pytest.raises(ExportError, match="exists already"):
        write_result(out, result, [planted], TuningConfig())
    assert out.read_text() == "earlier"
    write_result(out, result, [planted], TuningConfig(), force=True)
    assert json.loads(out.read_text())["tuner"] == "lm"


def test_unwritable_path_is_reported(tmp_path: Path, result, planted) -> None:
    # a path below a regular file cannot be written, not even by root
    (tmp_path / "file").write_text("")
    with pytest.raises(ExportError, match="cannot write"):
        write_result(tmp_path / "file" / "r.json", result, [planted], TuningConfig())


def test_missing_directory_is_reported(tmp_path: Path, result, planted) -> None:
    with pytest.raises(ExportError, match="cannot write"):
        write_result(tmp_path / "no" / "r.json", result, [planted], TuningConfig())


def test_full_disk_leaves_the_earlier_file_and_no_temporary(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    out.write_text("earlier")

    def fill_the_disk(stream) -> None:
        stream.write(b"half a fi")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(OSError, match="No space left"):
        atomic_write(out, fill_the_disk)
    assert out.read_text() == "earlier"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_non_finite_weights_are_never_exported(tmp_path: Path, result, planted) -> None:
    import dataclasses

    bad = dataclasses.replace(result, weights=np.array([np.nan, 1.0, 1.0, 1.0, 1e-6]))
    for name in ("r.json", "r.yaml"):
        with pytest.raises(ExportError, match="non-finite"):
            write_result(tmp_path / name, bad, [planted], TuningConfig())
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("name", ["good.mcap", "truncated.mcap", "crc_mismatch.mcap", "gap.mcap"])
def test_the_drive_carries_the_hash_of_the_bytes_loaded(bad_logs: Path, name: str) -> None:
    drives = load_drive_segments(bad_logs / name, use_intact=True)
    assert {d.sha256 for d in drives} == {file_sha256(bad_logs / name)}


def test_the_result_names_the_log_as_loaded_not_as_it_is_at_export(
    tmp_path: Path, planted_path: Path, result
) -> None:
    log = tmp_path / "drive.mcap"
    log.write_bytes(planted_path.read_bytes())
    (drive,) = load_drive_segments(log)
    loaded = file_sha256(log)
    log.write_bytes(b"changed after loading")
    doc = json.loads(write_result(tmp_path / "r.json", result, [drive], TuningConfig()).read_text())
    assert doc["log"]["sha256"] == loaded != file_sha256(log)

"""The committed sample logs are exactly what the generator makes, and they load."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lattune_bench.samples import PLANTED_WEIGHTS, SAMPLE_LOGS, write_sample_logs
from lattune_core.components.paper_mpc.settings import WEIGHT_NAMES
from lattune_core.io import load_drive_log

COMMITTED = Path(__file__).resolve().parents[1] / "sample_logs"


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sample_logs")
    write_sample_logs(out)
    return out


@pytest.mark.parametrize("name", sorted(SAMPLE_LOGS))
def test_regenerated_bytes_match_committed(regenerated: Path, name: str) -> None:
    assert (regenerated / name).read_bytes() == (COMMITTED / name).read_bytes(), (
        f"sample_logs/{name} is stale: run scripts/make_sample_logs.py"
    )


@pytest.mark.parametrize("name", sorted(SAMPLE_LOGS))
def test_committed_log_loads(name: str) -> None:
    drive = load_drive_log(COMMITTED / name)
    assert drive.n_samples > 400
    assert drive.metadata["generator"] == "lattune_bench.samples"


def test_planted_weights_are_in_the_metadata() -> None:
    metadata = load_drive_log(COMMITTED / "planted.mcap").metadata
    stored = [float(metadata[f"planted_{name}"]) for name in WEIGHT_NAMES]
    np.testing.assert_array_equal(stored, PLANTED_WEIGHTS)

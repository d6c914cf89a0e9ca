"""The Apollo example record: a real cyber record that imports, and whose drive Apollo's LQR
at the planted conf re-simulates to within the record's sensor noise.

``sample_logs/apollo_lqr.record`` is made by ``scripts/make_apollo_sample.py``
(:mod:`lattune_core.components.apollo_lqr.sample_record`); the tests read the committed file
as a user's record is read, through the loader. The component is found by its entry
point, as any plugin.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lattune_core import components
from lattune_core.components.apollo_lqr import sample_record, tuned
from lattune_core.components.apollo_lqr.loop import reference_run
from lattune_core.components.apollo_lqr.sample_record import NOISE, planted_settings
from lattune_core.components.apollo_lqr.settings import LqrSettings
from lattune_core.io.apollo.channels import is_cyber_record
from lattune_core.io.import_settings import ImportSettings
from lattune_core.io.load import load
from lattune_core.problem import TuningProblem
from lattune_core.tuning import tune

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs" / sample_record.SAMPLE_NAME


@pytest.fixture(scope="module")
def drive():
    drives = load(SAMPLE, settings=ImportSettings(rate_hz=100.0))
    assert len(drives) == 1  # no gap, standstill, reverse or manual stretch to cut
    return drives[0]


def _residual_rms(drive, settings: LqrSettings) -> np.ndarray:
    """RMS of re-simulated minus recorded [d, θ, κ, steering %]."""
    simulated = reference_run(drive, settings)
    recorded = np.column_stack([drive.d, drive.theta, drive.kappa, drive.steer])
    return np.sqrt(np.mean((simulated - recorded) ** 2, axis=0))


def test_the_sample_is_a_small_record_across_the_schedulers_speeds(drive) -> None:
    assert is_cyber_record(SAMPLE)
    assert SAMPLE.stat().st_size < 1_000_000
    knots = [speed for speed, _ in sample_record.PLANTED_LAT_ERR]
    assert knots == [speed for speed, _ in sample_record.PLANTED_HEADING_ERR]
    assert drive.v.min() <= knots[0] and drive.v.max() >= knots[-1]
    for speed in knots:  # the drive dwells at each knot's speed, not only passes it
        assert np.count_nonzero(np.abs(drive.v - speed) < 0.5) * np.median(drive.dt) > 1.5
    assert drive.metadata["steer_unit"] == "percent"
    assert drive.duration_s == pytest.approx(sample_record.DURATION_S, abs=0.05)


@pytest.mark.slow
def test_the_planted_conf_reproduces_the_record_to_within_its_noise(drive) -> None:
    """Re-simulated along the imported drive, the planted conf leaves the noise and not more:
    d's rms is the localization's σ (the position noise, across the path), the steering's
    the chassis' σ; the shipped conf, on the same drive, misses by more than the noise."""
    within = np.array([1.3 * NOISE.position, 1.5 * NOISE.steering])  # d (m), steering (%)
    planted = _residual_rms(drive, planted_settings())[[0, 3]]
    assert np.all(planted < within)
    shipped = _residual_rms(drive, LqrSettings())[[0, 3]]
    assert np.all(shipped > 1.5 * within)


@pytest.fixture
def registered() -> None:
    """The component, found by its entry point as any plugin is."""
    assert components.installed("apollo_lqr")


def test_tuning_from_the_shipped_conf_reaches_the_planted_cost(drive, registered) -> None:
    """lm from Apollo's shipped conf, the default free set (matrix_q[0], matrix_q[2], the
    ratios of every knot but the first): within 5 % of the planted conf's cost, in fewer
    closed-loop runs than the 300 simulations of Apollo's Bayesian-optimisation service."""
    problem = TuningProblem(drives=(drive,), component="apollo_lqr", backend="fast")
    planted = tuned.values_of(planted_settings())
    [at_planted] = problem.evaluate(np.array([planted[name] for name in problem.names]))
    result = tune(problem, "lm", explain=False)
    assert result.cost_initial > 3 * at_planted.cost  # the shipped conf is far from it
    assert result.cost_final <= 1.05 * at_planted.cost
    assert result.nfev < 300
    found = dict(zip(problem.names, result.weights, strict=True))
    for name in ("matrix_q_0", *tuned.LAT_RATIO[1:]):  # what this drive determines well
        assert found[name] == pytest.approx(planted[name], rel=0.05)

"""Cost channels: a scale per channel, given or the recording's noise, and each one's share of J."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lattune_bench.samples import PLANTED_NOISE
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc import CHANNELS
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.config import config_from_dict
from lattune_core.cost import CostScales, channel_shares, recording_noise, with_cost_scales
from lattune_core.errors import ConfigError
from lattune_core.evaluate.evaluator import GRADIENT, SerialEvaluator

from cli_process import lattune
from conftest import fastest_backend

SETTINGS = PlannerSettings()


def run(drive, weights=P0):
    return closed_loop(drive, SETTINGS, weights, backend=fastest_backend())


def test_the_papers_cost_is_one_channel_and_noise_scales_balance_it(test_track) -> None:
    paper = channel_shares([(run(test_track).states, test_track)], CHANNELS)
    assert paper["d"] > 0.99 and paper["kappa"] < 1e-3  # the paper's J: Δd² alone
    (scaled,) = with_cost_scales([test_track], CostScales(scale="noise"), CHANNELS)
    shares = channel_shares([(run(scaled).states, scaled)], CHANNELS)
    assert sum(shares.values()) == pytest.approx(1.0)
    assert shares["kappa"] > 0.05 and shares["theta"] > 0.05  # every channel counts now
    assert run(scaled).cost == pytest.approx(sum(
        part / scale**2
        for part, scale in zip(run(test_track).deviations.values(), scaled.cost_scale, strict=False)
    ), rel=1e-9)  # fmt: skip


def test_the_noise_estimate_finds_the_planted_white_noise(planted) -> None:
    estimated = recording_noise(planted)
    np.testing.assert_allclose(estimated, PLANTED_NOISE.white, rtol=0.2)


def test_given_scales_and_the_gradient_agree(planted) -> None:
    (scaled,) = with_cost_scales(
        [planted], CostScales(scales={"d": 0.01, "theta": 0.001, "kappa": 1e-4}), CHANNELS
    )
    assert scaled.cost_scale == (0.01, 0.001, 1e-4, 1.0)
    evaluator = SerialEvaluator()
    evaluator.prepare([scaled], SETTINGS, fastest_backend())
    if not evaluator.has_sensitivities:
        pytest.skip("no sensitivities on this backend")
    gradient = evaluator.evaluate(P0, want=GRADIENT)[0].gradient
    step = 1e-4 * P0[0]
    up, down = P0.copy(), P0.copy()
    up[0] += step
    down[0] -= step
    central = (run(scaled, up).cost - run(scaled, down).cost) / (2 * step)
    assert gradient[0] == pytest.approx(central, rel=1e-4)
    assert run(scaled).cost != pytest.approx(run(planted).cost, rel=0.1)


def test_the_cost_table_of_the_config() -> None:
    config = config_from_dict({"cost": {"scale": "noise", "kappa_dot": 0.5}})
    assert config.cost == CostScales(scale="noise", scales={"kappa_dot": 0.5})
    again = config_from_dict(config.to_dict()).cost  # every channel's scale written out
    assert again.to_table(CHANNELS) == config.cost.to_table(CHANNELS)
    with pytest.raises(ConfigError, match="d must be a positive number"):
        config_from_dict({"cost": {"d": -1.0}})
    with pytest.raises(ConfigError, match="scale"):
        config_from_dict({"cost": {"scale": "loud"}})


def test_batch_reports_each_channels_share(planted_path: Path, tmp_path: Path) -> None:
    config = tmp_path / "noise.toml"
    config.write_text('[cost]\nscale = "noise"\n')
    out = tmp_path / "result.json"
    proc = lattune(
        "--batch", planted_path, "--tuner", "gd", "--max-iter", "1", "--config", config,
        "--out", out, "--backend", fastest_backend(),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "share of J (start → tuned): d " in proc.stdout
    channels = json.loads(out.read_text())["cost_channels"]
    assert set(channels) == {"scales", "share_initial", "share_final"}
    np.testing.assert_allclose(channels["scales"][0][:3], PLANTED_NOISE.white, rtol=0.2)
    assert sum(channels["share_final"].values()) == pytest.approx(1.0)

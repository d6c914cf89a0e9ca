"""Campaign weights: J = Σ wᵢ Jᵢ from a manifest's weight column, repeats that count again,
and drives counted by their duration instead of their samples."""

from __future__ import annotations

from pathlib import Path

import pytest

from lattune_core.campaign import costed, expand_logs, load_campaign
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc import CHANNELS
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.cost import CostScales
from lattune_core.errors import ConfigError
from lattune_core.io import drive_from_arrays, load, write_drive_log

from conftest import fastest_backend


def cost(drive) -> float:
    return closed_loop(drive, PlannerSettings(), P0, backend=fastest_backend()).cost


def campaign_cost(manifest: Path, weighting: str = "samples") -> float:
    drives = load_campaign(expand_logs([manifest]), load)
    return sum(cost(d.drive) for d in costed(drives, CostScales(weighting=weighting), CHANNELS))


def every(drive, k: int):
    """Every ``k``-th sample of ``drive``: the same drive at a ``k`` times lower rate."""
    step = slice(None, None, k)
    return drive_from_arrays(
        drive.t[step], drive.s[step], drive.v[step], drive.d[step], drive.theta[step],
        drive.kappa[step], drive.references[0],
    )  # fmt: skip


def test_a_weight_counts_a_drive_as_often_as_listing_it(tmp_path: Path, planted_path) -> None:
    (tmp_path / "a.mcap").write_bytes(planted_path.read_bytes())
    single = cost(load(planted_path)[0])
    weights = tmp_path / "weights.csv"
    weights.write_text("path,weight\na.mcap,2.5\n")
    twice = tmp_path / "twice.toml"
    twice.write_text('[[drive]]\npath = "a.mcap"\n[[drive]]\npath = "a.mcap"\n')
    assert [d.weight for d in load_campaign(expand_logs([weights]), load)] == [2.5]
    assert len(load_campaign(expand_logs([twice]), load)) == 2  # repeats are kept
    assert campaign_cost(weights) == pytest.approx(2.5 * single, rel=1e-12)
    assert campaign_cost(twice) == pytest.approx(2 * single, rel=1e-12)
    bad = tmp_path / "bad.csv"
    bad.write_text("path,weight\na.mcap,-1\n")
    with pytest.raises(ConfigError, match=r"weight '-1' of .*a\.mcap: a positive number"):
        expand_logs([bad])


def test_time_weighting_counts_a_drive_by_its_duration(tmp_path: Path, planted) -> None:
    """The planted drive at its 10 Hz and every fifth sample of it (2 Hz): by samples the
    first counts five times as much, by time equally."""
    sparse = every(planted, 5)
    write_drive_log(tmp_path / "dense.mcap", planted)
    write_drive_log(tmp_path / "sparse.mcap", sparse)
    manifest = tmp_path / "m.csv"
    manifest.write_text("path\ndense.mcap\nsparse.mcap\n")
    by_samples = load_campaign(expand_logs([manifest]), load)
    by_time = costed(by_samples, CostScales(weighting="time"), CHANNELS)
    assert [d.weight for d in by_samples] == [1.0, 1.0]
    dense, thin = (d.weight for d in by_time)
    # w n ∝ duration: each drive's weighted sample count is its share of the campaign's time
    assert thin * sparse.n_samples / (dense * planted.n_samples) == pytest.approx(
        sparse.duration_s / planted.duration_s
    )
    assert thin / dense == pytest.approx(5.0, rel=0.01)
    for d, plain in zip(by_time, by_samples, strict=True):  # J is its samples' J times w
        assert cost(d.drive) == pytest.approx(d.weight * cost(plain.drive))


def test_the_app_counts_j_as_batch_does(tmp_path: Path, planted) -> None:
    """A manifest's weights, ``[cost]``'s scales and its time weighting reach the app's run
    as they reach ``--batch``'s: the app's problem once tuned only the drives as loaded."""
    from lattune_core.config import config_from_dict
    from lattune_tui.batch import _load
    from lattune_tui.messages import RunRequest

    sparse = every(planted, 2)  # 5 Hz beside 10 Hz: the time weighting tells them apart
    write_drive_log(tmp_path / "dense.mcap", planted)
    write_drive_log(tmp_path / "sparse.mcap", sparse)
    manifest = tmp_path / "m.csv"
    manifest.write_text("path,weight\ndense.mcap,2.5\nsparse.mcap,1\n")
    config = config_from_dict({"cost": {"weighting": "time", "d": 0.5, "kappa": 0.01}})
    train, _ = _load([manifest], [], config, use_intact=False)
    batch = config.problem(tuple(d.drive for d in train))
    campaign = tuple(load_campaign(expand_logs([manifest]), load))
    app = RunRequest(campaign, config).problem()
    plain = config.problem(tuple(d.drive for d in campaign))
    p0 = batch.bounds.p0
    (j_batch, j_app, j_plain) = (sum(r.cost for r in p.evaluate(p0)) for p in (batch, app, plain))
    assert j_app == pytest.approx(j_batch, rel=1e-12)
    assert abs(j_plain / j_batch - 1) > 0.1  # the weights and scales change J

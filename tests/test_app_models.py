"""The app with a speed schedule and a delay_lag plant in its config: a run, its results and
its history name every parameter per knot, and a restart reads them back beside the
five-weight runs of another log."""

from __future__ import annotations

import pytest

from lattune_core.parameters import Schedule
from lattune_core.plants import Plant
from lattune_tui.screens.history import HistoryScreen
from lattune_tui.widgets.weights_editor import WeightsEditor
from lattune_tui.widgets.weights_table import WeightsTable

from conftest import SAMPLES
from pilot_helpers import (
    SIZE,
    choose,
    make_app,
    open_setup,
    plain,
    run_to_results,
    setup_ready,
    sync,
    until,
)
from pilot_helpers import type_into as type_text

MODEL = {
    "plant": Plant("delay_lag", delay_s=0.03, tau_s=0.02),
    "schedule": Schedule((18.0, 24.0)),
}


async def _tune(pilot, max_iter: str = "2"):
    await open_setup(pilot)
    await choose(pilot, "#tuner", "gd")
    await type_text(pilot, "#max-iter", max_iter)
    return await run_to_results(pilot)


@pytest.mark.slow
@sync
async def test_a_scheduled_run_behind_a_delay_is_shown_kept_and_read_back(tmp_path) -> None:
    app = make_app(tmp_path, SAMPLES / "test_track.mcap", **MODEL)
    async with app.run_test(size=SIZE) as pilot:
        results = await _tune(pilot)
        table = plain(results.query_one(WeightsTable))
        assert "w_d@18" in table and "w_u@24*" in table
        assert results.result.simulation["plant"]["model"] == "delay_lag"
        (record,) = app.history.load(app.session.sha256)
        assert record.names[:2] == ("w_d@18", "w_d@24") and len(record.weights) == 10
    again = make_app(tmp_path, SAMPLES / "test_track.mcap")  # the same state directory
    async with again.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: again.session.drives, "the log")
        (record,) = again.history.load(again.session.sha256)
        assert record.names[0] == "w_d@18"
        assert record.tuning_config().schedule == MODEL["schedule"]
        await pilot.press("h")
        await until(pilot, lambda: isinstance(again.screen, HistoryScreen), "the history")
        await pilot.pause()
        details = str(again.screen.query_one("#history-details").content)
        assert "w_d@18" in details and "w_kappa_dot@24" in details
        await pilot.press("w")  # start from the run: its knots and per-knot weights
        await until(pilot, lambda: setup_ready(again), "the set-up")
        await pilot.pause()
        editor = again.screen.query_one(WeightsEditor)
        assert editor.speeds == (18.0, 24.0)
        assert editor.schedule_start()["w_d"] == record.weights[:2]
        request, problems = again.screen.collect()
        assert problems == [] and request.config.plant == MODEL["plant"]


@pytest.mark.slow
@sync
async def test_the_setup_grows_a_start_column_per_knot_and_runs_the_model(tmp_path) -> None:
    """Knots typed on the set-up rebuild the weights table (@18, @24), a start typed at
    one knot reaches the run, and the plant chosen there drives the re-simulation."""
    from textual.widgets import Input

    from lattune_tui.widgets.weights_editor import WeightsEditor

    app = make_app(tmp_path, SAMPLES / "test_track.mcap")
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        editor = setup.query_one(WeightsEditor)
        await type_text(pilot, "#speeds", "18, 24")
        await until(pilot, lambda: editor.speeds == (18.0, 24.0), "the knot columns")
        assert setup.query_one("#w_d-start1", Input).value == "3.443"
        await type_text(pilot, "#w_d-start1", "0.5")
        await choose(pilot, "#plant", "delay_lag")
        await type_text(pilot, "#plant-delay", "0.03")
        await type_text(pilot, "#plant-delay", "-1")
        await pilot.pause()
        assert "delay_s must be a number ≥ 0" in str(setup.query_one("#setup-status").render())
        await type_text(pilot, "#plant-delay", "0.03")
        await pilot.pause()
        request, problems = setup.collect()
        assert problems == [] and request.config.schedule_start["w_d"] == (3.443, 0.5)
        await choose(pilot, "#tuner", "gd")
        await type_text(pilot, "#max-iter", "1")
        results = await run_to_results(pilot)
        assert results.result.names[:2] == ("w_d@18", "w_d@24")
        assert results.result.initial_weights[1] == 0.5
        assert results.result.simulation["plant"] == {
            "model": "delay_lag", "delay_s": 0.03, "tau_s": 0.0, "rate_limit": float("inf"),
        }  # fmt: skip


@pytest.mark.slow
@sync
async def test_the_results_give_each_cost_channels_share_of_j(tmp_path) -> None:
    app = make_app(tmp_path, SAMPLES / "test_track.mcap")
    async with app.run_test(size=SIZE) as pilot:
        results = await _tune(pilot, "1")
        notes = str(results.query_one("#results-notes-text").content)
        assert "share of J (start → tuned): d 99.9" in notes and "kappa_dot" in notes


def test_a_log_listed_twice_is_its_own_campaign_in_the_history(planted, test_track) -> None:
    """J counts a repeated or weighted log more, so its runs are another campaign's."""
    from lattune_core.campaign import CampaignDrive
    from lattune_tui.session import campaign_key

    a = CampaignDrive(planted, "a.mcap", "a", "train")
    b = CampaignDrive(test_track, "b.mcap", "b", "train")
    heavier = CampaignDrive(test_track, "b.mcap", "b", "train", weight=2.0)
    assert campaign_key([a]) == planted.sha256  # a single log keeps its own runs
    keys = {campaign_key([a, b]), campaign_key([a, b, b]), campaign_key([a, heavier])}
    assert len(keys) == 3 and campaign_key([b, a]) == campaign_key([a, b])

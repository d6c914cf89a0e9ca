"""The app with a speed schedule and a delay_lag plant in its config: a run, its results and
its history name every parameter per knot, and a restart reads them back beside the
five-weight runs of another log."""

from __future__ import annotations

from lattune_core.components.parameters import Schedule
from lattune_core.components.plants import Plant
from lattune_tui.screens.history import HistoryScreen
from lattune_tui.widgets.weights_table import WeightsTable

from conftest import SAMPLES
from pilot_helpers import SIZE, choose, make_app, open_setup, plain, run_to_results, sync, until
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

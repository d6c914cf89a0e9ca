"""Two kept runs set up differently: the comparison lists what differed (bounds, tuner, plant,
limits), and starting from one of them takes its weights, bounds, held set and tuner."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from textual.widgets import DataTable, Static

from lattune_core.config import TuningConfig
from lattune_core.limits import Limit
from lattune_core.plants import Plant
from lattune_tui.history import History, RunRecord
from lattune_tui.screens.compare import CompareScreen
from lattune_tui.screens.history import HistoryScreen
from lattune_tui.screens.setup import SetupScreen

from conftest import fastest_backend
from pilot_helpers import SIZE, make_app, plain, sync, until


def kept(number: int, config: TuningConfig, weights: np.ndarray, drive) -> RunRecord:
    """A run as the history keeps it, its costs those of real closed loops on ``drive``."""
    problem = config.problem((drive,))
    (start,), (end,) = problem.evaluate(config.bounds.p0), problem.evaluate(weights)
    return RunRecord(
        number=number,
        started=f"2026-12-25T06:0{number}:00",
        log=drive.source,
        sha256=drive.sha256,
        tuner=config.tuner,
        config={**config.to_dict(), "tuner": config.tuner},
        max_iter=config.max_iter,
        initial_weights=tuple(config.bounds.p0.tolist()),
        weights=tuple(weights.tolist()),
        cost_initial=start.cost,
        cost_final=end.cost,
        deviations_initial=dict(start.deviations),
        deviations_final=dict(end.deviations),
        iterations=1,
        evaluations=2,
        wall_s=0.5,
        interrupted=False,
        message="done",
        names=config.bounds.names,
    )


def app_with_history(tmp_path, log, records):
    """The app on ``log`` with ``records`` kept in its history."""
    history = History(tmp_path / "state")
    for record in records:
        history.add(record)
    return make_app(tmp_path, log)


async def open_history(pilot, runs: int) -> None:
    """Once the log's ``runs`` kept runs are read, ``h``: the history screen."""
    app = pilot.app
    await until(pilot, lambda: len(app.session.runs) == runs, "the kept runs")
    await pilot.press("h")
    await until(pilot, lambda: isinstance(app.screen, HistoryScreen), "the history")


@pytest.fixture(scope="module")
def two_runs(planted) -> tuple[RunRecord, RunRecord]:
    """Run 1: the defaults with gd. Run 2: w_d's upper bound 1000, lm, a delay_lag plant,
    w_kappa_dot held too and a limit on the lateral error."""
    first = TuningConfig(backend=fastest_backend(), tuner="gd")
    bounds = first.bounds
    upper = bounds.p_max.copy()
    upper[bounds.names.index("w_d")] = 1000.0
    second = dataclasses.replace(
        first,
        tuner="lm",
        bounds=dataclasses.replace(bounds, p_max=upper),
        held=(*first.held, "w_kappa_dot"),
        plant=Plant("delay_lag", 0.1, 0.2, first.plant.rate_limit),
        limits=(Limit("lateral_error_rms", 0.3),),
    )
    return (
        kept(1, first, bounds.p0 * 1.25, planted),
        kept(2, second, bounds.p0 * 0.75, planted),
    )


@sync
async def test_compare_lists_the_differences_and_b_is_started_from_whole(
    tmp_path, planted_path, two_runs
) -> None:
    _, b = two_runs
    app = app_with_history(tmp_path, planted_path, two_runs)
    async with app.run_test(size=SIZE) as pilot:
        await open_history(pilot, len(two_runs))
        await pilot.press("space", "down", "c")  # run 2 (newest first) against run 1
        await until(pilot, lambda: isinstance(app.screen, CompareScreen), "the comparison")
        said = plain(app.screen.query_one("#compare-differences", Static))
        for line in (
            "tuner: gd → lm",
            "w_d upper bound: 1e5 → 1000",
            "held: w_u → w_u, w_kappa_dot",
            "plant model: ideal → delay_lag",
            "plant delay_s: 0 → 0.1",
            "limit on lateral_error_rms: none → 0.3",
        ):
            assert line in said, said
        assert "gd option" not in said  # the same defaults on both sides: not a difference
        notes: list[str] = []  # what the app says (a toast may expire before it is read)
        notify = app.notify
        app.notify = lambda message, **kw: notes.append(message) or notify(message, **kw)
        await pilot.press("b")  # start from run 2: its weights, bounds, held set and tuner
        await until(pilot, lambda: isinstance(app.screen, SetupScreen), "the set-up")
        config = app.session.config
        assert config.tuner == "lm" and config.bounds.p_max.tolist() == list(
            b.config["weights"]["upper"].values()
        )
        assert config.bounds.p0.tolist() == list(b.weights)
        assert "w_kappa_dot" in config.held and config.plant.model == "delay_lag"
        assert any("bounds and held weights, tuner lm" in note for note in notes), notes


def test_runs_of_two_components_differ_in_their_own_settings_in_one_line(planted) -> None:
    """A paper planner run against a Stanley run listed each of the planner's settings and
    bounds against 'none' (20 lines at 80×24, seen in tmux); so would Autoware's: the
    component's own keys are one line."""
    from lattune_tui.screens.compare import differences

    paper = TuningConfig(backend=fastest_backend(), tuner="gd")
    autoware = TuningConfig(
        component="autoware_mpc",
        backend="fast",
        tuner="lm",
        limits=(Limit("lateral_error_rms", 0.3),),
    )
    a = kept(1, paper, paper.bounds.p0, planted)
    b = kept(2, autoware, autoware.bounds.p0, planted)
    said = differences(a, b)
    assert said[:2] == ["component: paper_mpc → autoware_mpc", "tuner: gd → lm"], said
    assert "held, bounds and settings: paper_mpc's → autoware_mpc's own" in said[-1]
    unshared = [x for x in said if "none" in x and not x.startswith(("plant ", "limit "))]
    assert not unshared, said  # the car's plant and the KPI limits: compared as before
    assert "plant rate_limit: none → 1.792" in said, said
    assert "limit on lateral_error_rms: none → 0.3" in said and len(said) == 8, said


@sync
async def test_the_history_of_several_components_says_which_each_run_tuned(
    tmp_path, planted, planted_path, two_runs
) -> None:
    """A day of several components on one log listed its runs with nothing saying which
    component each tuned (seen in tmux: a Stanley run between paper planner runs). With
    more than one, a component column (the start's year moves to the details line, so the
    table keeps to 80 columns); the details line names it always."""
    paper, _ = two_runs
    aw = TuningConfig(component="autoware_mpc", tuner="gd")
    autoware = kept(3, aw, aw.bounds.p0, planted)
    app = app_with_history(tmp_path, planted_path, (paper, autoware))
    async with app.run_test(size=SIZE) as pilot:
        await open_history(pilot, 2)
        table = app.screen.query_one(DataTable)
        labels = [str(column.label) for column in table.columns.values()]
        assert labels[:3] == ["#", "UTC", "component"]
        assert [table.get_row_at(i)[2] for i in range(2)] == ["autoware_mpc", "paper_mpc"]
        assert table.get_row_at(0)[:2] == [" 3", "12-25 06:03"]
        assert table.virtual_size.width <= SIZE[0] - 2  # inside its border at 80 columns
        said = plain(app.screen.query_one("#history-details", Static))
        assert said.startswith("#3 autoware_mpc · gd · 2026-12-25 06:03 · done")

"""The session across screens and logs: every screen sequence of a working day, and the history.

The crash of issue 8 was opening a second log without visiting the set-up; these
tests walk each transition (open → open another, each screen → back → another
log, run → stop → open, results → open) on the sample logs and the bad-log
corpus, then check what must survive them: the draft, the runs kept per log
across a restart, their comparison, and starting again from one of them.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from textual.pilot import Pilot
from textual.widgets import Input, Select, Static, TabbedContent

from lattune_bench.samples_ros2 import simulate, write_autoware_bag, write_nav2_bag
from lattune_core.components.paper_mpc.settings import WEIGHT_NAMES
from lattune_tui.format import editable, number
from lattune_tui.history import History
from lattune_tui.screens.bag import BagScreen
from lattune_tui.screens.compare import CompareScreen
from lattune_tui.screens.confirm import ConfirmScreen
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.export import ExportScreen
from lattune_tui.screens.help import HelpScreen
from lattune_tui.screens.history import HistoryScreen
from lattune_tui.screens.open import OpenScreen
from lattune_tui.screens.results import ResultsScreen
from lattune_tui.screens.run import RunScreen
from lattune_tui.screens.setup import SetupScreen

from conftest import ROOT
from pilot_helpers import (
    SIZE,
    choose,
    make_app,
    open_setup,
    plain,
    run_to_results,
    setup_ready,
    sync,
    type_into,
    until,
)

SAMPLE = ROOT / "sample_logs"
BAD = ROOT / "tests" / "bad_logs"


def source(app) -> str:
    return Path(app.session.drives[0].source).name


async def open_log(pilot: Pilot, path: Path, *, opened=None) -> None:
    """From any screen: o (or the open screen's own keys), type the path, Enter; then wait
    for ``opened()`` (default: the log's drive summary)."""
    app = pilot.app
    if not isinstance(app.screen, OpenScreen):
        app.action_browse()
    await until(pilot, lambda: isinstance(app.screen, OpenScreen), "the open screen")
    await pilot.press("ctrl+g")
    await type_into(pilot, "#path", str(path))
    await pilot.press("enter")
    if opened is None:

        def opened() -> bool:
            return isinstance(app.screen, DriveScreen) and source(app) == path.name

    await until(pilot, opened, f"{path.name} to open")


async def tune(pilot: Pilot, tuner: str, max_iter: str = "2") -> ResultsScreen:
    app = pilot.app
    if isinstance(app.screen, ResultsScreen):
        await pilot.press("t")  # tune again
        await until(pilot, lambda: setup_ready(app), "the set-up")
        await pilot.pause()
    elif not isinstance(app.screen, SetupScreen):
        await open_setup(pilot)
    await choose(pilot, "#tuner", tuner)
    await type_into(pilot, "#max-iter", max_iter)
    return await run_to_results(pilot)


@pytest.mark.parametrize(
    ("first", "second"),
    [
        (SAMPLE / "test_track.mcap", SAMPLE / "planted.mcap"),
        (BAD / "truncated.mcap", BAD / "gap.mcap"),
        (SAMPLE / "planted.mcap", SAMPLE / "test_track.mcap"),
    ],
    ids=["test_track-planted", "truncated-gap", "planted-test_track"],
)
@sync
async def test_open_another_log_without_visiting_the_setup(tmp_path, first, second) -> None:
    app = make_app(tmp_path, first)
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the first log")
        await pilot.press("o")
        await open_log(pilot, second)
        assert app.session.log == second and app.is_running
        setup = await open_setup(pilot)  # and its set-up is the session's draft
        assert setup.drives == app.session.drives


@pytest.mark.slow
@sync
async def test_an_invalid_edit_is_not_taken_and_the_user_is_told(tmp_path) -> None:
    app = make_app(tmp_path, SAMPLE / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await type_into(pilot, "#w_d-start", "2.5")
        await type_into(pilot, "#w_theta-lower", "nonsense")
        assert app.session.problems and app.session.config.bounds.p0[0] == 2.5
        await pilot.press("escape")
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the summary")
        assert any("not kept" in n.message for n in app._notifications)
        await open_log(pilot, SAMPLE / "test_track.mcap")
        assert any("last valid settings" in n.message for n in app._notifications)
        setup = await open_setup(pilot)
        assert setup.query_one("#w_d-start", Input).value == "2.5"
        assert setup.query_one("#w_theta-lower", Input).value == "1e-06"
        assert app.session.problems == ()


async def to_screen(pilot: Pilot, name: str) -> None:
    """Bring the app from the drive summary to the screen ``name``."""
    app = pilot.app
    if name == "drive":
        return
    if name == "help":
        await pilot.press("f1")
        await until(pilot, lambda: isinstance(app.screen, HelpScreen), "help")
        return
    if name == "setup":
        await open_setup(pilot)
        return
    await tune(pilot, "lm")
    if name == "export":
        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "export")
    elif name in ("history", "compare"):
        if name == "compare":
            await tune(pilot, "gd")
        await pilot.press("h")
        await until(pilot, lambda: isinstance(app.screen, HistoryScreen), "history")
        if name == "compare":
            await pilot.press("space", "down", "c")
            await until(pilot, lambda: isinstance(app.screen, CompareScreen), "compare")


@pytest.mark.parametrize(
    "name", ["drive", "help", "setup", "results", "export", "history", "compare"]
)
@pytest.mark.slow
@sync
async def test_each_screen_then_back_then_another_log(tmp_path, name) -> None:
    app = make_app(tmp_path, SAMPLE / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the summary")
        await to_screen(pilot, name)
        shown = app.screen
        await pilot.press("escape")
        await until(pilot, lambda: app.screen is not shown, f"leaving {name}", timeout=10)
        await open_log(pilot, BAD / "gap.mcap")
        assert len(app.session.drives) == 2 and app.is_running


@pytest.mark.slow
@sync
async def test_run_stop_then_open_another_log(tmp_path) -> None:
    app = make_app(tmp_path, SAMPLE / "test_track.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await type_into(pilot, "#tuner-gd--tolerance", "0")
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, RunScreen), "the run")
        run = app.screen
        await until(pilot, lambda: run.latest is not None, "the first iteration")
        await pilot.press("s")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "the results")
        assert app.session.runs[-1].interrupted  # a stopped run is kept too
        await pilot.press("o")
        await open_log(pilot, SAMPLE / "planted.mcap")
        assert app.session.runs == []  # the runs shown are the open log's


@sync
async def test_stop_while_the_planner_compiles_returns_at_once(tmp_path) -> None:
    app = make_app(tmp_path, SAMPLE / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, app.planner_ready.is_set, "the planner")
        app.planner_ready.clear()  # as if numba were still compiling
        setup = await open_setup(pilot)
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, RunScreen), "the run")
        status = app.screen.query_one("#run-status")
        await until(
            pilot,
            lambda: "compiling the fast planner" in str(status.render()),
            "the wait to be shown",
        )
        await pilot.press("s")
        await until(pilot, lambda: app.screen is setup, "back to the set-up", timeout=5)
        assert any("did not start" in n.message for n in app._notifications)
        assert app.session.runs == [] and app.session.unexported == 0
        app.planner_ready.set()


@pytest.mark.slow
@sync
async def test_runs_are_kept_compared_and_started_from_after_a_restart(tmp_path) -> None:
    log = tmp_path / "moved" / "track.mcap"  # known by its bytes, not its name
    log.parent.mkdir()
    shutil.copyfile(SAMPLE / "planted.mcap", log)
    app = make_app(tmp_path, SAMPLE / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the summary")
        first = (await tune(pilot, "lm")).result
        second = (await tune(pilot, "gd")).result
    (lm, gd) = History(tmp_path / "state").load(app.session.sha256)
    assert (lm.number, lm.tuner, gd.number, gd.tuner) == (1, "lm", 2, "gd")
    assert lm.weights == tuple(first.weights) and lm.cost_final == first.cost_final
    assert gd.iterations == second.iterations == 2 and len(gd.history) == 2
    assert lm.config["planner"]["horizon"] == 20 and lm.max_iter == 2

    app = make_app(tmp_path, log)  # a new app: the history is read back
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the summary")
        assert [r.number for r in app.session.runs] == [1, 2]
        await pilot.press("h")
        await until(pilot, lambda: isinstance(app.screen, HistoryScreen), "the history")
        history = app.screen
        assert history.query_one("#history-table").row_count == 2
        await pilot.press("space", "down", "c")  # mark #2 (newest first), compare with #1
        await until(pilot, lambda: isinstance(app.screen, CompareScreen), "the comparison")
        compare = app.screen
        assert [r.number for r in compare.records] == [1, 2]
        await until(pilot, lambda: None not in compare.replayed, "both runs replayed")
        for record, runs in zip(compare.records, compare.replayed, strict=True):
            assert sum(run.cost for run in runs) == pytest.approx(record.cost_final, rel=1e-9)
        table = plain(compare.query_one("#compare-deviations", Static))
        assert (
            f"cost J {number(lm.cost_initial)} {number(lm.cost_final)} {number(gd.cost_final)}"
            in table
        )
        await pilot.press("a")  # start from lm's weights
        await until(pilot, lambda: setup_ready(app), "the set-up")
        setup = app.screen
        for name, weight in zip(WEIGHT_NAMES, lm.weights, strict=True):
            assert setup.query_one(f"#{name}-start", Input).value == editable(weight)
        assert app.session.config.bounds.p0.tolist() == list(lm.weights)
        await pilot.press("escape")
        await pilot.press("h")
        await until(pilot, lambda: isinstance(app.screen, HistoryScreen), "the history")
        await pilot.press("down", "w")  # "start from these weights" on the list: run 1
        await until(pilot, lambda: setup_ready(app), "the set-up")
        assert app.session.config.bounds.p0.tolist() == list(lm.weights)


@pytest.mark.slow
@sync
async def test_reset_to_defaults_and_section_keys(tmp_path) -> None:
    app = make_app(tmp_path, SAMPLE / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        await type_into(pilot, "#w_d-start", "7")
        await choose(pilot, "#tuner", "ml")
        await pilot.press("f4")
        assert setup.focused.id == "planner--horizon"
        await pilot.press("f3")
        assert setup.focused.id == "tuner"
        await pilot.press("f2")
        assert setup.focused.id == "w_d-start"
        await pilot.press("f6")  # the Model box's first field: the component
        assert setup.focused.id == "component"
        status = setup.query_one("#setup-status", Static)
        shown: list[str] = []  # every line the status showed (the reset's is brief)
        update = status.update
        status.update = lambda content="", **kw: (shown.append(str(content)), update(content, **kw))
        await pilot.press("f5")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), "the question")
        await pilot.press("y")
        # said while it resets, and when done; the tuner chosen stays
        await until(pilot, lambda: "resetting to paper_mpc's defaults …" in shown, "the feedback")
        start = setup.query_one("#w_d-start", Input)
        await until(pilot, lambda: start.value == "3.443", "the reset")
        await pilot.pause()
        assert setup.query_one("#tuner", Select).value == "ml"
        assert app.session.config.bounds.p0[0] == 3.443 and app.session.config.tuner == "ml"
        said = [n.message for n in app._notifications]
        assert "back at paper_mpc's defaults; tuner ml" in said


@pytest.mark.slow
@sync
async def test_quit_asks_first_with_an_unexported_result(tmp_path) -> None:
    app = make_app(tmp_path, SAMPLE / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the summary")
        await tune(pilot, "lm")
        results = app.screen
        await pilot.press("ctrl+q")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), "the question")
        assert "1 result not exported" in str(app.screen.query_one("#question").render())
        await pilot.press("n")
        await until(pilot, lambda: app.screen is results, "back to the results")
        assert app.is_running
        await pilot.press("ctrl+q")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), "the question")
        await pilot.press("y")
        await until(pilot, lambda: not app.is_running, "the app to quit")


@sync
async def test_quit_without_anything_to_lose_quits_at_once(tmp_path) -> None:
    app = make_app(tmp_path, SAMPLE / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the summary")
        await pilot.press("ctrl+q")
        await until(pilot, lambda: not app.is_running, "the app to quit")


@pytest.mark.slow
@sync
async def test_a_result_on_a_bound_is_explained_in_words(tmp_path) -> None:
    app = make_app(tmp_path, SAMPLE / "test_track.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await type_into(pilot, "#w_d-lower", "1")  # lm drives w_d down to 0.003 otherwise
        results = await tune(pilot, "lm", max_iter="5")
        (warning, *_) = results.result.diagnosis.warnings
        assert "w_d" in warning and "lower bound" in warning
        summary = str(results.query_one("#results-warning").render())
        assert "1 warning" in summary and "near its lower bound" in summary
        await pilot.press("2")
        await until(
            pilot,
            lambda: results.query_one(TabbedContent).active == "explained",
            "the explanations",
        )
        text = str(results.query_one("#results-diagnosis").render())
        assert "near its lower bound" in text and "is not determined by this drive" in text
        assert app.session.runs[-1].warnings == results.result.diagnosis.warnings


@pytest.mark.slow
@sync
async def test_a_ros2_bag_opens_through_its_import_screen_and_keeps_its_runs(tmp_path) -> None:
    """A bag imported with its detected roles, tuned, then a second bag whose topics have
    other names: detected afresh, not refused for the first bag's topics."""
    s = np.arange(0.0, 600.0, 2.0)
    heading = np.clip((s - 150.0) / 150.0, 0.0, 1.5)
    step = np.diff(s, prepend=0.0)
    road = np.column_stack([np.cumsum(step * np.cos(heading)), np.cumsum(step * np.sin(heading))])
    drive = simulate(road, rate_hz=10, duration_s=15)
    bag = write_nav2_bag(tmp_path / "nav2", drive)
    autoware = write_autoware_bag(tmp_path / "autoware", drive, odometry_hz=30.0)
    app = make_app(tmp_path, bag)
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, BagScreen), "the bag's topics")
        await pilot.press("ctrl+r")  # import with the detected roles
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the imported drive")
        assert app.session.log == bag and app.session.sha256
        first = app.session.sha256
        assert app.session.drives[0].metadata["import_pose_topic"].startswith("/odom ")
        assert app.session.config.import_settings.pose_topic == ""  # still "detect"
        await tune(pilot, "lm")
        await open_log(
            pilot,
            autoware,
            opened=lambda: isinstance(app.screen, BagScreen) and app.screen.info is not None,
        )
        assert app.screen.info.problems == ()
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the second drive")
        assert app.session.log == autoware
        pose = app.session.drives[0].metadata["import_pose_topic"]
        assert pose.startswith("/localization/kinematic_state ")
    (kept,) = History(tmp_path / "state").load(first)
    assert kept.config["import"]["pose_topic"] == ""

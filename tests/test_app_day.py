"""What a day of real use at 80×24 tripped over (issue 18), each as the user met it.

Every test drives the real app through Pilot at 80×24 on the sample logs, and
checks what the user sees (a field's text, the screen shown, a warning) rather
than the code's internals.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from textual.pilot import Pilot
from textual.widget import Widget
from textual.widgets import DataTable, Input, Static

import lattune_tui.screens.run as run_module
from lattune_core import TuningProblem, tune
from lattune_core.campaign import EXPLAINING
from lattune_core.components.paper_mpc.settings import WEIGHT_NAMES, weight_bounds
from lattune_tui.format import change, number
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.bag import BagScreen
from lattune_tui.screens.confirm import ConfirmScreen
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.export import ExportScreen
from lattune_tui.screens.history import HistoryScreen
from lattune_tui.screens.open import LogTree, OpenScreen
from lattune_tui.screens.results import ResultsScreen, result_notes
from lattune_tui.screens.run import RunScreen
from lattune_tui.widgets.plot import Plot

from conftest import SAMPLES
from pilot_helpers import (
    SIZE,
    choose,
    copy_logs,
    make_app,
    odometry_only_bag,
    open_setup,
    plain,
    run_to_results,
    setup_ready,
    sync,
    type_into,
    until,
)

TINY_W_D = 3.1982267046259905e-05  # a tuned w_d as a run left it: its repr is 21 characters


@pytest.mark.slow
@sync
async def test_start_weights_from_the_history_keep_their_exponent(tmp_path) -> None:
    bounds = weight_bounds()
    p0 = bounds.p0.copy()
    p0[0] = TINY_W_D
    app = make_app(
        tmp_path,
        SAMPLES / "planted.mcap",
        bounds=weight_bounds(p0=p0, p_min=bounds.p_min, p_max=bounds.p_max),
    )
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await choose(pilot, "#tuner", "lm")
        await type_into(pilot, "#max-iter", "1")
        await run_to_results(pilot)
        (record,) = app.session.runs
        await pilot.press("h")
        await until(pilot, lambda: isinstance(app.screen, HistoryScreen), "the history")
        await pilot.press("w")
        await until(pilot, lambda: setup_ready(app), "the set-up")
        await pilot.pause()
        for name, weight in zip(WEIGHT_NAMES, record.weights, strict=True):
            field = app.screen.query_one(f"#{name}-start", Input)
            shown = field.value
            assert len(shown) < field.content_size.width, f"{name}: {shown!r} does not fit"
            assert abs(float(shown) / weight - 1) < 1e-6, f"{name}: {shown!r} is not {weight!r}"
        await pilot.press("ctrl+r")  # the run starts from the exact weights, not the shown ones
        await until(
            pilot,
            lambda: isinstance(app.screen, ResultsScreen) and len(app.session.runs) == 2,
            "the second run",
        )
        assert app.session.runs[1].initial_weights == record.weights


def on_screen(pilot: Pilot, widget: Widget) -> bool:
    """Whether the user sees ``widget``: the cell at its top left shows it (or a part of it)."""
    region = widget.region
    width, height = pilot.app.size
    if region.area == 0 or not (0 <= region.x < width and 0 <= region.y < height):
        return False
    hit, _ = pilot.app.screen.get_widget_at(region.x, region.y)
    return hit is widget or widget in hit.ancestors


@pytest.mark.slow
@sync
async def test_the_bag_screen_shows_its_fields_and_its_refusal_points_to_them(tmp_path) -> None:
    bag, csv = odometry_only_bag(tmp_path)
    app = make_app(tmp_path, bag)
    async with app.run_test(size=SIZE) as pilot:
        await until(
            pilot,
            lambda: isinstance(app.screen, BagScreen) and app.screen.info is not None,
            "the bag's topics",
        )
        screen = app.screen
        status = screen.query_one("#bag-status", Static)
        assert on_screen(pilot, status)
        refusal = plain(status)
        assert "no reference path" in refusal
        assert "--reference" not in refusal and "'reference CSV' field" in refusal
        for field in ("#bag-pose", "#bag-reference", "#bag-steering", "#bag-csv", "#bag-rate"):
            assert on_screen(pilot, screen.query_one(field)), f"{field} is off-screen"
        columns = screen.query_one("#bag-topics", DataTable).columns.values()
        assert next(str(c.label) for c in columns) == "messages"  # never pushed off by a type
        for _ in range(8):  # Tab to the CSV field as the user would, seeing each stop
            if screen.focused is screen.query_one("#bag-csv"):
                break
            await pilot.press("tab")
            assert on_screen(pilot, screen.focused), f"{screen.focused} has focus, unseen"
        await pilot.press(*str(csv), "ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the imported drive")


@pytest.mark.slow
@sync
async def test_the_quit_question_stays_when_the_run_ends_under_it(tmp_path) -> None:
    app = make_app(tmp_path, SAMPLES / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, app.planner_ready.is_set, "the planner")
        app.planner_ready.clear()  # the run waits here until the question is asked
        await open_setup(pilot)
        await choose(pilot, "#tuner", "gd")
        await type_into(pilot, "#max-iter", "2")
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, RunScreen), "the run")
        await pilot.press("ctrl+q")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), "the question")
        question = app.screen
        assert "A run is in progress" in plain(question.query_one("#question", Static))
        app.planner_ready.set()
        await until(pilot, lambda: len(app.session.runs) == 1, "the run kept in the history")
        for _ in range(5):  # several redraw ticks: the results must not take the question's place
            await pilot.pause(run_module.REDRAW_S)
        assert app.screen is question and app.is_running
        await pilot.press("e")  # a key meant for the question: not the results' Export
        assert app.screen is question
        await pilot.press("n")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "the results")


@pytest.mark.slow
@sync
async def test_the_drives_pane_flags_a_validation_worse_than_its_start(tmp_path) -> None:
    manifest = tmp_path / "manifest.toml"
    manifest.write_text(
        f'[[drive]]\npath = "{SAMPLES / "test_track.mcap"}"\n\n'
        f'[[drive]]\npath = "{SAMPLES / "planted.mcap"}"\nrole = "validation"\n'
    )
    app = make_app(tmp_path, manifest)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await choose(pilot, "#tuner", "lm")
        await type_into(pilot, "#max-iter", "5")
        results = await run_to_results(pilot)
        validation = results.sections["validation"]
        assert validation["cost_final"] > 10 * validation["cost_initial"]
        await pilot.press("5")
        table = plain(results.query_one("#results-drives-table", Static))
        worse = change(validation["cost_initial"], validation["cost_final"])
        assert f"planted.mcap validation {number(validation['cost_initial'])}" in table
        assert f"⚠ {worse}" in table
        gap = plain(results.query_one("#results-gap", Static))
        assert gap.startswith("⚠ the tuned weights do worse than the start")


async def export_path_proposed(pilot: Pilot) -> str:
    """From the results: e, the path the export screen proposes."""
    await pilot.press("e")
    await until(pilot, lambda: isinstance(pilot.app.screen, ExportScreen), "the export screen")
    return pilot.app.screen.query_one("#export-path", Input).value


@pytest.mark.slow
@sync
async def test_a_campaign_exports_beside_its_manifest_not_where_another_log_went(
    tmp_path, monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)
    logs = copy_logs(tmp_path)
    campaign = tmp_path / "campaign"
    campaign.mkdir()
    (campaign / "manifest.toml").write_text(
        '[[drive]]\npath = "../logs/planted.mcap"\n\n[[drive]]\npath = "../logs/test_track.mcap"\n'
    )
    app = make_app(tmp_path, logs / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await type_into(pilot, "#max-iter", "1")
        await run_to_results(pilot)
        assert await export_path_proposed(pilot) == "logs/planted-gd.json"
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "back to the results")
        await pilot.press("o")
        await until(pilot, lambda: isinstance(app.screen, OpenScreen), "the open screen")
        await type_into(pilot, "#path", str(campaign / "manifest.toml"))
        await pilot.press("enter")
        await until(
            pilot,
            lambda: isinstance(app.screen, DriveScreen) and len(app.session.campaign) == 2,
            "the campaign",
        )
        await open_setup(pilot)
        await run_to_results(pilot)
        assert Path(await export_path_proposed(pilot)).parent == Path("campaign")


def tree_names(tree: LogTree) -> list[str]:
    return [str(node.label).strip() for node in tree.root.children]


@sync
async def test_the_file_browser_shows_a_folder_made_while_the_app_runs(tmp_path) -> None:
    logs = copy_logs(tmp_path)
    app = make_app(tmp_path, start_dir=logs)
    async with app.run_test(size=SIZE) as pilot:
        tree = app.screen.query_one(LogTree)
        await until(pilot, lambda: len(tree.root.children) == 2, "the directory tree")
        (logs / "day2").mkdir()
        shutil.copyfile(logs / "planted.mcap", logs / "day2" / "drive.mcap")
        tree.focus()
        await pilot.press("home", "space")  # collapse the folder, then open it again
        assert not tree.root.is_expanded
        await pilot.press("space")
        await until(pilot, lambda: "day2" in tree_names(tree), "the new folder, re-read")
        shutil.copyfile(logs / "planted.mcap", logs / "later.mcap")
        await pilot.press("r")  # the refresh key, without collapsing anything
        await until(pilot, lambda: "later.mcap" in tree_names(tree), "the new log, refreshed")
        assert "r" in {key.key for key in app.screen.query("FooterKey")}


@pytest.mark.slow
@sync
async def test_a_global_tuner_estimates_its_time_and_the_run_says_what_follows_it(
    tmp_path, monkeypatch
) -> None:
    """cmaes runs a fixed budget: its time left is estimated from it; after the last
    iteration the status says what the run does (the report takes seconds), not '0 s left'."""
    said: list[str] = []
    for handler in ("on_tuning_progress", "on_tuning_stage"):
        original = getattr(RunScreen, handler)

        def spy(screen, message, original=original) -> None:
            original(screen, message)
            said.append(screen._status())

        monkeypatch.setattr(RunScreen, handler, spy)
    app = make_app(tmp_path, SAMPLES / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await choose(pilot, "#tuner", "cmaes")
        await type_into(pilot, "#tuner-cmaes--max_evaluations", "60")
        await run_to_results(pilot)
    iterations = [s for s in said if "iteration" in s and "explaining" not in s]
    assert iterations and not any("time left unknown" in s for s in iterations), iterations
    assert all("≈" in s and "left" in s for s in iterations[:-1]), iterations
    assert EXPLAINING in said[-1]  # the last thing said before the results


def footer_cut(pilot: Pilot) -> list[str]:
    """The footer's keys that do not show whole at the terminal's width (the palette's own
    key sits at the right end)."""
    keys = list(pilot.app.screen.query("FooterKey"))
    width = pilot.app.size.width
    palette = [k for k in pilot.app.screen.query("Footer *") if "command-palette" in k.classes]
    limit = min([width, *(k.region.x for k in palette)])
    return [k.description for k in keys if k.region.right > limit or k.region.width == 0]


@sync
async def test_every_footer_key_shows_whole_at_80_columns(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    logs = copy_logs(tmp_path)
    app = make_app(tmp_path, logs)  # the folder: a campaign, whose results have most keys
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the campaign")
        assert footer_cut(pilot) == []
        await open_setup(pilot)
        assert footer_cut(pilot) == [], "set-up"
        assert {"Defaults", "Back", "Help"} <= {
            k.description for k in app.screen.query("FooterKey")
        }
        await type_into(pilot, "#max-iter", "1")
        await run_to_results(pilot)
        assert footer_cut(pilot) == [], "results"
        await pilot.press("h")
        await until(pilot, lambda: isinstance(app.screen, HistoryScreen), "the history")
        await pilot.pause()
        assert footer_cut(pilot) == [], "history"
        app.action_browse()
        await until(pilot, lambda: isinstance(app.screen, OpenScreen), "the open screen")
        assert footer_cut(pilot) == [], "open"


@sync
async def test_a_long_refusal_and_many_recent_logs_leave_the_tree_its_rows(tmp_path) -> None:
    logs = copy_logs(tmp_path)
    recent = RecentFiles(tmp_path / "state")
    for i in range(8):
        recent.add(tmp_path / f"gone-{i}.mcap")
    broken = logs / "broken.mcap"
    broken.write_bytes(b"\x89MCAP0\r\n then the recording stops")
    app = make_app(tmp_path, broken, start_dir=logs)
    async with app.run_test(size=SIZE) as pilot:
        status = app.screen.query_one("#open-status")
        await until(pilot, lambda: status.has_class("-error"), "the refusal")
        await pilot.pause()
        tree = app.screen.query_one(LogTree)
        assert tree.content_region.height >= 5
        assert on_screen(pilot, status)


@sync
async def test_a_campaigns_plot_keeps_its_legend_whole_at_80_columns(tmp_path) -> None:
    logs = copy_logs(tmp_path)
    app = make_app(tmp_path, logs)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await type_into(pilot, "#max-iter", "1")
        results = await run_to_results(pilot)
        await pilot.press("3")
        await pilot.pause()
        plot = results.query_one("#plot-d", Plot)
        shown = plot.render().plain.splitlines()
        assert "planted.mcap" in shown[0] and "…" not in shown[0]
        legend = " ".join(shown[:2])
        assert "━ recorded" in legend and "━ tuned" in legend, shown[:2]


@pytest.mark.slow
@sync
async def test_the_quit_question_counts_every_result_not_exported(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    logs = copy_logs(tmp_path)
    app = make_app(tmp_path, logs / "planted.mcap", max_iter=1)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await run_to_results(pilot)
        for _ in range(2):
            await pilot.press("t")  # tune again
            await until(pilot, lambda: setup_ready(app), "the set-up")
            await run_to_results(pilot)
        await export_path_proposed(pilot)  # the third result exported: two are not
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "back to the results")
        await pilot.press("ctrl+q")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), "the question")
        assert "2 results not exported" in plain(app.screen.query_one("#question", Static))


@pytest.mark.slow
@sync
async def test_the_yaml_export_is_offered_under_its_own_first_free_name(
    tmp_path, monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)
    logs = copy_logs(tmp_path)
    app = make_app(tmp_path, logs / "planted.mcap", max_iter=1)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await run_to_results(pilot)
        assert await export_path_proposed(pilot) == "logs/planted-gd.json"
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "back to the results")
        assert await export_path_proposed(pilot) == "logs/planted-gd-2.json"
        await pilot.press("ctrl+t")  # YAML: no YAML exists, so no -2
        field = app.screen.query_one("#export-path", Input)
        assert field.value == "logs/planted-gd.yaml"


def test_the_results_notes_are_words_not_raw_keys(planted, planted_lm) -> None:
    ml = tune(TuningProblem(planted), "ml")
    notes = " ".join(result_notes(ml, [planted]) + result_notes(planted_lm, [planted]))
    assert "std_weights" not in notes and "inf" not in notes.split()
    assert "nfev" not in notes and "residual evaluations" in notes

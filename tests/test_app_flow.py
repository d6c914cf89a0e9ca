"""The app driven by its keys, on the sample logs and the real engine (fastest backend).

Each test waits for the app's own workers (loading, tuning) to finish or reach
a state before it looks, so the outcome does not depend on the machine's speed.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import pytest
import yaml
from textual.widgets import Input, Select, Static

import lattune_core.tuning as tuning
import lattune_tui.screens.run as run_module
from lattune_core import available_tuners, closed_loop
from lattune_core.components.paper_mpc.settings import WEIGHT_NAMES
from lattune_core.config import TuningConfig, load_config, save_config
from lattune_core.errors import ConfigError
from lattune_core.io import load_drive_log
from lattune_tui.cli import main as cli_main
from lattune_tui.format import sized
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.confirm import ConfirmScreen
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.export import ExportScreen
from lattune_tui.screens.help import HelpScreen
from lattune_tui.screens.open import LogTree, OpenScreen
from lattune_tui.screens.path_prompt import PathPrompt
from lattune_tui.screens.results import ResultsScreen
from lattune_tui.screens.run import RunScreen
from lattune_tui.screens.styled_once import StyledOnce
from lattune_tui.widgets.plot import Plot

from conftest import SAMPLES, fastest_backend
from pilot_helpers import (
    SIZE,
    choose,
    copy_logs,
    footer_actions,
    make_app,
    open_setup,
    plain,
    run_to_results,
    setup_ready,
    sync,
    type_into,
    until,
)


def spy_on_run_screens(monkeypatch: pytest.MonkeyPatch) -> list[RunScreen]:
    """The run screens the app shows, kept for a look after they have been replaced."""
    screens: list[RunScreen] = []
    on_mount = RunScreen.on_mount

    def spy(self: RunScreen) -> None:
        screens.append(self)
        on_mount(self)

    monkeypatch.setattr(RunScreen, "on_mount", spy)
    return screens


@sync
async def test_open_change_bound_run_see_cost_fall_export(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    runs = spy_on_run_screens(monkeypatch)
    logs = copy_logs(tmp_path)
    app = make_app(tmp_path, start_dir=logs)
    async with app.run_test(size=SIZE) as pilot:
        tree = app.screen.query_one(LogTree)
        await until(pilot, lambda: len(tree.root.children) == 2, "the directory tree")
        await pilot.press("down", "down", "enter")  # planted.mcap, then test_track.mcap
        setup = await open_setup(pilot)
        assert Path(setup.drives[0].source).name == "test_track.mcap"
        await type_into(pilot, "#w_d-upper", "1000")
        await choose(pilot, "#tuner", "ml")
        await type_into(pilot, "#max-iter", "2")
        results = await run_to_results(pilot)
        (run,) = runs
        assert len(run.start_runs) == 1 and run.history[0][0] == 0
        assert [h[0] for h in run.history[1:]] == [1, 2]
        result = results.result
        assert result.method == "ml" and result.iterations == 2 and not result.interrupted
        assert result.cost_final < 0.9 * result.cost_initial  # the cost falls
        assert results.config.bounds.p_max[0] == 1000
        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export screen")
        assert app.screen.query_one("#export-path", Input).value == "logs/test_track-ml.json"
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "back to the results")
        document = json.loads((logs / "test_track-ml.json").read_text())  # next to the log
        assert document["weights"] == dict(zip(WEIGHT_NAMES, result.weights.tolist(), strict=True))
        assert document["config"]["weights"]["upper"]["w_d"] == 1000
        assert document["tuner"] == "ml" and document["interrupted"] is False
        assert app.screen.exported == Path("logs/test_track-ml.json")
        assert app.session.unexported == 0 and app.session.export_dir == logs
        await pilot.press("e")  # the next export starts beside the last, under a free name
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export screen")
        assert app.screen.query_one("#export-path", Input).value == "logs/test_track-ml-2.json"
    assert RecentFiles(tmp_path / "state").load()[0] == logs.resolve() / "test_track.mcap"


@pytest.mark.slow
@sync
async def test_every_registered_tuner_runs_from_the_app(tmp_path, planted_path) -> None:
    """One app, every registered tuner in turn, each tuned again from the last one's results
    (an app per tuner started the same app, opened the same log six times).

    A slow end-to-end check (25 s, once in CI). Every day, the other journeys run lm, gd,
    ml and cmaes from the app, set ukf up, and run a tuner the app has never heard of.
    """
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        for name in available_tuners():
            await choose(pilot, "#tuner", name)
            assert setup.query_one(f"#tuner-{name}").display, name
            # Two iterations lower the cost for most tuners; the UKF's first checkpoints may
            # not, so it runs its one pass over the drive (3 s on planted).
            await type_into(pilot, "#max-iter", "" if name == "ukf" else "2")
            results = await run_to_results(pilot)
            result = results.result
            assert result.method == name
            assert result.iterations > 0 and result.evaluations > 1, name  # it did some work...
            assert result.cost_final < result.cost_initial, name  # ...and found better weights
            assert app.session.config.tuner == name
            await pilot.press("t")  # tune again, with the next tuner
            await until(pilot, lambda: setup_ready(app), "the set-up")
            setup = app.screen


@pytest.mark.slow
@sync
async def test_stop_mid_run_keeps_the_best_weights(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    logs = copy_logs(tmp_path)
    app = make_app(tmp_path, logs / "test_track.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await type_into(pilot, "#tuner-gd--tolerance", "0")  # never converges by itself
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, RunScreen), "the run screen")
        run = app.screen
        await until(pilot, lambda: run.latest is not None, "the first iteration")
        await pilot.press("s")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "the results")
        result = app.screen.result
        assert result.interrupted and "stopped by the user" in result.message
        assert result.cost_final <= result.cost_initial
        assert result.iterations >= 1
        assert "interrupted" in str(app.screen.query_one("#results-summary").render())
        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export screen")
        await pilot.press("ctrl+t")  # JSON -> YAML
        assert app.screen.query_one("#export-path", Input).value == "logs/test_track-gd.yaml"
        assert app.screen.query_one("#format-yaml").value
        assert not app.screen.query_one("#format-json").value
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "back to the results")
    params = yaml.safe_load((logs / "test_track-gd.yaml").read_text())
    written = params["lateral_planner"]["ros__parameters"]
    assert list(written.values()) == pytest.approx(result.weights.tolist(), rel=1e-12)


@sync
async def test_a_bad_file_shows_the_loaders_message_in_place(tmp_path, planted_path) -> None:
    """The message as the loader wrote it: brackets in it are text, not markup (the hint
    for Apollo records, ``pip install -e '…[apollo]'``, lost its extra that way)."""
    bad = tmp_path / "broken[apollo].mcap"
    bad.write_bytes(b"this is not an MCAP file")
    with pytest.raises(Exception) as raised:
        load_drive_log(bad)
    app = make_app(tmp_path, bad)
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        assert isinstance(screen, OpenScreen)
        status = screen.query_one("#open-status")
        await until(pilot, lambda: "loading" not in str(status.render()), "the load to fail")
        assert str(raised.value) in str(status.render())
        assert status.has_class("-error") and status.display
        assert screen.damaged is None  # not damage: nothing to offer but another file
        assert "Use intact parts" not in footer_actions(pilot)
        screen.query_one("#path", Input).focus()
        await pilot.press(*str(planted_path), "enter")
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the good file")
        assert not status.display


@sync
async def test_a_typed_bag_folder_opens_as_the_bag_another_folder_shows_in_the_tree(
    tmp_path,
) -> None:
    """A rosbag2 folder is one log, as on the command line: typing sample_logs/nav2_twin
    re-rooted the tree at it (one .mcap inside) instead of opening the bag."""
    app = make_app(tmp_path, None)
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        assert isinstance(screen, OpenScreen)
        tree = screen.query_one("#tree", LogTree)
        screen.query_one("#path", Input).focus()
        await pilot.press(*str(SAMPLES / "autoware"), "enter")  # a node's files, no bag
        await pilot.pause()
        assert Path(tree.path) == (SAMPLES / "autoware").resolve()
        assert isinstance(app.screen, OpenScreen)
        screen.query_one("#path", Input).value = ""
        screen.query_one("#path", Input).focus()
        await pilot.press(*str(SAMPLES / "nav2_twin"), "enter")
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the bag's drive")
        assert Path(app.session.log).resolve() == (SAMPLES / "nav2_twin").resolve()


@sync
async def test_an_apollo_record_is_in_the_tree_and_opens_from_it(tmp_path) -> None:
    """The tree listed .mcap files alone: an Apollo record, which lattune-tui RECORD and
    --batch open, could not be found or marked in it, nor a folder of a split recording's
    parts. Both are listed now; the record marks and opens."""
    drives = tmp_path / "drives"
    (drives / "split").mkdir(parents=True)
    shutil.copyfile(SAMPLES / "apollo_lqr.record", drives / "apollo_lqr.record")
    shutil.copyfile(SAMPLES / "apollo_lqr.record", drives / "split" / "drive.record.00000")
    (drives / "notes.txt").write_text("not a log")
    app = make_app(tmp_path, None, start_dir=drives)
    async with app.run_test(size=SIZE) as pilot:
        tree = app.screen.query_one("#tree", LogTree)
        await until(pilot, lambda: len(tree.root.children) == 2, "the tree's entries")
        assert sorted(Path(n.data.path).name for n in tree.root.children) == [
            "apollo_lqr.record",
            "split",
        ]
        record = next(n for n in tree.root.children if not n.allow_expand)
        tree.focus()
        tree.move_cursor(record)
        await pilot.press("m")
        assert tree.marked == [drives / "apollo_lqr.record"]
        await pilot.press("enter")
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the record's drive")
        assert Path(app.session.log).name == "apollo_lqr.record"


@pytest.mark.slow
@sync
async def test_a_log_with_a_gap_is_tuned_on_both_segments(tmp_path, monkeypatch, bad_logs):
    monkeypatch.chdir(tmp_path)
    runs = spy_on_run_screens(monkeypatch)
    shutil.copyfile(bad_logs / "gap.mcap", tmp_path / "gap.mcap")
    app = make_app(tmp_path, tmp_path / "gap.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the drive summary")
        drive = app.screen
        assert len(drive.drives) == 2 == len(app.session.drives)
        summary = plain(drive.query_one("#summary", Static))
        # totals over the segments: 3.92 s and 50 samples on either side of the gap
        assert "segments 2 duration 7.84 s samples 100 interval 0.08 s" in summary
        notes = str(drive.query_one("#drive-notes-text").render())
        assert "split at a gap of 2.080 s between sample 49 (t=3.920 s)" in notes
        assert "segment 2 of 2: samples 50..99 of the log" in notes
        assert "gap.mcap" not in notes  # the summary names the file once
        setup = await open_setup(pilot)
        assert setup.drives == app.session.drives
        await type_into(pilot, "#max-iter", "1")
        results = await run_to_results(pilot)
        (run,) = runs
        assert len(run.start_runs) == 2
        assert run.history[0][1] == sum(r.cost for r in run.start_runs)
        result = results.result
        assert len(result.runs_initial) == 2 == len(result.runs_final)
        assert result.cost_initial == pytest.approx(run.history[0][1], rel=1e-12)
        assert result.cost_final <= result.cost_initial
        deviations = plain(results.query_one("#results-deviations", Static))
        assert f"cost J {sized(result.cost_initial)} " in deviations
        assert "sums over the 2 segments" in deviations
        assert "segment 2 of 2" in str(results.query_one("#results-notes-text").render())
        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export screen")
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "back to the results")
    document = json.loads((tmp_path / "gap-gd.json").read_text())
    log = document["log"]
    assert log["segments"] == 2 and log["samples"] == 100
    assert log["duration_s"] == pytest.approx(7.84)
    assert any("split at a gap of 2.080 s" in note for note in log["notes"])
    assert document["cost_initial"] == pytest.approx(result.cost_initial, rel=1e-12)


@sync
async def test_a_damaged_log_is_opened_without_its_damage_only_when_asked(tmp_path, bad_logs):
    app = make_app(tmp_path, bad_logs / "crc_mismatch.mcap")
    async with app.run_test(size=SIZE) as pilot:
        screen = app.screen
        status = screen.query_one("#open-status")
        await until(pilot, lambda: status.has_class("-error"), "the load to fail")
        text = str(status.render())
        assert "chunk at byte 4585 is damaged: crc validation failed" in text
        assert "between intact samples 39 (t=3.120 s) and 40 (t=4.800 s)" in text
        assert "refusing to tune on a damaged log" in text
        assert "use_intact" not in text and "--use-intact" not in text and "Python" not in text
        assert "^o: tune on the intact parts only" in text
        await until(pilot, lambda: "Use intact parts" in footer_actions(pilot), "the footer key")
        assert app.session.drives == ()  # nothing is loaded until the user asks
        await pilot.press("ctrl+o")
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the intact parts")
        assert len(app.screen.drives) == 2
        notes = str(app.screen.query_one("#drive-notes-text").render())
        assert "chunk at byte 4585 is damaged" in notes and "its samples are left out" in notes
        assert "segment 2 of 2: samples 40..79 of the log" in notes
        assert screen.damaged is None and not status.display
        await pilot.press("o")
        await until(pilot, lambda: app.screen is screen, "the open screen")
        assert "Use intact parts" not in footer_actions(pilot)


@sync
async def test_a_lower_bound_above_the_upper_one_is_refused(tmp_path, planted_path) -> None:
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        await type_into(pilot, "#w_theta-lower", "200000")
        status = str(setup.query_one("#weights-status").render())
        assert "w_theta: lower (200000) must be below upper (100000)" in status
        assert setup.query_one("#w_theta-lower").has_class("-error")
        assert setup.query_one("#w_theta-upper").has_class("-error")
        assert "w_theta: lower" in str(setup.query_one("#setup-status").render())
        await pilot.press("ctrl+r")
        await pilot.pause(0.2)
        assert app.screen is setup
        await type_into(pilot, "#w_theta-lower", "0.001")
        assert not setup.query_one("#w_theta-lower").has_class("-error")
        assert "ready" in str(setup.query_one("#setup-status").render())


@pytest.mark.slow
@sync
async def test_leaving_the_setup_keeps_its_edits(tmp_path, planted_path, test_track_path) -> None:
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await type_into(pilot, "#w_d-start", "4.5")
        await type_into(pilot, "#max-iter", "7")
        await pilot.press("escape")
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the drive summary")
        setup = await open_setup(pilot)
        assert setup.query_one("#w_d-start", Input).value == "4.5"
        await pilot.press("escape")  # and another log starts from the same set-up
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the drive summary")
        await pilot.press("o")
        await until(pilot, lambda: isinstance(app.screen, OpenScreen), "the open screen")
        app.screen.query_one("#path", Input).focus()
        await pilot.press(*str(test_track_path), "enter")
        setup = await open_setup(pilot)
        assert Path(setup.drives[0].source).name == "test_track.mcap"
        assert setup.query_one("#w_d-start", Input).value == "4.5"
        assert setup.query_one("#max-iter", Input).value == "7"


@pytest.mark.slow
@sync
async def test_export_onto_an_existing_file_asks_first(tmp_path, monkeypatch, planted_path) -> None:
    monkeypatch.chdir(tmp_path)
    target = tmp_path / "planted-gd.json"
    target.write_text("keep me\n")
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await type_into(pilot, "#max-iter", "1")
        results = await run_to_results(pilot)
        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export screen")
        export = app.screen
        await type_into(pilot, "#export-path", str(target))
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), "the overwrite question")
        await pilot.press("n")
        await until(pilot, lambda: app.screen is export, "back to the export screen")
        assert target.read_text() == "keep me\n"
        assert "existing file is kept" in str(export.query_one("#export-status").render())
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), "the question again")
        await pilot.press("y")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "the results")
    document = json.loads(target.read_text())
    assert list(document["weights"].values()) == results.result.weights.tolist()


@pytest.mark.slow
@sync
async def test_config_saved_by_the_app_is_what_batch_reads(tmp_path, planted_path) -> None:
    saved = tmp_path / "lattune.toml"
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        await type_into(pilot, "#w_kappa-start", "0.25")
        await choose(pilot, "#tuner", "ukf")
        await type_into(pilot, "#tuner-ukf--checkpoints", "4")
        await type_into(pilot, "#planner--horizon", "15")
        await type_into(pilot, "#max-iter", "3")
        setup.query_one("#w_kappa_dot-hold").focus()
        await pilot.press("space")
        held = set(TuningConfig().held) ^ {"w_kappa_dot"}
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, PathPrompt), "the path prompt")
        await type_into(pilot, "#prompt-path", str(saved))
        await pilot.press("enter")
        await until(pilot, saved.is_file, "the saved config")
        config = load_config(saved)
        assert config.tuner == "ukf" and config.backend == fastest_backend()
        assert config.bounds.p0[2] == 0.25
        assert config.held == tuple(name for name in WEIGHT_NAMES if name in held)
        assert config.planner.horizon == 15 and config.options_for("ukf").checkpoints == 4
        assert config.max_iter == 3
        # and back: a config written elsewhere shows up in every field
        other = tmp_path / "other.toml"
        save_config(other, dataclasses.replace(config, tuner="gd", held=(), max_iter=9))
        await pilot.press("ctrl+l")
        await until(pilot, lambda: isinstance(app.screen, PathPrompt), "the path prompt")
        await type_into(pilot, "#prompt-path", str(other))
        await pilot.press("enter")
        await until(pilot, lambda: setup.query_one("#tuner", Select).value == "gd", "the load")
        assert setup.query_one("#w_kappa-start", Input).value == "0.25"
        assert setup.query_one("#planner--horizon", Input).value == "15"
        assert setup.query_one("#max-iter", Input).value == "9"
        assert not any(setup.query_one(f"#{name}-hold").value for name in WEIGHT_NAMES)
        assert app.session.config.to_dict() == load_config(other).to_dict()  # all of it
    out = tmp_path / "batch.json"
    assert cli_main(["--batch", str(planted_path), "--config", str(saved), "--out", str(out),
                     "--max-iter", "1"]) == 0  # fmt: skip
    document = json.loads(out.read_text())
    assert document["tuner"] == "ukf" and document["config"]["planner"]["horizon"] == 15


@pytest.mark.slow
@sync
async def test_help_and_palette_offer_every_action(tmp_path, planted_path) -> None:
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the drive summary")
        titles = [command.title for command in app.get_system_commands(app.screen)]
        assert {"Set up", "Open log", "Help", "Quit"} <= set(titles)
        await pilot.press("question_mark")
        await until(pilot, lambda: isinstance(app.screen, HelpScreen), "help")
        actions = {description for _, description in app.screen.rows}
        assert {"Set up", "Open log", "Help"} <= actions
        await pilot.press("escape")
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "help to close")
        setup = await open_setup(pilot)
        field = setup.focused
        assert isinstance(field, Input) and field.value == "3.443"
        await pilot.press("question_mark")  # opens help, and is not typed into the field
        await until(pilot, lambda: isinstance(app.screen, HelpScreen), "help on the set-up")
        assert ("^r", "Run") in app.screen.rows
        await pilot.press("question_mark")
        await until(pilot, lambda: app.screen is setup, "help to close")
        assert field.value == "3.443" and setup.focused is field
        await pilot.press("f1")
        await until(pilot, lambda: isinstance(app.screen, HelpScreen), "help by F1")
        await pilot.press("escape")
        await until(pilot, lambda: app.screen is setup, "help to close")
        titles = [command.title for command in app.get_system_commands(app.screen)]
        assert titles.count("Quit") == 1


@sync
async def test_the_layout_follows_the_terminal_size(tmp_path, planted_path) -> None:
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        assert setup.has_class("-narrow")
        await pilot.resize_terminal(130, 40)
        await until(pilot, lambda: setup.has_class("-wide"), "the wide layout", timeout=5)
        main = setup.query_one("#setup-main")
        planner = setup.query_one("#planner-box")
        assert planner.region.x > main.region.x and planner.region.y == main.region.y


@pytest.mark.slow
@sync
async def test_each_screen_is_styled_once_as_it_opens(tmp_path, planted_path) -> None:
    """Its widgets are styled as they mount, with the width class already on the screen;
    no restyle of a whole screen follows (on the set-up screen each took 0.1 to 0.3 s of
    the UI thread, and there were two). The snapshots show the styles are the same."""
    app = make_app(tmp_path, planted_path)
    restyled: list[object] = []
    update_styles = app.update_styles

    def recording(node: Any, animate: bool = True) -> None:
        restyled.append(node)
        update_styles(node, animate=animate)

    app.update_styles = recording  # type: ignore[method-assign]
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        assert setup.has_class("-narrow")
        await pilot.press("f1")
        await until(pilot, lambda: isinstance(app.screen, HelpScreen), "the help")
        await pilot.press("escape")
        await until(pilot, lambda: app.screen is setup, "the set-up again")
        await run_to_results(pilot)
        # the app's screens (Textual's own first screen, empty, is restyled as ever)
        assert [type(node).__name__ for node in restyled if isinstance(node, StyledOnce)] == []


@dataclass(frozen=True)
class DummyOptions:
    """Options of a tuner the app has never heard of."""

    steps: int = field(default=2, metadata={"help": "how many steps to take"})
    shrink: float = 0.5
    note: str = "hello"
    flags: tuple[float, float] = (1.0, 2.0)
    loud: bool = False
    mood: Literal["calm", "wild"] = field(default="calm", metadata={"help": "how it steps"})


def dummy_run(
    session: tuning.TuningSession, opts: DummyOptions
) -> tuple[tuning.Status, str, dict[str, Any]]:
    q = session.q0.copy()
    for _ in range(opts.steps):
        q = q * opts.shrink
        session.report(session.cost(q), q)
    return tuning.Status.DONE, f"dummy done ({opts.note})", {"shrink": opts.shrink}


@pytest.mark.slow
@sync
async def test_a_newly_registered_tuner_appears_and_runs(tmp_path, monkeypatch, planted_path):
    spec = tuning.TunerSpec(
        "dummy", "a tuner added after the app was written", DummyOptions, dummy_run
    )
    monkeypatch.setitem(tuning.TUNERS, "dummy", spec)
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        await choose(pilot, "#tuner", "dummy")
        form = setup.query_one("#tuner-dummy")
        assert {i.id for i in form.query(Input)} == {
            "tuner-dummy--steps", "tuner-dummy--shrink", "tuner-dummy--note", "tuner-dummy--flags"
        }  # fmt: skip
        mood = form.query_one("#tuner-dummy--mood", Select)  # a choice: its values, no typing
        assert [str(option[0]) for option in mood._options] == ["calm", "wild"]
        helps = [str(h.render()) for h in form.query(".option-help")]
        assert "how many steps to take" in helps and "how it steps" in helps  # beside each
        await pilot.press("question_mark")
        await until(pilot, lambda: isinstance(app.screen, HelpScreen), "help")
        assert "**mood** (calm / wild): how it steps" in app.screen.topic  # and in help
        await pilot.press("escape")
        await until(pilot, lambda: app.screen is setup, "the set-up")
        await type_into(pilot, "#tuner-dummy--steps", "3")
        await type_into(pilot, "#tuner-dummy--note", "from the form")
        await choose(pilot, "#tuner-dummy--mood", "wild")
        results = await run_to_results(pilot)
        assert results.result.method == "dummy" and results.result.iterations == 3
        assert results.result.message == "dummy done (from the form)"
        assert results.result.options["mood"] == "wild"
        assert "shrink: 0.5" in str(results.query_one("#results-notes-text").render())


def fake_tune(count: int, *, block: bool = False) -> Callable[..., Any]:
    """A stand-in for the engine's tune that reports ``count`` iterations at once."""

    def run(problem, method, options, *, callback, stop: threading.Event, on_start, **_):
        drive = problem.drives[0]
        start = closed_loop(drive, problem.settings, problem.bounds.p0, backend="fast")
        on_start([start])
        weights = problem.bounds.p0
        for i in range(1, count + 1):
            callback(tuning.IterationInfo(i, 10.0 / i, weights, 10.0 / i, weights, i, 0.1 * i))
        if block:
            stop.wait(30)
        if method == "broken":
            raise ConfigError("the planner fails with the start weights: sample 3 (t = 0.30 s)")
        return tuning.TuningResult(
            method=method, weights=weights, initial_weights=weights,
            cost_initial=start.cost, cost_final=start.cost,
            deviations_initial=start.deviations, deviations_final=start.deviations,
            status=tuning.Status.STOPPED if stop.is_set() else tuning.Status.DONE,
            message="fake", nit=count, nfev=count, njev=0, wall_s=0.1, history=[],
            runs_initial=[start], runs_final=[start], options={},
        )  # fmt: skip

    return run


@sync
async def test_progress_is_coalesced_into_few_redraws(tmp_path, monkeypatch, planted_path) -> None:
    """2000 iterations arrive between two ticks of the redraw timer: they are drawn once.

    The timer is stopped (an interval no test outlasts) and ticked by hand, so the
    count does not depend on the machine's speed.
    """
    monkeypatch.setattr(tuning, "tune", fake_tune(2000, block=True))
    monkeypatch.setattr(run_module, "REDRAW_S", 3600.0)
    redraws = []
    original = RunScreen.redraw
    monkeypatch.setattr(RunScreen, "redraw", lambda self: (redraws.append(1), original(self)))
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, RunScreen), "the run screen")
        run = app.screen
        await until(pilot, lambda: len(run.history) == 2001, "every iteration to arrive")
        assert len(redraws) == 1 and run.shown_iteration == 0  # only the first draw, at mount
        run.flush()  # one tick of the timer
        assert len(redraws) == 2 and run.shown_iteration == 2000
        run.flush()  # nothing new: nothing drawn
        assert len(redraws) == 2
        plot = run.query_one("#plot-cost", Plot)
        await pilot.press("l")
        assert plot.log_y
        await pilot.press("s")
        await until(pilot, lambda: run.result is not None, "the stopped result")
        run.flush()
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "the results")
        assert app.screen.result.interrupted


@sync
async def test_a_failing_run_is_reported_and_left(tmp_path, monkeypatch, planted_path) -> None:
    monkeypatch.setattr(tuning, "tune", fake_tune(0))
    monkeypatch.setitem(tuning.TUNERS, "broken", dataclasses.replace(tuning.TUNERS["gd"]))
    app = make_app(tmp_path, planted_path, tuner="broken")
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, RunScreen), "the run screen")
        run = app.screen
        await until(pilot, lambda: run.failed is not None, "the failure")
        await pilot.pause(0.3)
        assert "planner fails with the start weights" in str(run.query_one("#run-status").render())
        await pilot.press("escape")
        await until(pilot, lambda: app.screen is setup, "back to the set-up")


@sync
async def test_no_color_plots_tell_series_apart_by_marker(tmp_path, monkeypatch, planted_path):
    monkeypatch.setenv("NO_COLOR", "1")
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the drive summary")
        await pilot.pause()
        assert app.no_color
        text = str(app.screen.query_one("#plot-d", Plot).render())
        assert "• recorded" in text and text.count("•") > 20
        assert "⣿" not in text and not any("\u2800" <= c <= "\u28ff" for c in text)

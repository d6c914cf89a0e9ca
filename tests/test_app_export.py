"""Where and how the app exports: a component's own file with no parameter file given is
written into the defaults file it ships; the first export and the saved config land in the
user's folders, never in lattune's own sample logs or repository; the format of the last
export is the next one's, across a restart too."""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console
from textual.widgets import Input, Static

from lattune_core import DriveLog, TuningResult
from lattune_core.components import get_component
from lattune_core.config import TuningConfig
from lattune_core.tuning import Status
from lattune_tui.screens.export import ExportScreen
from lattune_tui.screens.path_prompt import PathPrompt
from lattune_tui.screens.results import ResultsScreen

from conftest import ROOT, SAMPLES
from pilot_helpers import SIZE, burst, make_app, open_setup, run_to_results, sync, until


def tuned_by_hand(component: str, drive: DriveLog) -> TuningResult:
    """A result of ``component`` whose free parameters moved off their defaults (the
    export is a function of the result: no run is needed to check what it writes)."""
    spec = get_component(component)
    free = np.array([name not in spec.held_default for name in spec.weight_names])
    weights = np.where(free, 1.5 * spec.p0 + 0.125, spec.p0)
    return TuningResult(
        method="lm",
        weights=weights,
        initial_weights=spec.p0.copy(),
        cost_initial=2.0,
        cost_final=1.0,
        deviations_initial={"d": 2.0},
        deviations_final={"d": 1.0},
        status=Status.DONE,
        message="done",
        nit=1,
        nfev=3,
        njev=1,
        wall_s=0.1,
        history=[(1, 1.0, 1.0)],
        runs_initial=[],
        runs_final=[],
        options={},
        simulation={"component": component},
    )


def screen_lines(app) -> list[str]:
    """The screen as the terminal shows it, line by line."""
    width, height = app.size
    console = Console(width=width, height=height, file=io.StringIO(), record=True)
    console.print(app.screen._compositor.render_update(full=True))
    return console.export_text().splitlines()


@pytest.mark.parametrize(
    ("component", "shipped"),
    [
        ("autoware_mpc", "Autoware's shipped lateral_controller_defaults.param.yaml"),
        ("apollo_lqr", "Apollo's shipped control_conf.pb.txt"),
    ],
)
@sync
async def test_with_no_params_file_the_components_shipped_file_is_the_template(
    tmp_path, planted, component, shipped
) -> None:
    result = tuned_by_hand(component, planted)
    config = TuningConfig(component=component)  # the set-up's params field left blank
    assert config.params is None
    app = make_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        await app.push_screen(ExportScreen(result, [planted], config, directory=tmp_path))
        suffix = get_component(component).file_format().suffixes[0]
        row = next(line for line in screen_lines(app) if "JSON result" in line)
        assert f"its own {suffix}" in row  # the three formats whole on one row at 80 columns
        await pilot.press("ctrl+t", "ctrl+t")  # JSON, YAML, its own file
        screen = app.screen
        assert screen.query_one("#format-param").value
        # the one format pressed: after two quick presses JSON stayed pressed too (tmux)
        assert not screen.query_one("#format-json").value
        assert not screen.query_one("#format-yaml").value
        row = next(line for line in screen_lines(app) if "JSON result" in line)
        assert row.count("(•)") == 1, row
        preview = str(screen.query_one("#preview", Static).render())
        assert f"started from {shipped}" in preview and "--params" not in preview
        path = Path(screen.query_one("#export-path", Input).value)
        await pilot.press("ctrl+s")
        await until(pilot, lambda: not isinstance(app.screen, ExportScreen), "the write")
    settings, values = get_component(component).file_format().read(tmp_path / path.name)
    assert settings == get_component(component).settings()  # the rest is the defaults
    assert values == {n: result.parameters[n] for n in values}  # with the tuned values in


@sync
async def test_the_last_format_is_the_one_pressed_and_stays_alone(tmp_path) -> None:
    """Opened from the results in the last export's format (Apollo's own file), the row
    showed JSON pressed too, "(•) JSON result  ( ) ROS 2 YAML  (•) its own .pb.txt" (seen in
    tmux): the offered format was pressed at mount, before the RadioSet's own mount."""
    app = make_app(tmp_path, SAMPLES / "apollo_lqr.record", component="apollo_lqr", max_iter=1)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await run_to_results(pilot)
        app.session.export_format = "param"
        app.screen.export_format = "param"
        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export")
        screen = app.screen
        for pressed in ("param", "yaml", "json"):  # ctrl+t twice at once, as typed
            await pilot.pause()
            values = {f: screen.query_one(f"#format-{f}").value for f in screen.formats}
            assert values == {f: f == pressed for f in screen.formats}, (pressed, values)
            row = next(line for line in screen_lines(app) if "JSON result" in line)
            assert row.count("(•)") == 1, row
            await burst(pilot, [("ctrl+t", None), ("ctrl+t", None)])


@sync
async def test_the_first_export_goes_to_the_working_directory_in_the_last_format(
    tmp_path, monkeypatch
) -> None:
    """The log is lattune's own sample: the export goes to the directory the app was started
    in, not into sample_logs/; the format chosen is offered again, after a restart too."""
    monkeypatch.chdir(tmp_path)
    app = make_app(tmp_path, SAMPLES / "planted.mcap", max_iter=1)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await run_to_results(pilot)
        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export screen")
        field = app.screen.query_one("#export-path", Input)
        assert field.value == "planted-gd.json"
        await pilot.press("ctrl+t", "ctrl+s")  # as YAML
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "back to the results")
        assert (tmp_path / "planted-gd.yaml").is_file()
        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export screen")
        assert app.screen.query_one("#export-path", Input).value == "planted-gd-2.yaml"
    again = make_app(tmp_path, SAMPLES / "planted.mcap")
    assert again.session.export_format == "yaml"


@sync
async def test_the_config_is_saved_outside_the_repository_it_was_started_in(
    tmp_path, monkeypatch
) -> None:
    """Started in the repository on its sample log: the config goes home, not into the clone."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(ROOT)
    logs = tmp_path / "logs"
    logs.mkdir()
    shutil.copyfile(SAMPLES / "planted.mcap", logs / "planted.mcap")
    app = make_app(tmp_path, SAMPLES / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, PathPrompt), "the save prompt")
        assert app.screen.query_one("#prompt-path", Input).value == "~/lattune.toml"
        await pilot.press("escape")
    assert app.session.export_folder == home  # the log's and the start's folders are lattune's
    app.session.log = logs / "planted.mcap"  # a log of the user's: its exports go beside it
    assert app.session.export_folder == logs
    app.session.log = ROOT / "my_logs" / "drive.mcap"  # the user's folder inside the clone
    assert app.session.export_folder == ROOT / "my_logs"

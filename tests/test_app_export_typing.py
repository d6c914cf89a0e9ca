"""The export screen keeps every key typed into its path while the format follows the path.

Two ways keys were lost, seen in tmux at 80x24 (Ctrl+T, erase the path, type
``/tmp/x/out/tt.yaml`` fast): Backspaces ran as App bindings after the characters
typed behind them had been inserted, and deleted those instead of the old path
(the Field now runs its own bindings in turn); and the format buttons' own
moves sent a RadioSet.Changed that could be taken for the user's choice of
format and rename the file under the typing (only a button the user presses
renames it now).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from textual import events
from textual.keys import _character_to_key
from textual.widgets import Input

from lattune_core import TuningProblem, tune
from lattune_core.config import TuningConfig
from lattune_tui.screens.export import ExportScreen

from conftest import fastest_backend
from pilot_helpers import SIZE, make_app, sync


@pytest.fixture(scope="module")
def tuned(planted):
    return tune(TuningProblem(planted, backend=fastest_backend()), "gd", {"max_iter": 1})


async def open_export(pilot, tuned, planted, directory: Path) -> Input:
    config = TuningConfig(backend=fastest_backend())
    await pilot.app.push_screen(ExportScreen(tuned, [planted], config, directory=directory))
    await pilot.pause()
    return pilot.app.screen.query_one("#export-path", Input)


def burst(app, keys: list[str], text: str = "") -> None:
    """Keys, then characters, as a terminal delivers fast typing: read together, queued back
    to back (Pilot's press waits for each key to be handled, as no typist does)."""
    for key in [*keys, *text]:
        char = key if len(key) == 1 else None
        name = _character_to_key(key) if char is not None and not key.isalnum() else key
        event = events.Key(name, char)
        event.set_sender(app)
        app.post_message(event)


@pytest.mark.slow
@sync
async def test_a_path_typed_key_by_key_across_format_flips_is_kept(
    tuned, planted, tmp_path, monkeypatch
):
    """Relative paths, short to type: a key costs Pilot two idle polls, and the absolute
    paths under pytest's tmp_path (150 keys there and back) took 30 s of the suite."""
    monkeypatch.chdir(tmp_path)
    app = make_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        field = await open_export(pilot, tuned, planted, Path("."))
        await pilot.press("ctrl+t")  # JSON -> YAML
        assert field.value == "planted-gd.yaml"
        # erased key by key (YAML -> JSON as the extension goes), then a path that is
        # JSON until its last key makes it YAML
        await pilot.press("end", *["backspace"] * len(field.value))
        assert field.value == ""
        typed = "x/out/tt.yaml"
        for key in typed:
            await pilot.press(key)
        assert field.value == typed
        assert app.screen.query_one("#format-yaml").value
        assert app.screen.query_one("#node-row").display
        # the user's own choice of format still renames the file
        await pilot.click("#format-json")
        await pilot.pause()
        assert field.value == "x/out/tt.json"


@sync
async def test_keys_typed_before_the_format_buttons_caught_up_are_kept(tuned, planted, tmp_path):
    """A burst through two flips: YAML at its seventh key, JSON again at its eighth."""
    app = make_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        field = await open_export(pilot, tuned, planted, tmp_path)
        await pilot.press("end", "ctrl+u")
        typed = str(tmp_path / "cfg.yaml") + "_old/out.json"
        burst(app, [], typed)
        await pilot.pause(0.5)
        assert field.value == typed
        assert app.screen.query_one("#format-json").value


@sync
async def test_a_held_backspace_then_fast_typing_deletes_the_old_path_only(
    tuned, planted, tmp_path
):
    """Backspaces beyond the old path's length, then the new path, all in one burst."""
    app = make_app(tmp_path)
    async with app.run_test(size=SIZE) as pilot:
        field = await open_export(pilot, tuned, planted, tmp_path)
        await pilot.press("ctrl+t", "end")
        typed = str(tmp_path / "x" / "out" / "tt.yaml")
        burst(app, ["backspace"] * (len(field.value) + 7), typed)
        await pilot.pause(0.5)
        assert field.value == typed
        assert app.screen.query_one("#format-yaml").value

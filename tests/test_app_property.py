"""Random sequences of the app's keys never crash it (hypothesis, through Pilot, on real logs).

Each example opens a sample log in a fresh app (its own state directory) and
presses up to 30 keys drawn from every binding the screens offer, plus the keys
that move and answer; the app must still be running, with its screens intact.
Runs are capped at two iterations (a reset to the defaults lifts the cap: the
tuners then stop by their own rules, a few seconds at most on these logs).
A second test starts a run first and lets it end halfway through the keys.
The everyday run presses 8 sequences (and 2 around a run), each a fresh app; CI's slow run
(``-m slow``) presses 50 (and 10). ``LATTUNE_APP_SEQUENCES=N`` runs N instead of 50 (and N/5).
"""

from __future__ import annotations

import asyncio
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from lattune_core.config import TuningConfig
from lattune_tui.app import LattuneApp
from lattune_tui.history import History
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.open import OpenScreen

from conftest import fastest_backend
from pilot_helpers import copy_logs, until

SEQUENCES = int(os.environ.get("LATTUNE_APP_SEQUENCES", "50"))
# the sequences per run: a few every day, all of them once in CI (-m slow)
COUNTS = pytest.mark.parametrize(
    "count", [8, pytest.param(SEQUENCES, marks=pytest.mark.slow)], ids=["few", "all"]
)

# Every screen's bindings (drive, set-up, run, results, export, history, compare, the
# marked logs' roles, dialogs), the help keys, and the keys that move, type and answer.
# Left out: the ones that leave the app or open Textual's own palette (whose Quit would
# end it).
KEYS = [
    *"seothcwabl1234ynxmvg",
    "space", "enter", "escape", "tab", "shift+tab", "up", "down", "backspace",
    "ctrl+r", "ctrl+s", "ctrl+l", "ctrl+t", "ctrl+g", "ctrl+o",
    "f1", "question_mark", "f2", "f3", "f4", "f5",
]  # fmt: skip


async def press_all(logs: Path, state: Path, keys: list[str], *, run_midway: bool = False) -> None:
    """Press ``keys`` at 80×24; ``run_midway``: a run is started first and held until half
    the keys are pressed, then let go to end (or be stopped) while the rest are pressed."""
    app = LattuneApp(
        logs / "planted.mcap",
        TuningConfig(backend=fastest_backend(), max_iter=2),
        start_dir=logs,
        recent=RecentFiles(state),
        history=History(state),
    )
    async with app.run_test(size=(80, 24)) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the drive summary")
        half = len(keys) // 2 if run_midway else -1
        if run_midway:
            await until(pilot, app.planner_ready.is_set, "the planner")
            app.planner_ready.clear()  # the run waits, as for the compiler, until let go
            await pilot.press("s", "ctrl+r")
            await until(pilot, app.run_in_progress, "the run")
        for i, key in enumerate(keys):
            if i == half:
                app.planner_ready.set()
                await until(pilot, lambda: not app.run_in_progress(), "the run to end")
            await pilot.press(key)
            assert app.is_running, f"the app stopped after {key!r} in {keys}"
        app.planner_ready.set()
        await pilot.pause()
        assert app.is_running and app.return_code is None, keys
        assert isinstance(app.screen_stack[1], OpenScreen), keys  # above Textual's default
        assert app.session.drives  # a log is still open


@pytest.mark.slow
@COUNTS
def test_random_key_sequences_never_crash_the_app(tmp_path, monkeypatch, count: int) -> None:
    monkeypatch.chdir(tmp_path)  # a saved config or screenshot lands here
    logs = copy_logs(tmp_path)  # exports land beside the log

    @settings(
        max_examples=count,
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow],
        database=None,
        phases=[Phase.generate],  # each assertion names its keys; shrinking took minutes
    )
    @given(st.lists(st.sampled_from(KEYS), min_size=1, max_size=30))
    def sequence(keys: list[str]) -> None:
        with tempfile.TemporaryDirectory() as state:
            asyncio.run(press_all(logs, Path(state), keys))

    sequence()


@COUNTS
def test_random_keys_around_a_run_that_ends_midway_never_crash_the_app(
    tmp_path, monkeypatch, count: int
) -> None:
    """The same at 80×24 with a run in progress under the first half of the keys (a quit
    question, help, the set-up may be over it) that ends before the second half."""
    monkeypatch.chdir(tmp_path)
    logs = copy_logs(tmp_path)

    @settings(
        max_examples=max(1, count // 5),
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow],
        database=None,
        phases=[Phase.generate],
    )
    @given(st.lists(st.sampled_from(KEYS), min_size=2, max_size=30))
    def sequence(keys: list[str]) -> None:
        with tempfile.TemporaryDirectory() as state:
            asyncio.run(press_all(logs, Path(state), keys, run_midway=True))

    sequence()

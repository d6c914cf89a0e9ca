"""Save the app's comparison of two runs as SVG (docs/compare_screen.svg), as the README shows it.

Drives the real app on sample_logs/test_track.mcap: tunes it with lm and then
ml, opens the history, marks the first run and compares it with the second, and
saves the screen with Textual's own screenshot export. The runs are kept in a
temporary state directory, not in the user's history.
"""

from __future__ import annotations

import asyncio
import sys
import tempfile
from pathlib import Path

from textual.widgets import Select

from lattune_core.config import TuningConfig
from lattune_tui.app import LattuneApp
from lattune_tui.history import History
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.compare import CompareScreen
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.history import HistoryScreen
from lattune_tui.screens.results import ResultsScreen
from lattune_tui.screens.setup import SetupScreen

ROOT = Path(__file__).resolve().parents[1]


async def capture(out: Path, size: tuple[int, int], state: Path) -> None:
    log = ROOT / "sample_logs" / "test_track.mcap"
    app = LattuneApp(log, TuningConfig(), recent=RecentFiles(state), history=History(state))
    async with app.run_test(size=size) as pilot:

        async def until(ready) -> None:
            for _ in range(6000):
                if ready():
                    return
                await pilot.pause(0.05)
            raise SystemExit("timed out")

        await until(lambda: isinstance(app.screen, DriveScreen))
        for number, tuner in enumerate(("lm", "ml"), start=1):
            await pilot.press("s" if number == 1 else "t")
            await until(lambda: isinstance(app.screen, SetupScreen))
            await pilot.pause(0.3)
            app.screen.query_one("#tuner", Select).value = tuner
            await pilot.pause(0.3)
            await pilot.press("ctrl+r")
            await until(
                lambda n=number: (
                    isinstance(app.screen, ResultsScreen) and len(app.session.runs) == n
                )
            )
        await pilot.press("h")
        await until(lambda: isinstance(app.screen, HistoryScreen))
        await pilot.press("space", "down", "c")
        await until(lambda: isinstance(app.screen, CompareScreen))
        screen = app.screen
        await until(lambda: None not in screen.replayed)
        await pilot.pause(0.3)
        app.save_screenshot(out.name, str(out.parent))


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "compare_screen.svg"
    with tempfile.TemporaryDirectory() as state:
        asyncio.run(capture(target, (120, 30), Path(state)))
    print(target)

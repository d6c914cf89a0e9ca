"""Save the app's run screen mid-run as SVG (docs/run_screen.svg), as the README shows it.

Drives the real app on sample_logs/test_track.mcap with the UKF (it reports a
checkpoint every tenth of a pass, slow enough to catch mid-run) and saves the
screen with Textual's own screenshot export once a few iterations are in. The
run is kept in a temporary state directory, not in the user's history.
"""

from __future__ import annotations

import asyncio
import sys
import tempfile
from pathlib import Path

from lattune_core.config import TuningConfig
from lattune_tui.app import LattuneApp
from lattune_tui.history import History
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.run import RunScreen
from lattune_tui.screens.setup import SetupScreen

ROOT = Path(__file__).resolve().parents[1]


async def capture(out: Path, size: tuple[int, int], state: Path) -> None:
    app = LattuneApp(
        ROOT / "sample_logs" / "test_track.mcap",
        TuningConfig(tuner="ukf"),
        recent=RecentFiles(state),
        history=History(state),
    )
    async with app.run_test(size=size) as pilot:

        async def until(ready) -> None:
            for _ in range(6000):
                if ready():
                    return
                await pilot.pause(0.05)
            raise SystemExit("timed out")

        await until(lambda: isinstance(app.screen, DriveScreen))
        await pilot.press("s")
        await until(lambda: isinstance(app.screen, SetupScreen))
        await pilot.pause(0.5)
        await pilot.press("ctrl+r")
        await until(lambda: isinstance(app.screen, RunScreen))
        screen = app.screen
        await until(lambda: screen.latest is not None and screen.latest.iteration >= 4)
        await pilot.pause(0.6)  # one more throttled redraw
        app.save_screenshot(out.name, str(out.parent))
        await pilot.press("s")
        await pilot.pause(2.0)


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "run_screen.svg"
    with tempfile.TemporaryDirectory() as state:
        asyncio.run(capture(target, (100, 34), Path(state)))
    print(target)

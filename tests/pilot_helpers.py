"""Driving the app through Pilot as a user would: waits, typing, choosing, the usual paths.

Every wait is on the app's own state (a screen shown, a worker done), never a
fixed sleep, so the tests do not depend on the machine's speed.
"""

from __future__ import annotations

import asyncio
import functools
import io
import shutil
import time
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from textual import events
from textual.content import Content
from textual.keys import _character_to_key
from textual.pilot import Pilot
from textual.widgets import Input, Select, Static

from lattune_bench.samples_ros2 import BagWriter, simulate
from lattune_core.config import TuningConfig
from lattune_tui.app import LattuneApp
from lattune_tui.history import History
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.results import ResultsScreen
from lattune_tui.screens.run import RunScreen
from lattune_tui.screens.setup import SetupScreen

from conftest import SAMPLES, fastest_backend

SIZE = (80, 24)


def sync(test: Callable[..., Coroutine[Any, Any, None]]) -> Callable[..., None]:
    """Run an async test in its own event loop (no pytest plugin needed)."""

    @functools.wraps(test)
    def run(*args: Any, **kwargs: Any) -> None:
        asyncio.run(test(*args, **kwargs))

    return run


async def until(pilot: Pilot, ready: Callable[[], bool], what: str, timeout: float = 120) -> None:
    """Let the app run until ``ready()``; fail with ``what`` after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not ready():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}; screen is {pilot.app.screen}")
        await pilot.pause(0.05)
    await pilot.pause()


def watch_runs(app: LattuneApp) -> list[RunScreen]:
    """Every run screen ``app`` pushes from now on, kept after a quick run replaced it.

    A run that ends between two polls is already showing its results, so waiting
    for ``app.screen`` to be a run screen would miss it.
    """
    seen: list[RunScreen] = []
    push = app.push_screen

    def recording(screen: Any, *args: Any, **kwargs: Any) -> Any:
        if isinstance(screen, RunScreen):
            seen.append(screen)
        return push(screen, *args, **kwargs)

    app.push_screen = recording  # type: ignore[method-assign]
    return seen


def make_app(
    tmp_path: Path, log: Path | None = None, start_dir: Path = SAMPLES, **config: Any
) -> LattuneApp:
    return LattuneApp(
        log,
        TuningConfig(backend=fastest_backend(), **config),
        start_dir=start_dir,
        recent=RecentFiles(tmp_path / "state"),
        history=History(tmp_path / "state"),
    )


def copy_logs(tmp_path: Path) -> Path:
    """The sample logs in a folder of their own, where exports land beside them."""
    folder = tmp_path / "logs"
    folder.mkdir()
    for log in SAMPLES.glob("*.mcap"):
        shutil.copyfile(log, folder / log.name)
    return folder


async def type_into(pilot: Pilot, selector: str, text: str) -> None:
    """Replace the text of the input ``selector`` as a user would: End, Ctrl+U, type.

    The characters go as one burst of key events, a fast typist's, and then the app
    finishes with them: Pilot's ``press`` waits for the app to be idle after each key
    (two 20 ms polls at the least), 0.1 s a key, which made typing a file's path the
    longest part of several tests. Each key is still handled, in order, by the field.
    """
    pilot.app.screen.query_one(selector, Input).focus()
    await pilot.press("end", "ctrl+u")
    # the key names Pilot gives the characters (`/` is "solidus")
    await burst(pilot, [(c if c.isalnum() else _character_to_key(c), c) for c in text])


async def burst(pilot: Pilot, keys: list[tuple[str, str | None]]) -> None:
    """Send the keys ``(name, character)`` at once, in order, then let the app finish."""
    for key, char in keys:
        pilot.app.post_message(events.Key(key, char))
    await pilot.pause()


async def choose(pilot: Pilot, selector: str, value: str) -> None:
    """Pick ``value`` in a Select as a user would: open it, arrow to it, Enter.

    Not by typing its name: the list's type-to-search forgets what was typed after
    0.7 s without a key, so on a loaded machine `autoware_mpc` typed slowly became a
    search for `mpc`, which finds `paper_mpc` first.
    """
    from textual.widgets._select import SelectOverlay

    select = pilot.app.screen.query_one(selector, Select)
    select.focus()
    await pilot.press("enter")
    # pressed before the list is open, the keys would go nowhere (seen on a loaded machine)
    await until(pilot, lambda: select.expanded, f"{selector} open")
    overlay = select.query_one(SelectOverlay)
    prompts = [str(overlay.get_option_at_index(i).prompt) for i in range(overlay.option_count)]
    target = prompts.index(value) if value in prompts else next(
        i for i, prompt in enumerate(prompts) if value in prompt
    )  # fmt: skip
    # the arrows at once, as type_into's keys (a press each waits for the app's idle),
    # then one at a time for what is left (none, unless nothing was highlighted)
    steps = target - (overlay.highlighted or 0)
    await burst(pilot, [("down" if steps > 0 else "up", None)] * abs(steps))
    for _ in range(len(prompts)):
        if overlay.highlighted == target:
            break
        await pilot.press("down" if (overlay.highlighted or 0) < target else "up")
    await pilot.press("enter")
    await until(pilot, lambda: select.value == value, f"{selector} = {value}")


def setup_ready(app: Any) -> bool:
    """The set-up is on top and built: its boxes mount once its opening line is shown."""
    screen = app.screen
    return isinstance(screen, SetupScreen) and screen.ready_at is not None


async def open_setup(pilot: Pilot) -> SetupScreen:
    app = pilot.app
    await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the drive summary")
    await pilot.press("s")
    await until(pilot, lambda: setup_ready(app), "the set-up")
    await pilot.pause()
    return app.screen


async def run_to_results(pilot: Pilot) -> ResultsScreen:
    app = pilot.app
    await pilot.press("ctrl+r")
    await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "the results")
    await pilot.pause()  # let the new screen finish mounting before the test may exit
    return app.screen


def plain(static: Static) -> str:
    """What a Static shows (a rich table too), as plain words separated by single spaces."""
    visual = static.visual
    if isinstance(visual, Content):  # Textual's markup ($text-warning …), not rich's
        return " ".join(visual.plain.split())
    console = Console(width=120, record=True, file=io.StringIO())
    console.print(static.content)
    return " ".join(console.export_text().split())


def footer_actions(pilot: Pilot) -> set[str]:
    """The descriptions of the keys the footer shows now."""
    return {key.description for key in pilot.app.screen.query("FooterKey")}


def odometry_only_bag(folder: Path) -> tuple[Path, Path]:
    """A bag of odometry alone (no reference path, as Nav2's /odom), and its road as a CSV."""
    s = np.arange(0.0, 600.0, 2.0)
    heading = np.clip((s - 150.0) / 150.0, 0.0, 1.5)
    step = np.diff(s, prepend=0.0)
    road = np.column_stack([np.cumsum(step * np.cos(heading)), np.cumsum(step * np.sin(heading))])
    drive = simulate(road, rate_hz=10, duration_s=15)
    with BagWriter(folder / "odom_only") as bag:
        odom = bag.topic("/odom", "nav_msgs/msg/Odometry")
        for k, log_ns in enumerate(drive.t_ns.tolist()):
            msg = bag.odometry(log_ns, drive.x[k], drive.y[k], drive.yaw[k], drive.v[k], 0.0)
            bag.write(odom, log_ns, msg)
    csv = folder / "road.csv"
    csv.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in road))
    return bag.file, csv

"""The bag screen, pushed on its own: topics, detected roles, the user's choice, the import."""

from __future__ import annotations

import asyncio
import dataclasses
import functools
from pathlib import Path

import numpy as np
import pytest
from textual.app import App
from textual.message import Message
from textual.widgets import DataTable, Input, ProgressBar, Select, Static

from lattune_bench.samples_ros2 import BagWriter, simulate, write_nav2_bag
from lattune_core.io import ImportSettings
from lattune_core.io.load import TopicInfo
from lattune_tui.messages import DriveLoaded
from lattune_tui.screens.bag import TOPIC_COLUMNS, BagScreen, ImportSettingsChosen


class Host(App[None]):
    """Pushes the bag screen and keeps the messages it sends up."""

    def __init__(self, path: Path, settings: ImportSettings | None = None) -> None:
        super().__init__()
        self.path, self.settings = path, settings
        self.seen: list[Message] = []

    def on_mount(self) -> None:
        self.push_screen(BagScreen(self.path, self.settings))

    def on_import_settings_chosen(self, message: ImportSettingsChosen) -> None:
        self.seen.append(message)

    def on_drive_loaded(self, message: DriveLoaded) -> None:
        self.seen.append(message)


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    s = np.arange(0.0, 600.0, 2.0)
    heading = np.clip((s - 150.0) / 150.0, 0.0, 1.5)
    step = np.diff(s, prepend=0.0)
    road = np.column_stack([np.cumsum(step * np.cos(heading)), np.cumsum(step * np.sin(heading))])
    out = tmp_path_factory.mktemp("app_bag")
    drive = simulate(road, rate_hz=10, duration_s=15)
    nav2 = write_nav2_bag(out / "nav2", drive)
    with BagWriter(out / "two") as bag:  # two odometry topics, no reference
        first = bag.topic("/odom", "nav_msgs/msg/Odometry")
        second = bag.topic("/odom_ekf", "nav_msgs/msg/Odometry")
        for k, log_ns in enumerate(drive.t_ns.tolist()):
            msg = bag.odometry(log_ns, drive.x[k], drive.y[k], drive.yaw[k], drive.v[k], 0.0)
            bag.write(first, log_ns, msg)
            bag.write(second, log_ns, msg)
    csv = out / "road.csv"
    csv.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in road))
    return {"nav2": nav2, "two": bag.file, "csv": csv}


def status_text(screen: BagScreen) -> str:
    return str(screen.query_one("#bag-status", Static).render())


async def settle(pilot, app: Host, until) -> None:
    for _ in range(400):
        await pilot.pause(0.02)
        if until():
            return
    raise AssertionError("the screen did not get there")


def run(test):
    """Run an async test in its own event loop (no pytest plugin needed)."""

    @functools.wraps(test)
    def wrapper(*args, **kwargs):
        asyncio.run(test(*args, **kwargs))

    return wrapper


@run
async def test_topics_and_detected_roles_then_import(bags: dict[str, Path]) -> None:
    app = Host(bags["nav2"])
    async with app.run_test(size=(100, 40)) as pilot:
        screen = app.screen
        assert isinstance(screen, BagScreen)
        await settle(pilot, app, lambda: screen.info is not None)
        table = screen.query_one("#bag-topics", DataTable)
        assert [list(map(str, table.get_row_at(i))) for i in range(table.row_count)] == [
            ["151", "/odom", "nav_msgs/msg/Odometry"],
            ["1", "/plan", "nav_msgs/msg/Path"],
        ]
        assert table.border_subtitle == "counts from the file's summary"
        assert screen.query_one("#bag-pose", Select).value == "/odom"
        assert screen.query_one("#bag-reference", Select).value == "/plan"
        screen.query_one("#bag-rate", Input).value = "5"
        await pilot.press("ctrl+r")
        await settle(pilot, app, lambda: any(isinstance(m, DriveLoaded) for m in app.seen))
        chosen, loaded = app.seen
        assert isinstance(chosen, ImportSettingsChosen)
        # As detected: left to detection, so the next bag's topics are detected afresh.
        assert chosen.settings.pose_topic == "" and chosen.settings.rate_hz == 5.0
        assert isinstance(loaded, DriveLoaded) and loaded.drives[0].n_samples == 76
        assert loaded.drives[0].metadata["import_pose_topic"].startswith("/odom ")
        assert screen.query_one("#bag-progress", ProgressBar).progress == 1.0


@run
async def test_ambiguous_roles_are_shown_and_a_choice_imports(bags: dict[str, Path]) -> None:
    app = Host(bags["two"])
    async with app.run_test(size=(100, 40)) as pilot:
        screen = app.screen
        await settle(pilot, app, lambda: screen.info is not None)
        status = str(screen.query_one("#bag-status", Static).render())
        assert "2 pose topics of equal rank: /odom (nav_msgs/msg/Odometry, 151 messages)" in status
        assert "no reference path" in status
        pose = screen.query_one("#bag-pose", Select)
        assert pose.is_blank()
        await pilot.press("ctrl+r")  # nothing chosen: refused in place
        # The import's own refusal replaces the two problems inspect() found.
        await settle(
            pilot, app, lambda: status_text(screen).endswith("pick one in the 'pose' list above")
        )
        assert status_text(screen).startswith(f"{bags['two']}: 2 pose topics of equal rank")
        assert not any(isinstance(m, DriveLoaded) for m in app.seen)
        pose.value = "/odom_ekf"
        screen.query_one("#bag-csv", Input).value = str(bags["csv"])
        await pilot.press("ctrl+r")
        await settle(pilot, app, lambda: any(isinstance(m, DriveLoaded) for m in app.seen))
        loaded = app.seen[-1]
        assert isinstance(loaded, DriveLoaded)
        assert loaded.drives[0].metadata["import_pose_topic"].startswith("/odom_ekf ")


@run
async def test_a_roles_list_finds_a_topic_as_it_is_typed(bags: dict[str, Path]) -> None:
    """Open the pose list and type part of a topic: the cursor goes to it and Enter takes it
    (the labels are sized to fit, and the list's search read none of them)."""
    app = Host(bags["two"])
    async with app.run_test(size=(80, 24)) as pilot:
        screen = app.screen
        await settle(pilot, app, lambda: screen.info is not None)
        pose = screen.query_one("#bag-pose", Select)
        pose.focus()
        await pilot.press("enter")
        await settle(pilot, app, lambda: pose.expanded)
        await pilot.press("e", "k", "f", "enter")
        await settle(pilot, app, lambda: not pose.expanded)
        assert pose.value == "/odom_ekf"


@run
async def test_a_bad_rate_is_refused_in_place(bags: dict[str, Path]) -> None:
    app = Host(bags["nav2"])
    async with app.run_test(size=(100, 40)) as pilot:
        screen = app.screen
        await settle(pilot, app, lambda: screen.info is not None)
        screen.query_one("#bag-rate", Input).value = "fast"
        await pilot.press("ctrl+r")
        await pilot.pause(0.05)
        assert "rate: 'fast' is not a number of Hz" in str(
            screen.query_one("#bag-status", Static).render()
        )
        assert app.seen == []


def test_an_imported_drive_summary_names_its_farthest_pose(
    bags: dict[str, Path], test_track_path: Path
) -> None:
    """Beside max |d| (of the poses kept), how far the farthest pose of the bag lies from
    the reference; a lattune-layout log has no such row."""
    from lattune_core.io import load
    from lattune_tui.screens.drive import drive_summary

    (drive,) = load(bags["nav2"])
    facts = dict(drive_summary([drive]))
    farthest = float(drive.metadata["import_farthest_m"])
    assert facts["farthest pose"] == f"{farthest:.3g} m from the reference"
    assert farthest >= float(np.abs(drive.d).max())
    assert "farthest pose" not in dict(drive_summary(load(test_track_path)))


@run
async def test_the_topics_heading_is_as_wide_as_its_rows_from_the_first_drawing(
    bags: dict[str, Path],
) -> None:
    """The table drawn between the topics' arrival and the table's own idle: its heading
    already spans the widest type. With auto-width columns it was drawn, and cached, at
    the headings' widths, and kept so over the rows widened on the idle."""
    app = Host(bags["two"])
    async with app.run_test(size=(100, 40)) as pilot:
        screen = app.screen
        await settle(pilot, app, lambda: screen.info is not None)
        table = screen.query_one("#bag-topics", DataTable)
        table.clear(columns=True).add_columns(*TOPIC_COLUMNS)  # as it opened
        screen.on_bag_screen_inspected(BagScreen.Inspected(screen.info, None))
        heading = table.render_line(0).text  # drawn before the table's idle
        await pilot.pause()
        assert table.render_line(0).text == heading
        assert heading.index("type") == table.render_line(1).text.index("nav_msgs/msg/Odometry")


# an Autoware bag's topics, as inspect() lists the sample bag's
AUTOWARE_TOPICS = (
    ("/localization/kinematic_state", "nav_msgs/msg/Odometry", 1201),
    ("/planning/scenario_planning/trajectory", "autoware_planning_msgs/msg/Trajectory", 401),
    ("/vehicle/status/steering_status", "autoware_vehicle_msgs/msg/SteeringReport", 1201),
    ("/control/command/control_cmd", "autoware_control_msgs/msg/Control", 1334),
)


@pytest.mark.parametrize(("width", "stacked"), [(80, True), (120, False)])
@run
async def test_an_autoware_bags_topics_are_whole_at_80_columns(
    bags: dict[str, Path], width: int, stacked: bool
) -> None:
    """Side by side, a trajectory's topic and type need 90 columns: at 80 each type goes
    under its topic, every topic and type whole and in view (it was cut to
    ``autoware_planning_msgs/msg/``); at 120 they stay side by side."""
    app = Host(bags["two"])
    async with app.run_test(size=(width, 24)) as pilot:
        screen = app.screen
        await settle(pilot, app, lambda: screen.info is not None)
        topics = tuple(TopicInfo(t, k, "cdr", n) for t, k, n in AUTOWARE_TOPICS)
        info = dataclasses.replace(screen.info, topics=topics, roles={}, problems=())
        screen.on_bag_screen_inspected(BagScreen.Inspected(info, None))
        await pilot.pause()
        table = screen.query_one("#bag-topics", DataTable)
        shown = "\n".join(table.render_line(y).text for y in range(table.size.height))
        assert all(t in shown and k in shown for t, k, _ in AUTOWARE_TOPICS), shown
        assert ("topic / type" in shown) is stacked and table.row_count == 4


def test_a_topics_label_is_sized_to_its_room_and_never_cut() -> None:
    """Whole where it fits; with the type's message name alone where not (the topics table
    gives the type whole); wrapped, nothing lost, where even that is too wide."""
    import io

    from rich.console import Console

    from lattune_tui.screens.bag import TopicLabel

    label = TopicLabel(*AUTOWARE_TOPICS[1][:2], 151)
    whole = "/planning/scenario_planning/trajectory  (autoware_planning_msgs/msg/Trajectory, 151)"
    short = "/planning/scenario_planning/trajectory  (Trajectory, 151)"
    assert str(label) == whole
    shown = {}
    for width in (len(whole), len(whole) - 1, len(short), 30):
        console = Console(width=width, file=io.StringIO(), record=True)
        console.print(label.visualize())
        shown[width] = console.export_text().splitlines()
    assert shown[len(whole)] == [whole]
    assert shown[len(whole) - 1] == shown[len(short)] == [short]
    assert len(shown[30]) > 1
    assert "".join(shown[30]).replace(" ", "") == short.replace(" ", "")  # folded, kept

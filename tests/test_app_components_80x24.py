"""The drive, run and results screens at 80×24 for every component: the paper's planner,
Autoware's MPC (18 weights, names up to 40 characters), Apollo's LQR (16 parameters, gain
schedules) and the Stanley example plugin (registered from ``examples/`` as a user's own
component is), each a snapshot, and each checked, in the text it renders, for anything
cut off with ``…``.

Deterministic as the other snapshots: the drive is the test track written into a
temporary folder with an Autoware import's metadata and a steering column, the runs are
made up from it, the run's tuner is a stand-in that reports three iterations and waits,
and the run clock is frozen.
"""

from __future__ import annotations

import dataclasses
import io
import re
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console
from textual.pilot import Pilot
from textual.widgets import Static

import lattune_core.tuning as tuning
import lattune_tui.screens.run as run_module
from lattune_core import IterationInfo, TuningResult
from lattune_core.components import get_component, registry
from lattune_core.config import config_from_dict
from lattune_core.evaluate.evaluator import SerialEvaluator
from lattune_core.explain.diagnosis import Diagnosis
from lattune_core.explain.kpis import kpi_report
from lattune_core.io import load_drive_log, write_drive_log
from lattune_tui.app import LattuneApp
from lattune_tui.format import Wrapped, sized, titled_path, wrap_name
from lattune_tui.history import History
from lattune_tui.messages import RunRequest
from lattune_tui.metadata import entries
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.results import ResultsScreen
from lattune_tui.screens.run import RunScreen
from lattune_tui.widgets.weights_table import WeightsGrid

from test_app_snapshots import made_up, run_of, settle, until

ROOT = Path(__file__).resolve().parents[1]
STANLEY = ROOT / "examples" / "stanley_plugin"
COMPONENTS = ("paper_mpc", "autoware_mpc", "apollo_lqr", "stanley")
# what an Autoware bag's import leaves in the metadata (the sample bag's, as imported)
IMPORTED = {
    "imported_from": "/tmp/bags/autoware_mpc/autoware_mpc.mcap",
    "imported_sha256": "f117479a576852023a526b92c1b9a863047b4ad859d173428b9787936026d167",
    "importer": "lattune_core.io.ros2",
    "import_pose_topic": "/localization/kinematic_state (nav_msgs/msg/Odometry, 1201 messages)",
    "import_rate_hz": "10.0",
    "import_farthest_m": "0.6134062844390892",
    "import_actuator_fit": '{"delay_s": 0.24, "r2": 0.9999423908664546, "rms_rad": '
    '0.00041349853897111117, "samples": 3900, "tau_s": 0.2677734947559186}',
}
# tuned values of every magnitude a weight column must hold: 63.2, 8.93e-3, 1.0e5, …
FACTORS = (63.21, 8.93e-3, 1.0e5 / 3, 2.09e-9, 174.6, 0.0252)


def test_numbers_fit_their_column_without_being_cut() -> None:
    """The issue's examples, and every value within 7 characters, its magnitude kept."""
    assert [sized(v) for v in (63.2, 8.93e-3, 1e5, 0.02514, 2.09169e-9)] == [
        "63.2", "8.93e-3", "1.0e5", "0.02514", "2.09e-9",
    ]  # fmt: skip
    for value in (-8.93e-3, 70.58389034484298, 0.000252449, 12345.6, -2.5e-9, 1e300):
        text = sized(value)
        assert len(text) <= 7 and float(text) == pytest.approx(value, rel=0.05), text


def test_a_header_names_the_file_alone_when_its_path_would_be_cut(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    head = "Results · lm · "  # 52 cells for it at 80 columns
    assert titled_path("ros2_bags/run/autoware.mcap", 80, head) == "ros2_bags/run/autoware.mcap"
    bag = "ros2_bags/autoware_mpc/autoware_mpc.mcap"
    assert titled_path(bag, 80, head) == "autoware_mpc.mcap" and titled_path(bag, 120, head) == bag


def test_long_names_wrap_at_their_underscores() -> None:
    name = "low_curvature_steering_input_squared_vel"
    assert wrap_name(name, 16).splitlines() == ["low_curvature_", "steering_input_", "squared_vel"]
    assert wrap_name("w_d", 16) == "w_d"
    assert "".join(wrap_name("a" * 20, 8).splitlines()) == "a" * 20  # folded, nothing lost
    console = Console(width=28, file=io.StringIO(), record=True)
    console.print(Wrapped("ros2_bags/autoware_mpc/autoware_mpc.mcap"))  # a path, at slashes
    assert console.export_text().split() == ["ros2_bags/autoware_mpc/", "autoware_mpc.mcap"]


def test_a_table_taller_than_its_room_lists_what_fits_and_says_what_it_left_out() -> None:
    """A scheduled run's 15 parameters in the run screen's 8 lines: the held ones first
    go, then the last free ones, and the caption counts both."""
    names = tuple(f"{w}@{v}" for w in ("w_d", "w_theta", "w_kappa", "w_kappa_dot", "w_u")
                  for v in (5, 15, 27))  # fmt: skip
    start = np.linspace(1e-3, 100.0, len(names))
    grid = WeightsGrid({"start": start, "best": 1.1 * start, "last": None}, ("w_u",), names, 8)
    console = Console(width=40, file=io.StringIO(), record=True)
    console.print(grid)
    lines = console.export_text().splitlines()
    assert len(lines) <= 8 and lines[-1].strip() == "+ 6 more, 3 held (results list all)"
    assert [line.split()[0] for line in lines[1:-1]] == list(names[:6])
    free = WeightsGrid({"start": start}, (), names[:12], 6)  # nothing held: none counted
    console = Console(width=40, file=io.StringIO(), record=True)
    console.print(free)
    lines = console.export_text().splitlines()
    assert len(lines) <= 6 and " ".join(" ".join(lines).split()).endswith(
        "w_d@15 7.14379 + 10 more (results list all)"
    ), lines


def test_metadata_rows_expand_json_and_shorten_numbers() -> None:
    rows = dict(entries(IMPORTED))
    assert rows["import_actuator_fit"] == [
        ("delay_s", "0.24"), ("r2", "0.99994"), ("rms_rad", "0.0004135"),
        ("samples", "3900"), ("tau_s", "0.26777"),
    ]  # fmt: skip
    assert rows["import_farthest_m"] == "0.61341" and rows["import_rate_hz"] == "10"


@pytest.fixture(scope="module")
def stanley() -> Iterator[None]:
    """The example plugin, as a component of this process (its package on ``sys.path``)."""
    sys.path.insert(0, str(STANLEY))
    from lattune_stanley import COMPONENT

    registry.rescan()  # an install by test_stanley_plugin, in this process, is gone by now
    registry.register(COMPONENT)
    yield
    registry.unregister(COMPONENT.name)
    sys.path.remove(str(STANLEY))
    for name in [m for m in sys.modules if m.split(".")[0] == "lattune_stanley"]:
        del sys.modules[name]  # test_stanley_plugin imports its own installed copy
    registry.rescan()


@pytest.fixture
def place(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working folder with the drive, as an Autoware import left it; a frozen run clock."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(RunScreen, "clock", staticmethod(lambda: 0.0))
    drive = load_drive_log(ROOT / "sample_logs" / "test_track.mcap")
    steer = np.arctan(2.79 * drive.kappa)
    metadata = {**drive.metadata, **IMPORTED}
    write_drive_log("drive.mcap", dataclasses.replace(drive, steer=steer, metadata=metadata))
    return tmp_path


def app_of(place: Path, component: str) -> LattuneApp:
    config = config_from_dict({"component": component})
    state = place / "state"
    return LattuneApp(
        Path("drive.mcap"), config, start_dir=Path("."),
        recent=RecentFiles(state), history=History(state),
    )  # fmt: skip


def tuned_of(component: str) -> tuple[np.ndarray, np.ndarray]:
    """The component's start values, and made-up tuned ones for its free weights."""
    spec = get_component(component)
    start = spec.p0.astype(float)
    free = [i for i, n in enumerate(spec.weight_names) if n not in spec.held_default]
    tuned = start.copy()
    for i, factor in zip(free, FACTORS * len(free), strict=False):
        tuned[i] = (start[i] or 1.0) * factor
    return start, tuned


def result_of(component: str, drive) -> tuple[TuningResult, list[IterationInfo]]:
    """The made-up result and iterations of :func:`made_up`, in the component's weights."""
    start_w, tuned_w = tuned_of(component)
    _, infos, result = made_up(drive)
    start, tuned = run_of(drive, 0.35, 0.85, 51.95), run_of(drive, 0.8, 0.97, 36.33)
    infos = [
        dataclasses.replace(
            info,
            weights=start_w + (tuned_w - start_w) * info.iteration / 4,
            best_weights=start_w + (tuned_w - start_w) * info.iteration / 4,
            best_runs=(tuned,),
        )
        for info in infos
    ]
    name = get_component(component).weight_names[0]
    diagnosis = Diagnosis(
        warnings=(
            f"{name} = {tuned_w[0]:.3g} is near its upper bound, where the tuner drifted because "
            f"the drive does not determine it: hold {name} at a value you trust.",
        ),
        explanations=(),
    )
    result = dataclasses.replace(
        result,
        weights=tuned_w,
        initial_weights=start_w,
        runs_initial=[start],
        runs_final=[tuned],
        names=(),
        simulation={"component": component},
        diagnosis=diagnosis,
    )
    return result, infos


def screen_text(pilot: Pilot) -> list[str]:
    """The screen as the terminal shows it, line by line."""
    app = pilot.app
    width, height = app.size
    console = Console(width=width, height=height, file=io.StringIO(), record=True)
    console.print(app.screen._compositor.render_update(full=True))
    return console.export_text().splitlines()


def cut(lines: list[str]) -> list[str]:
    """Every word (between spaces and box lines) that ends in ``…``: something cut off."""
    return [w for line in lines for w in re.split(r"[\s│┃╭╮╰╯─━┏┓┗┛]+", line) if w.endswith("…")]


async def uncut(pilot: Pilot) -> None:
    await settle(pilot)
    lines = screen_text(pilot)
    assert not cut(lines), "\n".join(lines)


async def on_drive(pilot: Pilot) -> None:
    await until(pilot, lambda: isinstance(pilot.app.screen, DriveScreen))


async def on_results(pilot: Pilot, pane: str) -> None:
    app = pilot.app
    await on_drive(pilot)
    request = app.session.request()
    drive, component = request.drives[0], request.config.component
    result, _ = result_of(component, drive)
    kpis = kpi_report([drive], result.runs_initial, result.runs_final, component)
    app.push_screen(ResultsScreen(result, request, {"kpis": kpis.to_dict()}))
    await until(pilot, lambda: isinstance(app.screen, ResultsScreen))
    await pilot.press(pane)


@pytest.mark.parametrize("component", COMPONENTS)
def test_drive(snap_compare, place, stanley, component) -> None:
    """The summary and the import's metadata as rows, the actuator fit's members each one."""

    async def run_before(pilot: Pilot) -> None:
        await on_drive(pilot)
        await uncut(pilot)
        metadata = pilot.app.screen.query_one("#metadata-text", Static)
        console = Console(width=metadata.content_size.width, file=io.StringIO(), record=True)
        console.print(metadata.content)
        text = console.export_text()
        fit = (r"^  +delay_s +0\.24 *$", r"^  +r2 +0\.99994 *$", r"^  +samples +3900 *$")
        assert all(re.search(row, text, re.MULTILINE) for row in fit), text
        assert not cut(text.splitlines()), text

    app = app_of(place, component)
    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)


@pytest.mark.parametrize("component", COMPONENTS)
def test_run(snap_compare, place, stanley, monkeypatch, component) -> None:
    """Three iterations in: the free weights' names and their start, best and last values,
    as many as fit (Apollo's 10 do not: the caption counts the rest)."""

    def tune(problem, method, options, *, callback, stop: threading.Event, on_start, **_):
        result, infos = result_of(component, problem.drives[0])
        on_start(result.runs_initial)
        for info in infos[:3]:
            callback(info)
        stop.wait(60)
        return result

    monkeypatch.setattr(run_module, "make_run_evaluator", lambda dask: SerialEvaluator())
    monkeypatch.setattr(tuning, "tune", tune)

    async def run_before(pilot: Pilot) -> None:
        app = pilot.app
        await on_drive(pilot)
        config = dataclasses.replace(app.session.config, max_iter=10)
        app.push_screen(RunScreen(RunRequest(app.session.campaign, config)))
        await until(pilot, lambda: getattr(app.screen, "shown_iteration", 0) == 3)
        await uncut(pilot)
        text = " ".join(" ".join(screen_text(pilot)).split())
        spec = get_component(component)
        free = [n for n in spec.weight_names if n not in spec.held_default]
        # each name whole, wrapped at its underscores; those that do not fit are counted
        shown = [n for n in free if re.search(r"_\s*".join(map(re.escape, n.split("_"))), text)]
        assert shown == free[: len(shown)] and shown, shown
        left = len(free) - len(shown)
        assert not left or f"+ {left} more, " in text, text

    app = app_of(place, component)
    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)


@pytest.mark.parametrize("component", COMPONENTS)
def test_results_tables(snap_compare, place, stanley, component) -> None:
    """Table I with every weight, Table II beside it, the warning whole over them."""

    async def run_before(pilot: Pilot) -> None:
        await on_results(pilot, "1")
        await uncut(pilot)
        text = " ".join(" ".join(screen_text(pilot)).split())
        assert "hold" in text and "at a value you trust" in text  # the warning's end

    app = app_of(place, component)
    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)


@pytest.mark.parametrize("component", COMPONENTS)
def test_results_plots(snap_compare, place, stanley, component) -> None:
    """The KPIs (pane 6), the gain schedules (pane 8, where the component has some), then
    d and κ (pane 3) and δ (pane 7) with their legends whole: recorded, start, tuned."""

    async def run_before(pilot: Pilot) -> None:
        await on_results(pilot, "6")
        await uncut(pilot)
        assert "lateral_error_rms" in " ".join(screen_text(pilot))
        if get_component(component).gain_schedules:  # Apollo's: knot speeds, start, tuned
            await pilot.press("8")
            await uncut(pilot)
        for pane in ("3", "7"):
            await pilot.press(pane)
            await uncut(pilot)
            assert " ".join(screen_text(pilot)).count("━ tuned") >= 1

    app = app_of(place, component)
    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)

"""Snapshots of every screen at 80×24 and 120×40, and of a log split into segments.

Deterministic by construction: the logs are opened by paths relative to the
repository, the recent list is fixed, the run screen is fed a fixed sequence
of iterations by a stand-in for the engine and its clock is frozen, results are
made up from the drive itself, and no text cursor blinks. Update the baselines
with ``pytest tests/test_app_snapshots.py --snapshot-update`` and look at them.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import threading
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

import numpy as np
import pytest
from textual.pilot import Pilot
from textual.widgets import DataTable, Input

import lattune_core.tuning as tuning
import lattune_tui.screens.compare as compare_module
import lattune_tui.screens.run as run_module
from lattune_bench.samples import build_planted_campaign
from lattune_core import ClosedLoopRun, DriveLog, IterationInfo, TuningResult
from lattune_core.campaign import drive_entries
from lattune_core.components import get_component
from lattune_core.components.paper_mpc.settings import P0, WEIGHT_NAMES
from lattune_core.config import TuningConfig, config_from_dict
from lattune_core.evaluate.evaluator import SerialEvaluator
from lattune_core.explain.diagnosis import Diagnosis
from lattune_core.explain.kpis import kpi_report
from lattune_core.io import file_sha256, write_drive_log
from lattune_core.limits import Limit, limits_section
from lattune_core.tuners.gd import GradientDescentOptions
from lattune_core.tuning import Status
from lattune_tui.app import LattuneApp
from lattune_tui.history import History, RunRecord
from lattune_tui.messages import RunRequest
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.compare import CompareScreen
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.export import ExportScreen
from lattune_tui.screens.help import HelpScreen
from lattune_tui.screens.history import HistoryScreen
from lattune_tui.screens.open import LogTree
from lattune_tui.screens.results import ResultsScreen
from lattune_tui.screens.run import RunScreen
from lattune_tui.widgets.plot import Plot

from pilot_helpers import choose, odometry_only_bag, setup_ready, type_into

ROOT = Path(__file__).resolve().parents[1]
LOG = Path("sample_logs/test_track.mcap")
SIZES = pytest.mark.parametrize("size", [(80, 24), (120, 40)], ids=["80x24", "120x40"])
HELD = np.isin(WEIGHT_NAMES, TuningConfig().held)
TUNED = np.where(HELD, P0, [5.121, 0.4127, 0.6083, 0.02514, 3.08e-6])
SOFTENED = "state bounds softened at 3 of 939 steps (samples 412…414, t = 32.96…33.12 s)"


async def until(pilot: Pilot, ready: Callable[[], bool], timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not ready():
        assert time.monotonic() < deadline, f"timed out; screen is {pilot.app.screen}"
        await pilot.pause(0.05)


def sized(table: DataTable) -> bool:
    """Whether ``table`` has measured its rows (Textual's private flags, no public word for
    it): it widens auto-width columns on its own idle, and a screenshot taken before that
    shows the columns at their headings' widths."""
    return not table._require_update_dimensions and not table._updated_cells


async def settle(pilot: Pilot) -> None:
    """No blinking cursors, tables measured, nothing pending: the screen as it will stay."""
    await pilot.pause()
    for screen in pilot.app.screen_stack:
        for field in screen.query(Input):
            field.cursor_blink = False
    await until(pilot, lambda: all(sized(table) for table in pilot.app.screen.query(DataTable)))
    await pilot.pause()


def run_of(drive: DriveLog, d_gain: float, kappa_gain: float, cost: float, notes=()):
    """A made-up closed-loop run that looks like the planner's: a smoothed recording."""
    smooth = np.convolve(drive.d, np.ones(31) / 31, mode="same")
    states = np.column_stack(
        [d_gain * smooth, drive.theta, kappa_gain * drive.kappa, np.zeros(drive.n_samples)]
    )
    deviations = {"d": cost * 0.9991, "theta": cost * 6.3e-4, "kappa": cost * 5.3e-6}
    return ClosedLoopRun(
        states, np.zeros(drive.n_samples - 1), cost, deviations, np.array([]), notes
    )


def made_up(drive: DriveLog) -> tuple[ClosedLoopRun, list[IterationInfo], TuningResult]:
    """A start run, four iterations and their result, the same on every machine."""
    start = run_of(drive, 0.35, 0.85, 51.95)
    tuned = run_of(drive, 0.8, 0.97, 36.33, (SOFTENED,))
    costs = [47.1, 42.8, 39.02, 36.33]
    infos = []
    for i, cost in enumerate(costs, start=1):
        weights = P0 + (TUNED - P0) * i / len(costs)
        evaluations, elapsed = 1 + 11 * i, 13.7 * i
        infos.append(
            IterationInfo(i, cost, weights, cost, weights, evaluations, elapsed, None, (tuned,))
        )
    result = TuningResult(
        method="gd",
        weights=TUNED,
        initial_weights=P0.copy(),
        cost_initial=start.cost,
        cost_final=tuned.cost,
        deviations_initial=start.deviations,
        deviations_final=tuned.deviations,
        status=Status.ITERATION_LIMIT,
        message="stopped at the iteration limit (4)",
        nit=len(costs),
        nfev=45,
        njev=len(costs),
        wall_s=55.1,
        history=[(info.iteration, info.cost, info.best_cost) for info in infos],
        runs_initial=[start],
        runs_final=[tuned],
        options=dataclasses.asdict(GradientDescentOptions()),
        extra={"failed_evaluations": 0},
    )
    return start, infos, result


@pytest.fixture
def state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Run from the repository with a fixed recent list and a frozen run clock; an empty
    home, where the first export of a sample log is proposed (never into the repository)."""
    monkeypatch.chdir(ROOT)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setattr(RunScreen, "clock", staticmethod(lambda: 0.0))
    directory = tmp_path / "state"
    directory.mkdir()
    recent = [str(ROOT / "sample_logs" / "planted.mcap"), "/nowhere/2024-09-14-track-day.mcap"]
    (directory / "recent.json").write_text(json.dumps({"recent": recent}))
    return directory


def app_for(state: Path, log: Path | None = LOG, start_dir: Path = Path("sample_logs")):
    return LattuneApp(
        log,
        TuningConfig(),
        start_dir=start_dir,
        recent=RecentFiles(state),
        history=History(state),
    )


async def drive_loaded(pilot: Pilot) -> None:
    await until(pilot, lambda: isinstance(pilot.app.screen, DriveScreen))


@SIZES
def test_open(snap_compare, state, size) -> None:
    async def run_before(pilot: Pilot) -> None:
        tree = pilot.app.screen.query_one(LogTree)
        await until(pilot, lambda: len(tree.root.children) == 5)  # two logs, two bags, a record
        await settle(pilot)

    assert snap_compare(app_for(state, log=None), terminal_size=size, run_before=run_before)


@SIZES
def test_error_bad_file(snap_compare, tmp_path, monkeypatch, size) -> None:
    (tmp_path / "logs").mkdir()
    monkeypatch.chdir(tmp_path / "logs")
    Path("broken.mcap").write_bytes(b"\x89MCAP0\r\n then the recording stops")

    async def run_before(pilot: Pilot) -> None:
        status = pilot.app.screen.query_one("#open-status")
        await until(pilot, lambda: status.has_class("-error"))
        tree = pilot.app.screen.query_one(LogTree)
        await until(pilot, lambda: len(tree.root.children) == 1)
        await settle(pilot)

    app = app_for(tmp_path / "fresh-state", log=Path("broken.mcap"), start_dir=Path("."))
    assert snap_compare(app, terminal_size=size, run_before=run_before)


@SIZES
def test_drive_summary(snap_compare, state, size) -> None:
    async def run_before(pilot: Pilot) -> None:
        await drive_loaded(pilot)
        await settle(pilot)

    assert snap_compare(app_for(state), terminal_size=size, run_before=run_before)


def test_drive_summary_split_log(snap_compare, state) -> None:
    """A log split at a gap: totals over both segments, the loader's notes, a break in the plots."""

    async def run_before(pilot: Pilot) -> None:
        await drive_loaded(pilot)
        await settle(pilot)

    app = app_for(state, log=Path("tests/bad_logs/gap.mcap"))
    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)


async def to_setup(pilot: Pilot) -> None:
    await drive_loaded(pilot)
    await pilot.press("s")
    await until(pilot, lambda: setup_ready(pilot.app))


@SIZES
def test_setup(snap_compare, state, size) -> None:
    async def run_before(pilot: Pilot) -> None:
        await to_setup(pilot)
        await settle(pilot)

    assert snap_compare(app_for(state), terminal_size=size, run_before=run_before)


@SIZES
def test_setup_invalid_bounds(snap_compare, state, size) -> None:
    async def run_before(pilot: Pilot) -> None:
        await to_setup(pilot)
        pilot.app.screen.query_one("#w_d-lower", Input).focus()
        await pilot.press("end", "ctrl+u", *"1e6")
        await settle(pilot)

    assert snap_compare(app_for(state), terminal_size=size, run_before=run_before)


@SIZES
def test_setup_limits(snap_compare, state, size) -> None:
    """The Limits box reached by F7: a limit chosen by name, and a second row whose limit
    is not a number, refused in the config's words."""

    async def run_before(pilot: Pilot) -> None:
        await to_setup(pilot)
        await pilot.press("f7", "ctrl+n")
        await choose(pilot, "#limit-1-name", "lateral_jerk_max")
        await type_into(pilot, "#limit-1-value", "2.5")
        await pilot.press("ctrl+n", *"0.3m")
        await settle(pilot)

    assert snap_compare(app_for(state), terminal_size=size, run_before=run_before)


@SIZES
def test_help(snap_compare, state, size) -> None:
    async def run_before(pilot: Pilot) -> None:
        await to_setup(pilot)
        await pilot.press("f1")
        await until(pilot, lambda: isinstance(pilot.app.screen, HelpScreen))
        await settle(pilot)

    assert snap_compare(app_for(state), terminal_size=size, run_before=run_before)


@SIZES
def test_run_in_progress(snap_compare, state, monkeypatch, size) -> None:
    """Three iterations in, the tuner still working (the stand-in waits to be stopped)."""
    made: dict[str, object] = {}

    class MadeUpEvaluator(SerialEvaluator):
        def describe(self):
            return {**super().describe(), "kind": "threads", "threads": 2}

    def tune(problem, method, options, *, callback, stop: threading.Event, on_start, **_):
        made.update(zip(("start", "infos", "result"), made_up(problem.drives[0]), strict=True))
        on_start([made["start"]])
        for info in made["infos"][:3]:
            callback(info)
        stop.wait(60)
        return made["result"]

    monkeypatch.setattr(run_module, "make_run_evaluator", lambda dask: MadeUpEvaluator())
    monkeypatch.setattr(tuning, "tune", tune)

    async def run_before(pilot: Pilot) -> None:
        app = pilot.app
        await drive_loaded(pilot)
        config = dataclasses.replace(app.session.config, max_iter=10)
        app.push_screen(RunScreen(RunRequest(app.session.campaign, config)))
        await until(pilot, lambda: getattr(app.screen, "shown_iteration", 0) == 3)
        await settle(pilot)

    assert snap_compare(app_for(state), terminal_size=size, run_before=run_before)


def on_results(then: Callable[[Pilot], Awaitable[None]]) -> Callable[[Pilot], Awaitable[None]]:
    """Open the made-up results, then do ``then``."""

    async def run_before(pilot: Pilot) -> None:
        app = pilot.app
        await drive_loaded(pilot)
        request = app.session.request()
        result = made_up(request.drives[0])[2]
        app.push_screen(ResultsScreen(result, request, {}))
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen))
        await then(pilot)
        await settle(pilot)

    return run_before


@SIZES
def test_results(snap_compare, state, size) -> None:
    async def nothing(pilot: Pilot) -> None:
        pass

    assert snap_compare(app_for(state), terminal_size=size, run_before=on_results(nothing))


@SIZES
def test_results_kpis(snap_compare, state, size) -> None:
    """The KPI pane: start · tuned · recorded with better/worse marks, and a limit, from
    the made-up runs' KPIs as the engine computes them."""

    async def run_before(pilot: Pilot) -> None:
        app = pilot.app
        await drive_loaded(pilot)
        request = app.session.request()
        drive = request.drives[0]
        result = made_up(drive)[2]
        start, tuned = result.runs_initial, result.runs_final
        sections = {
            "kpis": kpi_report([drive], start, tuned, "paper_mpc").to_dict(),
            "limits": limits_section([Limit("lateral_jerk_max", 1.0)], [drive], tuned, "paper_mpc"),
        }
        app.push_screen(ResultsScreen(result, request, sections))
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen))
        await pilot.press("6")
        await settle(pilot)

    assert snap_compare(app_for(state), terminal_size=size, run_before=run_before)


@SIZES
def test_results_effort(snap_compare, state, size) -> None:
    """Pane 7: the lateral acceleration v²κ of the recording and of the made-up runs (the
    paper's planner commands curvature: it has no steering angle of its own)."""

    async def effort(pilot: Pilot) -> None:
        await pilot.press("7")

    assert snap_compare(app_for(state), terminal_size=size, run_before=on_results(effort))


@SIZES
def test_export(snap_compare, state, size) -> None:
    async def export(pilot: Pilot) -> None:
        await pilot.press("e")
        await until(pilot, lambda: isinstance(pilot.app.screen, ExportScreen))

    assert snap_compare(app_for(state), terminal_size=size, run_before=on_results(export))


def kept_runs(state: Path) -> list[RunRecord]:
    """Two runs of the test-track log in the history, as an earlier session left them."""
    sha256 = file_sha256(ROOT / LOG)
    lm_weights = np.where(HELD, P0, [0.002987, 4.43, 0.0001966, 10500.0, 2.26e-6])
    runs = []
    for number, (tuner, weights, cost, its, stopped) in enumerate(
        [("lm", lm_weights, 34.63, 24, False), ("gd", TUNED, 36.33, 4, True)], start=1
    ):
        history = [
            (i, 51.95 - (51.95 - cost) * i / its, 51.95 - (51.95 - cost) * i / its)
            for i in range(1, its + 1)
        ]
        runs.append(
            RunRecord(
                number=number,
                started=f"2026-12-14T09:{10 * number:02d}:00+00:00",
                log=str(ROOT / LOG),
                sha256=sha256,
                tuner=tuner,
                config={**TuningConfig().to_dict(), "tuner": tuner},
                max_iter=None,
                initial_weights=tuple(P0.tolist()),
                weights=tuple(weights.tolist()),
                cost_initial=51.95,
                cost_final=cost,
                deviations_initial={"d": 51.91, "theta": 0.03252, "kappa": 0.0002732},
                deviations_final={"d": cost - 0.02, "theta": 0.01423, "kappa": 9.174e-5},
                iterations=its,
                evaluations=2 * its + 11,
                wall_s=1.4 * number,
                interrupted=stopped,
                message="stopped by the user" if stopped else "converged",
                history=tuple(history),
                warnings=("w_kappa_dot ended 0.2 % (in log scale) below its upper bound 1e5",)
                if tuner == "lm"
                else (),
            )
        )
    history_store = History(state)
    for run in runs:
        history_store.add(run)
    return runs


async def to_history(pilot: Pilot) -> None:
    await drive_loaded(pilot)
    await pilot.press("h")
    await until(pilot, lambda: isinstance(pilot.app.screen, HistoryScreen))


@SIZES
def test_history(snap_compare, state, size) -> None:
    kept_runs(state)

    async def run_before(pilot: Pilot) -> None:
        await to_history(pilot)
        await pilot.press("down", "space", "up")  # run 1 marked, run 2 highlighted
        await settle(pilot)

    assert snap_compare(app_for(state), terminal_size=size, run_before=run_before)


def compare_on(pane: str) -> Callable[[Pilot], Awaitable[None]]:
    async def run_before(pilot: Pilot) -> None:
        await to_history(pilot)
        await pilot.press("space", "down", "c")
        await until(pilot, lambda: isinstance(pilot.app.screen, CompareScreen))
        screen = pilot.app.screen
        await until(pilot, lambda: None not in screen.replayed)
        await pilot.press(pane)
        await settle(pilot)

    return run_before


@pytest.fixture
def replayed(monkeypatch: pytest.MonkeyPatch) -> None:
    """The comparison's closed loops made up from the drive, the same on every machine."""

    def closed_loop(drive, settings, weights, *, backend, should_stop):
        gain = 0.8 if weights[0] == TUNED[0] else 0.6
        return run_of(drive, gain, 0.97, 36.0)

    monkeypatch.setattr(compare_module, "closed_loop", closed_loop)


@SIZES
def test_compare_tables(snap_compare, state, replayed, size) -> None:
    kept_runs(state)
    assert snap_compare(app_for(state), terminal_size=size, run_before=compare_on("1"))


@SIZES
def test_compare_plots(snap_compare, state, replayed, size) -> None:
    kept_runs(state)
    assert snap_compare(app_for(state), terminal_size=size, run_before=compare_on("2"))


@SIZES
def test_compare_kpis(snap_compare, state, replayed, size) -> None:
    """Both runs' KPIs from their replays, side by side with the recording's."""
    kept_runs(state)
    assert snap_compare(app_for(state), terminal_size=size, run_before=compare_on("4"))


@SIZES
def test_results_cost(snap_compare, state, size) -> None:
    async def cost_pane(pilot: Pilot) -> None:
        await pilot.press("4")

    assert snap_compare(app_for(state), terminal_size=size, run_before=on_results(cost_pane))


EXPLAINED = Diagnosis(
    warnings=(
        "w_kappa_dot = 9.6e4 is near its upper bound (1e5), where the tuner drifted because the "
        "drive does not determine it: hold w_kappa_dot at a value you trust.",
    ),
    explanations=(
        "This drive determines 2 of the 4 directions of the free weights; along the other 2 the "
        "cost does not change.",
        "w_kappa_dot is not determined by this drive: anything from 1e-3 to 1e2 fits within 1 % "
        "of the cost, with w_d moving along.",
        "w_d matters most: changing it by 10 % alone raises the cost by 0.29 %.",
    ),
)


@SIZES
def test_results_explained(snap_compare, state, size) -> None:
    async def run_before(pilot: Pilot) -> None:
        app = pilot.app
        await drive_loaded(pilot)
        result = dataclasses.replace(made_up(app.session.drives[0])[2], diagnosis=EXPLAINED)
        app.push_screen(ResultsScreen(result, app.session.request(), {}))
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen))
        await pilot.press("2")
        await settle(pilot)

    assert snap_compare(app_for(state), terminal_size=size, run_before=run_before)


APOLLO = Path("sample_logs/apollo_lqr.record")
APOLLO_CONF = Path("sample_logs/apollo/control_conf.pb.txt")
# made-up tuned ratios at the schedulers' five knots (the first of each held at the conf's 1)
APOLLO_TUNED = {
    "matrix_q_0": 0.02957, "matrix_q_2": 0.7825,
    "lat_err_ratio_1": 0.5225, "lat_err_ratio_2": 0.2722, "lat_err_ratio_3": 0.07769,
    "lat_err_ratio_4": 0.04004, "heading_err_ratio_1": 0.5468, "heading_err_ratio_2": 0.2602,
    "heading_err_ratio_3": 0.2035, "heading_err_ratio_4": 0.1223,
}  # fmt: skip


def apollo_result(drive: DriveLog) -> TuningResult:
    """Apollo's shipped conf as the start and made-up tuned values, the runs a smoothed
    recording (the steering, column 3, in the chassis' percent)."""
    spec = get_component("apollo_lqr")
    pairs = zip(spec.weight_names, spec.p0, strict=True)
    tuned = np.array([APOLLO_TUNED.get(name, p) for name, p in pairs])

    def run(gain: float, cost: float) -> ClosedLoopRun:
        smooth = np.convolve(np.asarray(drive.steer), np.ones(5) / 5, mode="same")
        states = np.column_stack([gain * drive.d, drive.theta, drive.kappa, gain * smooth])
        deviations = {"d": 0.96 * cost, "theta": 0.023 * cost, "kappa": 0.002 * cost}
        return ClosedLoopRun(
            states, states[:-1, 3], cost, deviations, np.array([]), series=spec.series
        )

    start, best = run(0.8, 0.18906), run(0.95, 0.035628)
    return dataclasses.replace(
        made_up(drive)[2],
        method="lm",
        weights=tuned,
        initial_weights=spec.p0.copy(),
        cost_initial=start.cost,
        cost_final=best.cost,
        deviations_initial=start.deviations,
        deviations_final=best.deviations,
        message="`ftol` termination condition is satisfied",
        runs_initial=[start],
        runs_final=[best],
        history=[(0, start.cost, start.cost), (6, best.cost, best.cost)],
        names=(),
        simulation={"component": "apollo_lqr"},
    )


def test_results_apollo_schedules(snap_compare, state) -> None:
    """Apollo's two gain schedulers as tables of knot speed against start and tuned ratio
    (pane 8, from the contract's gain_schedules), and its steering plotted in percent."""
    config = config_from_dict({"component": "apollo_lqr", "params": str(APOLLO_CONF)})

    async def run_before(pilot: Pilot) -> None:
        app = pilot.app
        await drive_loaded(pilot)
        result = apollo_result(app.session.drives[0])
        app.push_screen(ResultsScreen(result, app.session.request(), {}))
        await until(pilot, lambda: bool(app.screen.query("#plot-steer")))
        assert app.screen.query_one("#plot-steer", Plot).title == "steering [%]"
        await pilot.press("8")
        await settle(pilot)

    app = LattuneApp(
        APOLLO, config, start_dir=Path("sample_logs"), recent=RecentFiles(state),
        history=History(state),
    )  # fmt: skip
    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)


@pytest.fixture
def campaign_dir(tmp_path: Path) -> Path:
    """Three short planted drives and a manifest (two for training, one validates)."""
    folder = tmp_path / "campaign"
    folder.mkdir()
    for i, drive in enumerate(build_planted_campaign(3, 12.0, seed=7), start=1):
        write_drive_log(folder / f"road{i}.mcap", drive)
    (folder / "manifest.csv").write_text(
        "path,group,role\nroad1.mcap,day1,train\nroad2.mcap,day2,train\n"
        "road3.mcap,day3,validation\n"
    )
    return folder


@SIZES
def test_campaign_drive_table(snap_compare, state, campaign_dir, size) -> None:
    async def run_before(pilot: Pilot) -> None:
        await until(pilot, lambda: isinstance(pilot.app.screen, DriveScreen))
        await settle(pilot)

    app = app_for(state, log=campaign_dir / "manifest.csv")
    assert snap_compare(app, terminal_size=size, run_before=run_before)


@SIZES
def test_campaign_results_per_drive(snap_compare, state, campaign_dir, size) -> None:
    """Made-up runs on each training drive and a made-up validation: the Drives pane."""

    async def run_before(pilot: Pilot) -> None:
        app = pilot.app
        await until(pilot, lambda: isinstance(app.screen, DriveScreen))
        request = app.session.request()
        made = [made_up(drive) for drive in request.drives]
        result = dataclasses.replace(
            made[0][2],
            runs_initial=[m[0] for m in made],
            runs_final=[m[2].runs_final[0] for m in made],
        )
        entries = drive_entries(request.train, result.runs_initial, result.runs_final)
        validation = request.validation
        runs = [run_of(d.drive, 0.8, 0.97, 12.5) for d in validation]
        entries += drive_entries(
            validation, [run_of(d.drive, 0.35, 0.85, 17.0) for d in validation], runs
        )
        sections = {
            "validation": {"cost_initial": 17.0, "cost_final": 12.5, "gap": 1.042},
            "drives": entries,
        }
        app.push_screen(ResultsScreen(result, request, sections))
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen))
        await pilot.press("5")
        await settle(pilot)

    app = app_for(state, log=campaign_dir / "manifest.csv")
    assert snap_compare(app, terminal_size=size, run_before=run_before)


@SIZES
def test_bag_of_autoware(snap_compare, tmp_path, monkeypatch, size) -> None:
    """The shipped Autoware bag's topics and roles: each role's topic whole in its list,
    the type cut to its message name where the whole label does not fit (80 columns: it
    was cut at the list's edge, ``(autoware_planning_msgs/msg/Traj``)."""
    from lattune_tui.screens.bag import BagScreen

    monkeypatch.chdir(tmp_path)
    bag = shutil.copytree(ROOT / "sample_logs" / "autoware_mpc", tmp_path / "autoware_mpc")

    async def run_before(pilot: Pilot) -> None:
        await until(pilot, lambda: getattr(pilot.app.screen, "info", None) is not None)
        await settle(pilot)
        screen = pilot.app.screen
        assert isinstance(screen, BagScreen)
        shown = {}
        for role, kind in (("pose", "Odometry"), ("reference", "Trajectory"),
                           ("steering", "SteeringReport")):  # fmt: skip
            label = screen.query_one(f"#bag-{role}").query_one("#label")
            shown[role] = [label.render_line(y).text.strip() for y in range(label.size.height)]
            topic = screen.info.roles[role]
            count = next(t.count for t in screen.info.topics if t.topic == topic)
            whole = next(t.type for t in screen.info.topics if t.topic == topic)
            assert shown[role][0] in (f"{topic}  ({whole}, {count})", f"{topic}  ({kind}, {count})")
        assert ("autoware_planning_msgs" in shown["reference"][0]) is (size[0] > 80), shown

    app = app_for(tmp_path / "state", log=bag / "autoware_mpc.mcap", start_dir=Path("."))
    assert snap_compare(app, terminal_size=size, run_before=run_before)


@SIZES
def test_bag_without_reference(snap_compare, tmp_path, monkeypatch, size) -> None:
    """A bag of odometry alone: its topics, every field and the refusal that points to one."""
    monkeypatch.chdir(tmp_path)
    bag, _ = odometry_only_bag(Path("."))

    async def run_before(pilot: Pilot) -> None:
        await until(pilot, lambda: getattr(pilot.app.screen, "info", None) is not None)
        await settle(pilot)

    app = app_for(tmp_path / "state", log=bag, start_dir=Path("."))
    assert snap_compare(app, terminal_size=size, run_before=run_before)

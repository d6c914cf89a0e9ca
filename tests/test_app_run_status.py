"""What the run screen says before its first iteration and how much time it says is left:
a component compiling its kernels is named (Autoware's first run said "no data yet" for
10 s), and an lm run, which has no iteration limit, is bounded by its budget of
evaluations once a few runs have been timed (it said "time left unknown" throughout)."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import numpy as np
import pytest
from textual.widgets import Static

import lattune_core.tuning as tuning
import lattune_tui.screens.run as run_module
from lattune_core import ClosedLoopRun, IterationInfo
from lattune_core.config import config_from_dict
from lattune_core.errors import LattuneError
from lattune_core.evaluate.evaluator import SerialEvaluator
from lattune_core.tuners.lm import LevenbergMarquardtOptions
from lattune_tui.app import LattuneApp
from lattune_tui.history import History
from lattune_tui.messages import RunRequest
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.run import RunScreen, time_left
from lattune_tui.widgets.plot import Plot

from pilot_helpers import plain, sync, until

ROOT = Path(__file__).resolve().parents[1]


def info(iteration: int, evaluations: int, elapsed_s: float, progress=None) -> IterationInfo:
    weights = np.ones(5)
    return IterationInfo(iteration, 1.0, weights, 1.0, weights, evaluations, elapsed_s, progress)


def test_time_left_waits_for_a_few_timed_runs_then_bounds_by_the_budget() -> None:
    assert time_left(info(1, 2, 4.0), 100) == "timing the first runs…"
    assert time_left(info(2, 6, 10.0), 100) == "≤ 8m10s left"  # 98 more at 5 s each
    assert time_left(info(2, 6, 10.0, progress=0.25), 100) == "≈ 30.0 s left"
    assert time_left(info(2, 6, 10.0), None) == "time left unknown"  # ukf: no budget


def test_lm_without_an_iteration_limit_is_bounded_by_its_evaluations() -> None:
    """Each lm iteration evaluates the cost at least once: max_nfev bounds the iterations."""
    config = config_from_dict({"tuner": "lm"})
    nfev = LevenbergMarquardtOptions().max_nfev
    request = RunRequest((), config)
    assert request.iteration_limit() is None and request.iteration_budget() == nfev
    limited = RunRequest((), dataclasses.replace(config, max_iter=7))
    assert limited.iteration_budget() == 7


@pytest.fixture
def app(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> LattuneApp:
    monkeypatch.chdir(ROOT)
    config = config_from_dict({"component": "autoware_mpc", "tuner": "lm"})
    state = tmp_path / "state"
    return LattuneApp(
        Path("sample_logs/test_track.mcap"), config, start_dir=Path("sample_logs"),
        recent=RecentFiles(state), history=History(state),
    )  # fmt: skip


@sync
async def test_the_first_run_says_it_compiles_the_kernels_then_how_long_is_left(
    app, monkeypatch
) -> None:
    compiled, go_on = threading.Event(), threading.Event()
    warmed: list[str] = []

    def warm(name: str) -> None:  # the compilation, held until the test has looked
        warmed.append(name)
        go_on.wait(30)

    def tune(problem, method, options, *, callback, stop, on_start, **_):
        run = ClosedLoopRun(
            np.zeros((problem.drives[0].n_samples, 4)), np.zeros(1), 2.0, {}, np.array([]), ()
        )
        on_start([run])
        weights = problem.bounds.p0
        for i in (1, 2):
            callback(IterationInfo(i, 2.0 - i / 10, weights, 2.0 - i / 10, weights, 3 * i, 2.0 * i))
        stop.wait(30)
        raise LattuneError("the stand-in tuner has nothing to return")

    monkeypatch.setattr(run_module, "needs_warming", lambda name: not compiled.is_set())
    monkeypatch.setattr(run_module, "warm_component", warm)
    monkeypatch.setattr(run_module, "make_run_evaluator", lambda dask: SerialEvaluator())
    monkeypatch.setattr(tuning, "tune", tune)
    async with app.run_test(size=(80, 24)) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the drive")
        app.push_screen(RunScreen(RunRequest(app.session.campaign, app.session.config)))
        await until(pilot, lambda: isinstance(app.screen, RunScreen), "the run")
        screen = app.screen
        status = screen.query_one("#run-status", Static)
        await until(pilot, lambda: "compiling" in plain(status), "the compilation said")
        assert "compiling autoware_mpc's kernels" in plain(status) and warmed == ["autoware_mpc"]
        cost = screen.query_one("#plot-cost", Plot)
        assert "no data yet" not in cost.render().plain
        compiled.set()
        go_on.set()
        await until(pilot, lambda: screen.shown_iteration == 2, "two iterations")
        await until(pilot, lambda: "left" in plain(status), "the time left")
        # 2 s an iteration, at most max_nfev iterations in all
        left = (LevenbergMarquardtOptions().max_nfev - 2) * 2.0
        assert f"≤ {run_module.duration(left)} left" in plain(status)

"""Issue 18's last app pieces, at 80×24 with the real engine: one campaign runner for the app
and ``--batch`` (folds in the app too), the run screen's start and best runs made once,
comparison replays that stop, and keys typed ahead of a focus change."""

from __future__ import annotations

import json
import threading
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from test_cli import lattune
from textual import events
from textual.containers import VerticalScroll
from textual.widgets import Select, Static

import lattune_tui.screens.compare as compare_module
import lattune_tui.screens.run as run_module
from lattune_bench.samples import build_planted_campaign
from lattune_core import tune
from lattune_core.closed_loop import Stopped, closed_loop
from lattune_core.evaluate.evaluator import COST, ThreadedEvaluator, Want
from lattune_core.io import write_drive_log
from lattune_tui.history import RunRecord
from lattune_tui.messages import RunRequest
from lattune_tui.screens.compare import CompareScreen
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.history import HistoryScreen
from lattune_tui.screens.setup import SetupScreen

from conftest import SAMPLES, fastest_backend
from pilot_helpers import (
    SIZE,
    make_app,
    open_setup,
    plain,
    run_to_results,
    sync,
    type_into,
    until,
    watch_runs,
)


@pytest.fixture(scope="module")
def roads(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three short planted drives, each its own group: two train, the third validates."""
    folder = tmp_path_factory.mktemp("roads")
    names = ("road1.mcap", "road2.mcap", "road3.mcap")
    for name, drive in zip(names, build_planted_campaign(3, 12.0, seed=7), strict=True):
        write_drive_log(folder / name, drive)
    (folder / "manifest.toml").write_text(
        '[[drive]]\npath = "road1.mcap"\ngroup = "day1"\n\n'
        '[[drive]]\npath = "road2.mcap"\ngroup = "day2"\n\n'
        '[[drive]]\npath = "road3.mcap"\ngroup = "day3"\nrole = "validation"\n'
    )
    return folder


@pytest.mark.slow
@sync
async def test_the_app_cross_validates_as_batch_does(tmp_path, roads) -> None:
    """Folds in the app: the set-up's folds field, run through the same campaign runner as
    ``--batch --folds``, gives the same folds, validation and drives, number for number."""
    manifest = roads / "manifest.toml"
    app = make_app(tmp_path, manifest, tuner="gd", max_iter=2)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        await type_into(pilot, "#folds", "3")  # two groups train: three folds cannot be
        await until(pilot, lambda: "folds" in plain(setup.query_one("#setup-status")), "refusal")
        assert "only 2 group(s)" in plain(setup.query_one("#setup-status"))
        await type_into(pilot, "#folds", "2")
        await until(pilot, lambda: app.session.folds == 2, "the draft's folds")
        assert "then 2 folds" in plain(setup.query_one("#setup-status"))
        results = await run_to_results(pilot)
        sections = results.sections
        await pilot.press("5")
        await pilot.pause()
        text = plain(results.query_one("#results-folds", Static))
        # the pane's text is not cut: its scroll fills the pane (a style meant for the drive
        # summary's table, also #drives, held the pane to 9 rows)
        pane = results.query_one("TabPane#drives")
        assert pane.query_one(VerticalScroll).region.height == pane.region.height > 9
    assert "2-fold cross-validation" in text and "road1.mcap" in text and "road2.mcap" in text
    out = tmp_path / "batch.json"
    proc = lattune(
        "--batch", str(manifest), "--folds", "2", "--tuner", "gd", "--max-iter", "2",
        "--backend", fastest_backend(), "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "cross-validation: fold 2 of 2" in proc.stderr
    doc = json.loads(out.read_text())
    for key in ("folds", "validation", "drives", "cost_channels"):
        assert json.loads(json.dumps(sections[key])) == doc[key], key


class CountingEvaluator(ThreadedEvaluator):
    """The real threaded evaluator, noting what each call asked for; ``runs_are_local``
    False treats it as a cluster's, whose runs would cross the network."""

    def __init__(self, runs_are_local: bool) -> None:
        super().__init__()
        self.runs_are_local = runs_are_local
        self.asked: list[tuple[np.ndarray, Want]] = []

    def evaluate(self, weights, *, want=COST, should_stop=None):
        self.asked.append((np.atleast_2d(weights).copy(), want))
        return super().evaluate(weights, want=want, should_stop=should_stop)


@pytest.mark.parametrize("runs_are_local", [True, False], ids=["threads", "as-a-cluster"])
@sync
async def test_the_run_screen_makes_the_start_once_and_fetches_best_runs_once_per_improvement(
    tmp_path, monkeypatch, runs_are_local: bool
) -> None:
    """The start weights are run once (the tuner's own start run feeds the plot). From a
    cluster the best weights' runs are fetched once per improvement, not brought back by
    every evaluation; here, where keeping them is free, no run is made for the plot."""
    made: list[CountingEvaluator] = []

    def evaluator(dask: str | None) -> CountingEvaluator:
        made.append(CountingEvaluator(runs_are_local))
        return made[-1]

    monkeypatch.setattr(run_module, "make_run_evaluator", evaluator)
    app = make_app(tmp_path, SAMPLES / "planted.mcap", tuner="gd", max_iter=4)
    runs = watch_runs(app)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        results = await run_to_results(pilot)
    ((evaluator_used,), result, (screen,)) = made, results.result, runs
    asked = evaluator_used.asked
    with_runs = [w for w, want in asked if want.runs and not want.sensitivities]
    at_start = [w for w in with_runs if np.allclose(w[0], result.initial_weights, rtol=1e-9)]
    assert len(at_start) == 1  # the start, once
    tuning = asked[: max(i for i, (_, want) in enumerate(asked) if want.runs) + 1]
    singles = [want for w, want in tuning if len(w) == 1 and not want.sensitivities]
    improvements = {best for _, _, best in result.history if best < result.cost_initial}
    if runs_are_local:
        assert all(want.runs for want in singles)  # kept with each evaluation, at no cost
    else:
        assert 1 <= len(with_runs) - 1 <= len(improvements)  # then once per new best
    assert sum(r.cost for r in screen.start_runs) == result.cost_initial
    assert sum(r.cost for r in screen.latest.best_runs) == screen.latest.best_cost


def kept(app, iterations: tuple[int, ...]) -> None:
    """Real gd runs of the open log (``iterations`` each) in the app's history."""
    request = RunRequest(app.session.campaign, app.session.config)
    for number, limit in enumerate(iterations, start=1):
        result = tune(request.problem(), "gd", max_iter=limit, explain=False)
        record = RunRecord.of(
            result, request, log=str(app.session.log), sha256=app.session.sha256,
            number=number, started=datetime(2026, 12, 21, 9, number, tzinfo=UTC),
        )  # fmt: skip
        app.history.add(record)
        app.session.runs.append(record)


@pytest.mark.slow
@sync
async def test_a_comparison_s_replays_stop_on_escape_and_on_s(tmp_path, monkeypatch) -> None:
    """The replays run the real engine with the screen's stop event: Escape (leaving) and
    **s** end them at their next sample; nothing is drawn from a stopped replay."""
    outcomes: list[str] = []

    def held_replay(drive, sim, weights, *, backend, should_stop):
        """The real closed loop, once the test has pressed its key (a replay in progress)."""
        for _ in range(600):
            if should_stop():
                break
            threading.Event().wait(0.05)
        try:
            run = closed_loop(drive, sim, weights, backend=backend, should_stop=should_stop)
        except Stopped:
            outcomes.append("stopped")
            raise
        outcomes.append("finished")
        return run

    monkeypatch.setattr(compare_module, "closed_loop", held_replay)
    app = make_app(tmp_path, SAMPLES / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the summary")
        kept(app, (1, 2))
        for key in ("escape", "s"):
            outcomes.clear()
            await pilot.press("h")
            await until(pilot, lambda: isinstance(app.screen, HistoryScreen), "the history")
            await pilot.press("space", "down", "c")
            await until(pilot, lambda: isinstance(app.screen, CompareScreen), "the comparison")
            compare = app.screen
            assert compare.replaying and "s" in {k.key for k in compare.query("FooterKey")}
            await pilot.press(key)
            await until(pilot, lambda: len(outcomes) == 2, "both replays to end", timeout=10)
            assert outcomes == ["stopped", "stopped"] and compare.replayed == [None, None]
            if key == "escape":
                assert isinstance(app.screen, HistoryScreen)
            else:
                assert app.screen is compare and not compare.replaying
                await pilot.pause()
                assert "s" not in {k.key for k in compare.query("FooterKey")}
                await pilot.press("escape")
            await until(pilot, lambda: isinstance(app.screen, HistoryScreen), "the history")
            await pilot.press("escape")
            await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the summary")


@sync
async def test_f3_then_enter_typed_ahead_opens_the_tuner_list(tmp_path) -> None:
    """F3 and Enter arriving together (a loaded machine, a fast typist over SSH): Enter goes
    to the tuner it was meant for, not to the weight field F3 left."""
    app = make_app(tmp_path, SAMPLES / "planted.mcap")
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        assert app.focused is not None and app.focused.id == "w_d-start"
        app.post_message(events.Key("f3", None))  # both queued before either is handled
        app.post_message(events.Key("enter", "\r"))
        select = setup.query_one("#tuner", Select)
        await until(pilot, lambda: select.expanded, "the tuner list", timeout=5)
        assert isinstance(app.screen, SetupScreen)


def test_every_key_the_readme_s_app_section_names_is_bound() -> None:
    """The README's app section beside the app: each key it names is a binding of the app,
    a screen or the browser (digits of a range `1`–`4` each), and the other way round each
    screen it names exists."""
    import re

    from textual.binding import Binding

    from lattune_tui.app import LattuneApp
    from lattune_tui.screens import (
        bag,
        compare,
        confirm,
        drive,
        export,
        help,
        history,
        open,
        results,
        run,
        setup,
    )  # fmt: skip

    from conftest import ROOT

    text = (ROOT / "README.md").read_text()
    section = text[text.index("## The app") : text.index("## Tuning headless")]
    named = set(re.findall(r"`([a-z0-9?])`", section))
    for first, last in re.findall(r"`([0-9])`–`([0-9])`", section):
        named |= {str(d) for d in range(int(first), int(last) + 1)}
    named |= {k.lower() for k in re.findall(r"\b(Ctrl\+[A-Z]|F[0-9])\b", section)}
    named |= {"escape"} if "Escape" in section else set()
    owners = [LattuneApp, open.LogTree]
    for module in (bag, compare, confirm, drive, export, help, history, open, results, run, setup):
        owners += [
            v for v in vars(module).values() if isinstance(v, type) and "BINDINGS" in vars(v)
        ]
    bound = set()
    for owner in owners:
        for binding in vars(owner)["BINDINGS"]:
            keys = binding.key if isinstance(binding, Binding) else binding[0]
            bound |= set(keys.split(","))
    bound = {"?" if k == "question_mark" else k for k in bound}
    bound.add(LattuneApp.COMMAND_PALETTE_BINDING)  # Textual's own
    assert named and named <= bound, sorted(named - bound)
    for screen in ("Drive summary", "Set up", "Run", "Results", "History", "Drives"):
        assert f"**{screen}**" in section

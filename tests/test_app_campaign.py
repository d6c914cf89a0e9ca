"""The app on several logs at once: a campaign opened from a manifest, a folder or marked files,
tuned on its training drives and scored on its validation drives; where the closed loops run
(a real local Dask cluster); a global tuner with a tiny budget. Real engine, small drives."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from textual.widgets import DataTable, Input, Static, TabbedContent

import lattune_tui.screens.drive as drive_module
from lattune_bench.samples import build_planted_campaign
from lattune_core.campaign import expand_logs, load_campaign
from lattune_core.io import load, write_drive_log
from lattune_tui.screens.campaign import CampaignScreen
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.export import ExportScreen
from lattune_tui.screens.open import LogTree, OpenScreen, is_manifest
from lattune_tui.screens.results import ResultsScreen
from lattune_tui.screens.run import RunScreen
from lattune_tui.session import campaign_key, single_log

from pilot_helpers import (
    SIZE,
    choose,
    footer_actions,
    make_app,
    open_setup,
    plain,
    run_to_results,
    setup_ready,
    sync,
    type_into,
    until,
    watch_runs,
)

ROADS = ("road1.mcap", "road2.mcap", "road3.mcap")


@pytest.fixture(scope="module")
def roads(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three short planted drives and a manifest: two days for training, the third validates."""
    folder = tmp_path_factory.mktemp("campaign")
    for name, drive in zip(ROADS, build_planted_campaign(3, 12.0, seed=7), strict=True):
        write_drive_log(folder / name, drive)
    (folder / "manifest.toml").write_text(
        '[[drive]]\npath = "road1.mcap"\ngroup = "day1"\n\n'
        '[[drive]]\npath = "road2.mcap"\ngroup = "day2"\n\n'
        '[[drive]]\npath = "road3.mcap"\ngroup = "day3"\nrole = "validation"\n'
    )
    return folder


def table_rows(screen: DriveScreen) -> list[list[str]]:
    table = screen.query_one("#drives", DataTable)
    return [[str(cell) for cell in table.get_row_at(i)] for i in range(table.row_count)]


async def open_path(pilot, path: Path) -> None:
    """Back to the open screen and type ``path`` (a log, a folder's log or a manifest)."""
    app = pilot.app
    await pilot.press("o")
    await until(pilot, lambda: isinstance(app.screen, OpenScreen), "the open screen")
    await type_into(pilot, "#path", str(path))
    await pilot.press("enter")


async def drive_screen(pilot, logs: int) -> DriveScreen:
    app = pilot.app
    await until(
        pilot,
        lambda: (
            isinstance(app.screen, DriveScreen)
            and len({d.path for d in app.session.campaign}) == logs
        ),
        f"the drive summary of {logs} log(s)",
    )
    await pilot.pause()
    return app.screen


async def mark_and_open(pilot, names: tuple[str, ...], *, open_now: bool = True) -> None:
    """In the tree, mark each of ``names`` (m), then open the marked logs (c) and, unless
    not ``open_now``, open them with the roles offered (Enter)."""
    tree = pilot.app.screen.query_one(LogTree)
    tree.focus()
    await until(pilot, lambda: len(tree.root.children) >= len(ROADS), "the tree's files")
    for node in tree.root.children:
        if Path(node.data.path).name in names:
            tree.move_cursor(node)
            await pilot.press("m")
    assert [p.name for p in tree.marked] == list(names)
    assert "Open marked" in footer_actions(pilot)
    await pilot.press("c")  # their roles and groups first: all train, each its own group
    await until(pilot, lambda: isinstance(pilot.app.screen, CampaignScreen), "the roles")
    if open_now:
        await pilot.press("enter")


@sync
async def test_marked_logs_are_given_roles_and_groups_before_they_open(tmp_path, roads) -> None:
    app = make_app(tmp_path, start_dir=roads)
    async with app.run_test(size=SIZE) as pilot:
        await mark_and_open(pilot, ROADS, open_now=False)
        roles = app.screen
        await pilot.press("v", "v")  # road1: validation, and back to train
        await pilot.press("down", "down", "v")  # road3 validates
        await pilot.press("up", "g")
        await type_into(pilot, "#campaign-group", "days")
        await pilot.press("enter", "up", "g")
        await type_into(pilot, "#campaign-group", "days")
        await pilot.press("enter")
        rows = [[str(c) for c in roles.query_one(DataTable).get_row_at(i)] for i in range(3)]
        assert [r[1:] for r in rows] == [["train", "days"], ["train", "days"],
                                         ["validation", "its own"]]  # fmt: skip
        await pilot.press("enter")  # open the campaign
        drive = await drive_screen(pilot, 3)
        rows = table_rows(drive)
        assert [r[5] for r in rows] == ["train", "train", "validation"]
        assert [r[6] for r in rows] == ["days", "days", ""]
        assert [d.role for d in app.session.campaign] == ["train", "train", "validation"]
        assert len(app.session.drives) == 2  # the validation log is never tuned on
        # with no training log left, the campaign is not opened, and the user is told why
        await pilot.press("o")
        await until(pilot, lambda: isinstance(app.screen, OpenScreen), "the open screen")
        await mark_and_open(pilot, ROADS[:1], open_now=False)
        await pilot.press("v", "enter")
        assert isinstance(app.screen, CampaignScreen)
        assert "needs a training log" in plain(app.screen.query_one("#campaign-status", Static))


@sync
async def test_roles_and_groups_change_after_the_campaign_opened(
    tmp_path, roads, monkeypatch
) -> None:
    """From the drive summary's table: v makes a log validate, g names its group. The session
    holds the change (its runs are those kept under the new key) and J at the start weights
    is said as ``--batch`` counts it for the same roles; the last training log stays."""
    from lattune_core.campaign import LogEntry
    from lattune_tui.batch import _load
    from lattune_tui.format import number

    app = make_app(tmp_path, start_dir=roads)
    async with app.run_test(size=SIZE) as pilot:
        await mark_and_open(pilot, ROADS)
        drive = await drive_screen(pilot, 3)
        opened_key = app.session.sha256
        assert {"Role", "Group"} <= footer_actions(pilot)
        change = drive.query_one("#campaign-change", Static)
        await pilot.press("down", "down", "v")  # road3 validates
        await until(pilot, lambda: "on the validation drive" in plain(change), "J said")
        assert [r[5] for r in table_rows(drive)] == ["train", "train", "validation"]
        assert [d.role for d in app.session.campaign] == ["train", "train", "validation"]
        config = app.session.config
        train, validation = _load([roads / n for n in ROADS[:2]], [roads / ROADS[2]], config, False)
        j_train, j_validation = (
            sum(
                r.cost
                for r in config.problem(tuple(d.drive for d in part)).evaluate(config.bounds.p0)
            )
            for part in (train, validation)
        )
        assert plain(change) == (
            "road3.mcap: validation (scored after the run), its own group; J at the start "
            f"weights: {number(j_train, 4)} on the 2 training drives, "
            f"{number(j_validation, 4)} on the validation drive"
        )
        entries = [LogEntry(roads / n) for n in ROADS[:2]] + [
            LogEntry(roads / ROADS[2], role="validation")
        ]
        reopened = load_campaign(entries, load)
        assert app.session.sha256 == campaign_key(reopened) != opened_key
        assert "1 for validation" in plain(drive.query_one("#campaign-summary", Static))

        costed = []  # a group changes only the folds: its J is the one just said
        monkeypatch.setattr(drive_module, "start_cost", lambda *a: costed.append(a) or "?")
        await pilot.press("up", "up", "g")
        await type_into(pilot, "#drive-group", "days")
        await pilot.press("enter")
        await until(pilot, lambda: app.session.campaign[0].group == "days", "the group")
        assert [r[6] for r in table_rows(drive)] == ["days", "", ""]
        await until(pilot, lambda: "J at the start weights:" in plain(change), "J again")
        assert plain(change).startswith("road1.mcap: train (tuned on), group days")
        assert plain(change).endswith(f"{number(j_validation, 4)} on the validation drive")
        assert not costed
        await pilot.press("v", "down", "v")  # road1 validates; road2 is the last training log
        await until(pilot, lambda: "needs a training log" in plain(change), "the refusal")
        assert [d.role for d in app.session.campaign] == ["validation", "train", "validation"]


@pytest.mark.slow
@sync
async def test_a_manifest_campaign_is_tuned_on_its_training_drives_and_validated(
    tmp_path, roads, planted_path
) -> None:
    app = make_app(tmp_path, start_dir=roads)
    async with app.run_test(size=SIZE) as pilot:
        await type_into(pilot, "#path", str(roads / "manifest.toml"))
        await pilot.press("enter")
        drive = await drive_screen(pilot, 3)
        rows = table_rows(drive)
        assert [r[0] for r in rows] == list(ROADS)
        assert [r[5] for r in rows] == ["train", "train", "validation"]
        assert [r[6] for r in rows] == ["day1", "day2", "day3"]
        assert "1 for validation" in plain(drive.query_one("#campaign-summary", Static))
        assert [d.role for d in app.session.campaign] == ["train", "train", "validation"]
        assert len(app.session.drives) == 2  # the tuner sees the training drives only
        await pilot.press("down")  # the plots follow the drive under the cursor
        assert "road2.mcap" in drive.query_one("#plot-d").title

        await open_setup(pilot)
        await type_into(pilot, "#max-iter", "2")
        results = await run_to_results(pilot)
        result, sections = results.result, results.sections
        assert len(result.runs_final) == 2  # tuned on the two training drives
        entries = sections["drives"]
        assert [Path(e["path"]).name for e in entries] == list(ROADS)
        assert [e["role"] for e in entries] == ["train", "train", "validation"]
        assert [e["cost_final"] for e in entries[:2]] == pytest.approx(result.costs_final)
        validation = sections["validation"]
        assert validation["cost_final"] == pytest.approx(entries[2]["cost_final"])
        assert validation["gap"] > 0
        await pilot.press("5")
        assert results.query_one(TabbedContent).active == "drives"
        table = plain(results.query_one("#results-drives-table", Static))
        assert "road3.mcap validation" in table
        assert "generalisation gap" in plain(results.query_one("#results-gap", Static))

        await pilot.press("e")  # the same document as --batch: drives and validation
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export screen")
        path = app.screen.query_one("#export-path", Input).value
        assert path.endswith(f"{roads.name}/{roads.name}-gd.json")  # named after their folder
        out = tmp_path / "campaign.json"
        await type_into(pilot, "#export-path", str(out))
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "back to the results")
        document = json.loads(out.read_text())
        assert [Path(e["path"]).name for e in document["drives"]] == list(ROADS)
        assert document["validation"]["gap"] == pytest.approx(validation["gap"])
        assert len(document["log"]) == 2  # provenance of the training logs

        # results → a single log: today's summary, no table
        await open_path(pilot, planted_path)
        single = await drive_screen(pilot, 1)
        assert not single.query("#drives") and single.query_one("#summary").display
        assert len(app.session.campaign) == 1 and app.session.campaign[0].role == "train"

        # → a campaign again, from two marked files
        await pilot.press("o")
        await until(pilot, lambda: isinstance(app.screen, OpenScreen), "the open screen")
        await mark_and_open(pilot, ROADS[:2])
        again = await drive_screen(pilot, 2)
        assert [r[0] for r in table_rows(again)] == list(ROADS[:2])
        open_screen = next(s for s in app.screen_stack if isinstance(s, OpenScreen))
        assert open_screen.query_one(LogTree).marked == []  # opened: marks cleared


@pytest.mark.slow
@sync
async def test_stop_a_campaign_run_then_open_a_folder(tmp_path, roads) -> None:
    app = make_app(tmp_path, start_dir=roads)
    async with app.run_test(size=SIZE) as pilot:
        await mark_and_open(pilot, ROADS[1:])
        await drive_screen(pilot, 2)
        await open_setup(pilot)
        await type_into(pilot, "#tuner-gd--tolerance", "0")  # never converges by itself
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, RunScreen), "the run screen")
        run = app.screen
        await until(pilot, lambda: run.latest is not None, "the first iteration")
        assert "Next drive" in footer_actions(pilot)  # the campaign's cost, one drive's curves
        assert "best J over 2 drives" in str(run.query_one("#run-status", Static).render())
        await pilot.press("n")
        await pilot.pause()
        assert run.shown == 1 and "2/2 road3.mcap" in run.query_one("#plot-d").title
        await pilot.press("s")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "the results")
        assert app.screen.result.interrupted
        assert "validation" not in app.screen.sections  # no validation drive in this one
        await pilot.press("7", "n")  # the next drive's a_y, pane 7 kept in view
        await pilot.pause()
        results = app.screen
        assert results.query_one(TabbedContent).active == "effort"
        title = results.query_one("#plot-lateral-acceleration").title
        assert title == "a_y = v²κ [m/s²] · 2/2 road3.mcap"
        await pilot.press("o")
        await until(pilot, lambda: isinstance(app.screen, OpenScreen), "the open screen")
        tree = app.screen.query_one(LogTree)
        tree.focus()
        tree.move_cursor(tree.root.children[0])
        await pilot.press("d")  # every log of the folder the cursor is in
        drive = await drive_screen(pilot, 3)
        assert [r[0] for r in table_rows(drive)] == list(ROADS)
        assert [r[5] for r in table_rows(drive)] == ["train"] * 3


@sync
async def test_a_bad_manifest_is_refused_in_place(tmp_path, roads) -> None:
    manifest = tmp_path / "bad.csv"
    manifest.write_text(f"path,role\n{roads / 'road1.mcap'},train\n{tmp_path / 'gone.mcap'},\n")
    app = make_app(tmp_path, start_dir=roads)
    async with app.run_test(size=SIZE) as pilot:
        await type_into(pilot, "#path", str(manifest))
        await pilot.press("enter")
        status = app.screen.query_one("#open-status", Static)
        await until(pilot, lambda: status.has_class("-error"), "the error")
        assert "gone.mcap, which does not exist" in plain(status)
        assert isinstance(app.screen, OpenScreen) and not app.session.campaign


@pytest.mark.slow
@sync
async def test_compute_on_a_local_dask_cluster_from_the_setup(tmp_path, planted_path) -> None:
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        await type_into(pilot, "#compute", "local:0")
        assert "local:N needs a number of workers" in app.session.problems[0]
        await type_into(pilot, "#compute", "local:1")
        assert app.session.config.dask == "local:1" and not app.session.problems
        assert "on Dask local:1" in plain(setup.query_one("#setup-status", Static))
        await pilot.press("ctrl+s")  # saved with the config, read back by Ctrl+L
        await type_into(pilot, "#prompt-path", str(tmp_path / "c.toml"))
        await pilot.press("enter")
        await until(pilot, lambda: (tmp_path / "c.toml").exists(), "the saved config")
        assert 'dask = "local:1"' in (tmp_path / "c.toml").read_text()
        await type_into(pilot, "#compute", "")
        assert app.session.config.dask is None
        await pilot.press("ctrl+l")
        await type_into(pilot, "#prompt-path", str(tmp_path / "c.toml"))
        await pilot.press("enter")
        await until(pilot, lambda: app.session.config.dask == "local:1", "the loaded config")
        assert setup.query_one("#compute", Input).value == "local:1"

        await type_into(pilot, "#max-iter", "2")
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, RunScreen), "the run screen")
        run = app.screen
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "the results", 180)
        # what the run's status line says from the cluster's start on (a run over within
        # one redraw tick of it, as in a fresh clone, ends before the line is drawn again)
        assert "a local Dask cluster at tcp://127.0.0.1:" in run._status()
        result = app.screen.result
        assert result.compute["kind"] == "dask" and result.compute["workers"] == 1
        assert result.iterations == 2
        assert "local Dask cluster" in str(app.screen.query_one("#results-summary").render())


@pytest.mark.slow
@sync
async def test_an_unreachable_cluster_is_said_in_place(tmp_path, planted_path) -> None:
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        await type_into(pilot, "#compute", str(tmp_path / "no-scheduler.json"))
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, RunScreen), "the run screen")
        run = app.screen
        await until(pilot, lambda: run.failed is not None, "the failure", timeout=60)
        assert "no-scheduler.json" in run.failed
        assert "failed" in str(run.query_one("#run-status", Static).render())
        assert "Back" in footer_actions(pilot)
        await pilot.press("escape")
        await until(pilot, lambda: setup_ready(app), "back to the set-up")


@pytest.mark.slow
@sync
async def test_a_global_tuner_shows_its_progress_and_options(tmp_path, planted_path) -> None:
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        await choose(pilot, "#tuner", "cmaes")
        assert "CMA-ES" in str(setup.query_one("#tuner-help", Static).render())
        assert "budget of closed-loop runs" in setup.help_topic()
        await type_into(pilot, "#tuner-cmaes--max_evaluations", "30")
        await type_into(pilot, "#max-iter", "2")
        runs = watch_runs(app)
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "the results")
        results, (run,) = app.screen, runs
        assert run.latest is not None and run.latest.iteration >= 1  # progress was shown
        assert results.result.method == "cmaes" and results.result.evaluations > 1


def test_a_campaigns_history_key_is_its_logs_and_roles_in_any_order(roads) -> None:
    drives = load_campaign(expand_logs([roads / "manifest.toml"]), load=load)
    key = campaign_key(drives)
    assert key == campaign_key(drives[::-1]) and len(key) == 64
    as_train = [dataclasses.replace(d, role="train") for d in drives]
    assert campaign_key(as_train) != key  # another role, another campaign
    single = single_log(roads / "road1.mcap", [drives[0].drive])
    assert campaign_key(single) == drives[0].drive.sha256  # a single log keeps its runs
    unhashed = dataclasses.replace(drives[0].drive, sha256=None)
    assert campaign_key([dataclasses.replace(drives[0], drive=unhashed), *drives[1:]]) is None


def test_only_manifests_show_beside_the_logs(tmp_path) -> None:
    (tmp_path / "lattune.toml").write_text('tuner = "lm"\n')
    (tmp_path / "m.toml").write_text('[[drive]]\npath = "a.mcap"\n')
    (tmp_path / "m.csv").write_text("group, path\nday1,a.mcap\n")
    (tmp_path / "other.csv").write_text("time,value\n1,2\n")
    assert [
        is_manifest(tmp_path / n) for n in ("lattune.toml", "m.toml", "m.csv", "other.csv")
    ] == [
        False,
        True,
        True,
        False,
    ]

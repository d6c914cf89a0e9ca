"""The set-up's Limits box and what a limited run shows: the app driven by its keys on the
sample drive and the real engine, each refusal checked against the config's own words."""

from __future__ import annotations

import numpy as np
import pytest
from textual.widgets import Input, Select, Static

from lattune_core.config import config_from_dict, load_config
from lattune_core.errors import ConfigError
from lattune_core.explain.kpis import NAMES
from lattune_core.io import file_sha256
from lattune_core.limits import COUNTED, Limit, limits_section
from lattune_tui.screens.path_prompt import PathPrompt
from lattune_tui.screens.setup import SetupScreen
from lattune_tui.widgets.limits_form import LimitsForm, kpi_choices, parse_limits
from lattune_tui.widgets.plot import Plot

from conftest import fastest_backend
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
)


def config_says(name: str, value: object) -> str:
    """What a config file's ``[limits]`` says of ``name = value``."""
    with pytest.raises(ConfigError) as refused:
        config_from_dict({"limits": {name: value}})
    return str(refused.value)


@pytest.mark.parametrize(
    ("name", "text", "value"),
    [
        ("lateral_jerk_max", "2.5m", "2.5m"),  # not a number
        ("lateral_jerk_max", "", ""),
        ("lateral_error_max", "-0.3", -0.3),  # not positive
        ("lateral_error_max", "inf", float("inf")),
        ("steering_reversals_per_km", "3", 3.0),  # counted: no gradient
    ],
)
def test_a_row_is_refused_in_the_configs_words(name: str, text: str, value: object) -> None:
    limits, problems = parse_limits([(name, text)])
    assert limits == () and problems == [config_says(name, value)]


def test_rows_make_the_limits_a_config_would() -> None:
    rows = [("lateral_jerk_max", " 2.5 "), ("lateral_error_p95", "3e-1")]
    limits, problems = parse_limits(rows)
    table = {"lateral_jerk_max": 2.5, "lateral_error_p95": 0.3}
    assert problems == [None, None]
    assert limits == config_from_dict({"limits": table}).limits
    twice, problems = parse_limits([*rows, ("lateral_jerk_max", "3")])
    assert twice == limits and problems[:2] == [None, None] and "twice" in problems[2]


def test_every_kpi_is_offered_and_the_counted_ones_are_marked() -> None:
    choices = kpi_choices()
    assert [value for _, value in choices] == list(NAMES)
    assert [value for label, value in choices if label.endswith("✗")] == list(COUNTED)


def rows_of(setup: SetupScreen) -> list[tuple[str, str]]:
    """What the Limits box shows, row by row."""
    form = setup.query_one(LimitsForm)
    names = [str(s.value) for s in form.query(Select)]
    values = [field.value for field in form.query(Input)]
    return list(zip(names, values, strict=True))


@pytest.mark.slow
@sync
async def test_a_limit_entered_in_the_form_is_kept_by_the_run(tmp_path, planted_path) -> None:
    """F7 and Ctrl+N add rows, a refusal is the config's, Ctrl+O removes, a config's
    [limits] fill the rows; the short run tunes within the limit, the results say so beside
    the KPIs and plot a_y, and the history and the saved config keep it."""
    app = make_app(tmp_path, planted_path)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        await pilot.press("f7")
        assert isinstance(app.focused, LimitsForm)  # no row yet: the box holds the focus
        assert "Add limit" in footer_actions(pilot) and "Remove" not in footer_actions(pilot)
        await pilot.press("ctrl+n", *"0.3", "ctrl+n", *"4")
        await pilot.pause()
        assert rows_of(setup) == [("lateral_error_rms", "0.3"), ("lateral_error_p95", "4")]
        assert app.session.config.limits == (
            Limit("lateral_error_rms", 0.3),
            Limit("lateral_error_p95", 4.0),
        )
        # the box's own keys take the room of Load and Defaults in the footer's 80 columns
        shown = footer_actions(pilot)
        assert {"Add limit", "Remove", "Run", "Help"} <= shown
        assert not {"Load", "Defaults"} & shown
        await type_into(pilot, "#limit-2-value", "-4")
        await pilot.pause()
        refusal = config_says("lateral_error_p95", -4.0)
        assert setup.collect() == (None, [refusal])
        assert setup.query_one("#limit-2-value", Input).has_class("-error")
        assert plain(setup.query_one("#setup-status", Static)) == f"✗ {refusal}"
        await pilot.press("ctrl+o")  # removes the focused row, the refused one
        await pilot.pause()
        assert rows_of(setup) == [("lateral_error_rms", "0.3")]
        assert app.focused is setup.query_one("#limit-1-name", Select)
        await pilot.press("ctrl+o")
        await pilot.pause()
        assert rows_of(setup) == [] and app.session.config.limits == ()
        assert isinstance(app.focused, LimitsForm)

        # a config's [limits] fill the rows, in the units of its component
        other = tmp_path / "other.toml"
        other.write_text(
            f'tuner = "lm"\nbackend = "{fastest_backend()}"\nmax_iter = 1\n'
            "[limits]\nsteering_rate_max = 0.05\nlateral_jerk_max = 2.5\n"
        )
        await pilot.press("f2", "ctrl+l")
        await until(pilot, lambda: isinstance(app.screen, PathPrompt), "the path prompt")
        await type_into(pilot, "#prompt-path", str(other))
        await pilot.press("enter")
        await until(pilot, lambda: len(rows_of(setup)) == 2, "the loaded limits")
        assert rows_of(setup) == [("steering_rate_max", "0.05"), ("lateral_jerk_max", "2.5")]
        units = [str(label.render()) for label in setup.query(".limit-unit")]
        assert units == ["1/(m·s)", "m/s³"]  # the paper's planner commands curvature
        assert app.session.config.limits == load_config(other).limits

        # one limit, edited: its KPI picked from the list, its value typed
        await pilot.press("f7", "ctrl+o")
        await choose(pilot, "#limit-4-name", "lateral_jerk_max")
        await type_into(pilot, "#limit-4-value", "2.7")
        await pilot.pause()
        status = plain(setup.query_one("#setup-status", Static))
        assert status.startswith("✓ ready: lm") and "1 limit" in status
        limit = Limit("lateral_jerk_max", 2.7)
        assert app.session.config.limits == (limit,)

        results = await run_to_results(pilot)
        result, drives = results.result, results.drives
        assert results.config.limits == (limit,)
        section = results.sections["limits"]
        # the value the engine measures on the tuned runs, whatever the tuner did
        assert section == limits_section([limit], drives, result.runs_final, "paper_mpc")
        entry = section["lateral_jerk_max"]
        state = "VIOLATED" if entry["violated"] else "active" if entry["active"] else "inactive"
        summary = plain(results.query_one("#results-summary", Static))
        assert f"limits: lateral_jerk_max {entry['value']:.4g}" in summary
        assert f"2.7 m/s³ {state} (pane 6)" in summary
        assert ("limit violated" in summary) == entry["violated"]
        notes = plain(results.query_one("#results-notes-text", Static))
        assert "lateral_jerk_max" not in notes  # said in words above, not as raw entries
        await pilot.press("6")
        kpis = plain(results.query_one("#results-kpis", Static))
        assert f"limit lateral_jerk_max ≤ 2.7 m/s³: {entry['value']:.4g}, {state}" in kpis

        # pane 7: a_y = v²κ of the recording and of each run at the recorded speed, whose
        # largest magnitude is the KPI lateral_acceleration_max the engine reports
        await pilot.press("7")
        plot = results.query_one("#plot-lateral-acceleration", Plot)
        assert plot.display and plot.size.width > 0
        series = {s.label: s for s in plot._series}
        assert list(series) == ["recorded", "start", "tuned"]
        (drive,) = drives
        report = results.sections["kpis"]
        for row, (run,) in (("start", result.runs_initial), ("tuned", result.runs_final)):
            np.testing.assert_allclose(series[row].y, drive.v**2 * run.named("kappa"))
            top = np.max(np.abs(series[row].y))
            assert top == pytest.approx(report[row]["lateral_acceleration_max"], rel=1e-12)
        top = np.max(np.abs(series["recorded"].y))
        assert top == pytest.approx(report["recorded"]["lateral_acceleration_max"], rel=1e-12)

        (record,) = app.history.load(file_sha256(planted_path))
        assert record.config["limits"] == {"lateral_jerk_max": 2.7}
        assert record.tuning_config().limits == (limit,)

        await pilot.press("t")  # back to the set-up: the limit is still there
        await until(pilot, lambda: setup_ready(app), "the set-up")
        setup = app.screen
        assert rows_of(setup) == [("lateral_jerk_max", "2.7")]
        saved = tmp_path / "limited.toml"
        await pilot.press("ctrl+s")
        await until(pilot, lambda: isinstance(app.screen, PathPrompt), "the path prompt")
        await type_into(pilot, "#prompt-path", str(saved))
        await pilot.press("enter")
        await until(pilot, saved.is_file, "the saved config")
        assert load_config(saved).limits == (limit,)
        assert "[limits]" in saved.read_text()

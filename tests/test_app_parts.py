"""The app's pure pieces: decimation, ticks, field parsing and validation, the recent list."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from lattune_core import IterationInfo, TuningProblem, tune
from lattune_core.errors import DamagedLogError, DriveLogError
from lattune_core.io import load_drive_log, load_drive_segments
from lattune_core.options import option_specs
from lattune_tui.format import change, display_path, duration, exact, number
from lattune_tui.recent import LIMIT, RecentFiles, state_dir
from lattune_tui.screens.drive import drive_notes, drive_summary
from lattune_tui.screens.results import detail_lines, result_notes
from lattune_tui.screens.run import time_left
from lattune_tui.screens.setup import parse_max_iter
from lattune_tui.series import drive_series, lateral_acceleration_series, steer_label
from lattune_tui.widgets.options_form import option_help, parse_field, show_value
from lattune_tui.widgets.plot import decimate, log_ticks, nice_ticks, pieces, tick_labels
from lattune_tui.widgets.weights_editor import row_problems


def test_decimate_keeps_peaks_ends_and_order() -> None:
    x = np.arange(1000, dtype=float)
    y = np.sin(x / 30)
    y[517] = 5.0
    dx, dy = decimate(x, y, 40)
    assert len(dx) <= 2 * 40 + 2
    assert dx[0] == 0 and dx[-1] == 999
    assert 5.0 in dy
    assert np.all(np.diff(dx) > 0)


def test_decimate_drops_non_finite_and_keeps_short_series() -> None:
    x = np.arange(6, dtype=float)
    y = np.array([1.0, np.nan, 3.0, np.inf, 5.0, 6.0])
    dx, dy = decimate(x, y, 40)
    assert dx.tolist() == [0.0, 2.0, 4.0, 5.0]
    assert dy.tolist() == [1.0, 3.0, 5.0, 6.0]


def test_a_nan_breaks_a_line_into_pieces() -> None:
    x = np.arange(7, dtype=float)
    y = np.array([np.nan, 1.0, 2.0, np.nan, np.nan, 5.0, 6.0])
    assert [(px.tolist(), py.tolist()) for px, py in pieces(x, y)] == [
        ([1.0, 2.0], [1.0, 2.0]),
        ([5.0, 6.0], [5.0, 6.0]),
    ]
    assert len(pieces(x, np.ones(7))) == 1 and pieces(x, np.full(7, np.nan)) == []


def test_segments_are_plotted_on_the_recordings_clock_with_a_break(bad_logs) -> None:
    segments = load_drive_segments(bad_logs / "gap.mcap")
    d, kappa = drive_series(segments)
    (recorded,) = d
    (first_x, first_y), (second_x, second_y) = pieces(recorded.x, recorded.y)
    assert first_x[-1] == pytest.approx(3.92) and second_x[0] == pytest.approx(6.0)
    assert np.concatenate([first_y, second_y]).tolist() == [
        v for drive in segments for v in drive.d.tolist()
    ]
    assert len(pieces(kappa[0].x, kappa[0].y)) == 2


def test_the_lateral_acceleration_is_v2_kappa_broken_between_segments(bad_logs) -> None:
    segments = load_drive_segments(bad_logs / "gap.mcap")
    (recorded,) = lateral_acceleration_series(segments)
    parts = pieces(recorded.x, recorded.y)
    assert [len(x) for x, _ in parts] == [drive.n_samples for drive in segments]
    for (_, y), drive in zip(parts, segments, strict=True):
        np.testing.assert_allclose(y, drive.v * drive.v * drive.kappa, rtol=1e-15)


def test_the_steering_plot_is_in_the_components_unit() -> None:
    """Autoware's MPC steers by the road-wheel angle; Apollo's chassis reports the steering
    in percent of the wheel's travel, and its cost channel says so."""
    assert steer_label("autoware_mpc") == "δ [rad]"
    assert steer_label("apollo_lqr") == "steering [%]"


def test_a_single_segment_log_is_summarised_and_plotted_as_before(planted) -> None:
    d, _ = drive_series([planted])
    assert np.array_equal(d[0].x, planted.t) and np.array_equal(d[0].y, planted.d)
    assert [label for label, _ in drive_summary([planted])][:3] == ["file", "duration", "samples"]


def test_the_summary_of_a_split_log_totals_its_segments(bad_logs) -> None:
    segments = load_drive_segments(bad_logs / "gap.mcap")
    facts = dict(drive_summary(segments))
    assert facts["segments"] == "2" and facts["samples"] == "100"
    assert facts["duration"] == "7.84 s" and facts["interval"] == "0.08 s"
    assert facts["reference"] == "300 m"  # one path, shared by both segments
    notes = drive_notes(segments)
    assert len(notes) == 3 and notes[0].startswith("split at a gap of 2.080 s")


def test_run_notes_of_a_split_log_name_their_segment(bad_logs) -> None:
    segments = load_drive_segments(bad_logs / "gap.mcap")
    softened = SimpleNamespace(notes=("state bounds softened at 1 of 49 steps (t = 0.8 s)",))
    quiet = SimpleNamespace(notes=())
    result = SimpleNamespace(runs_final=[quiet, softened], runs_initial=[quiet, quiet], extra={})
    notes = result_notes(result, segments)
    assert notes[:3] == drive_notes(segments)
    assert notes[3:] == ["segment 2: state bounds softened at 1 of 49 steps (t = 0.8 s)"]


def test_the_notes_leave_the_identifiability_numbers_to_the_explained_pane(planted) -> None:
    result = tune(TuningProblem(planted), "lm", max_iter=2)
    assert result.extra["identifiability"]["available"]
    raw = detail_lines({"report": result.extra["identifiability"]})
    assert any(line.startswith("report.") for line in raw)  # what it would list otherwise
    notes = result_notes(result, [planted])
    assert not any(n.startswith(("identifiability", "explain_s")) for n in notes)


def test_only_a_damaged_file_is_offered_its_intact_parts(bad_logs) -> None:
    with pytest.raises(DamagedLogError) as raised:
        load_drive_log(bad_logs / "crc_mismatch.mcap")
    damage = raised.value.damage
    assert damage.endswith("refusing to tune on a damaged log") and "use_intact" not in damage
    assert str(raised.value).startswith(damage) and "--use-intact" in str(raised.value)
    for name in ("gap", "not_mcap"):
        with pytest.raises(DriveLogError) as raised:
            load_drive_log(bad_logs / f"{name}.mcap")
        assert not isinstance(raised.value, DamagedLogError)


@pytest.mark.parametrize(
    ("lo", "hi", "count", "labels"),
    [
        (0.0, 75.12, 6, ["0", "20", "40", "60"]),
        (-0.4, 0.567, 4, ["-0.25", "0.00", "0.25", "0.50"]),
        (-0.004, 0.0179, 4, ["0.000", "0.005", "0.010", "0.015"]),
        (1.0, 12.0, 5, ["2", "4", "6", "8", "10", "12"]),
    ],
)
def test_ticks_are_round_and_labelled_alike(lo, hi, count, labels) -> None:
    assert tick_labels(nice_ticks(lo, hi, count)) == labels


def test_a_chart_two_rows_high_labels_each_tick_on_a_row_of_its_own() -> None:
    """At 80×24 an Apollo record's κ chart is two rows high; its ticks -0.05, 0 and 0.05
    drew -0.05 and 0.00 on one row, read as "-0.00" (seen in tmux). Every label is whole."""
    import asyncio

    from textual.app import App, ComposeResult

    from lattune_tui.widgets.plot import Plot, Series

    t = np.linspace(0.0, 32.0, 321)
    kappa = 0.063 * np.sin(t / 3.0)

    class Host(App[None]):
        def compose(self) -> ComposeResult:
            yield Plot("κ [1/m]", x_unit="s", id="plot")

    async def shown(height: int) -> list[str]:
        app = Host()
        async with app.run_test(size=(40, height)) as pilot:
            app.query_one(Plot).set_series([Series("recorded", t, kappa)])
            await pilot.pause()
            lines = app.query_one(Plot).render().plain.splitlines()
        return [line.split("┤")[0].strip() for line in lines if "┤" in line]

    whole = {"-0.05", "0.00", "0.05", "-0.050", "-0.025", "0.000", "0.025", "0.050"}
    for height in (6, 8, 12):
        labels = asyncio.run(shown(height))
        assert labels and set(labels) <= whole, (height, labels)
    assert len(asyncio.run(shown(6))) == 2


def test_ticks_of_a_nearly_flat_series_stay_distinct() -> None:
    labels = tick_labels(nice_ticks(0.3, 0.30001, 3))
    assert len(set(labels)) == len(labels)


def test_log_ticks_are_decades_when_the_range_spans_them() -> None:
    assert log_ticks(0.05, 105.0, 4) == [0.1, 1.0, 10.0, 100.0]
    assert log_ticks(80.0, 105.0, 4) == [80.0, 90.0, 100.0]


def test_numbers_and_durations_read_short() -> None:
    assert number(51.9454) == "51.95"
    assert number(2.26e-6) == "2.26e-6"
    assert number(float("inf")) == "inf"
    assert exact(100000.0) == "100000"
    assert exact(0.1 + 0.2) == repr(0.1 + 0.2)
    assert duration(42.13) == "42.1 s"
    assert duration(185) == "3m05s"
    assert duration(7800) == "2h10m"
    assert change(100.0, 75.0) == "-25.0%"


def test_display_path_is_relative_inside_the_working_directory(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert display_path(tmp_path / "a" / "b.mcap") == "a/b.mcap"
    assert display_path("rel.mcap") == "rel.mcap"


@dataclass(frozen=True)
class NewTunerOptions:
    """The kind of options a tuner registered tomorrow might bring."""

    steps: int = 3
    rate: float = 0.5
    verbose: bool = False
    noise: tuple[float, float] = (0.1, 0.2)
    mode: str = "fast"


def test_form_fields_follow_the_type_hints_of_any_options_dataclass() -> None:
    kinds = {f.name: f.kind for f in option_specs(NewTunerOptions)}
    assert kinds == {"steps": int, "rate": float, "verbose": bool, "noise": tuple, "mode": str}


def test_fields_parse_back_what_they_show() -> None:
    fields = {f.name: f for f in option_specs(NewTunerOptions)}
    options = NewTunerOptions()
    for name in ("steps", "rate", "noise", "mode"):
        value = getattr(options, name)
        assert parse_field(fields[name], show_value(value)) == value


@pytest.mark.parametrize(
    ("name", "text", "reason"),
    [
        ("steps", "2.5", "not a whole number"),
        ("rate", "fast", "not a number"),
        ("rate", "inf", "not a finite number"),
        ("noise", "", "needs comma-separated values"),
    ],
)
def test_bad_field_text_says_why(name, text, reason) -> None:
    field = next(f for f in option_specs(NewTunerOptions) if f.name == name)
    with pytest.raises(ValueError, match=reason):
        parse_field(field, text)


@pytest.mark.parametrize(
    ("texts", "problem"),
    [
        ({"start": "1", "lower": "0.1", "upper": "10"}, None),
        ({"start": "1", "lower": "20", "upper": "10"}, "w_d: lower (20) must be below upper (10)"),
        ({"start": "0.01", "lower": "0.1", "upper": "10"}, "start (0.01) must be above lower"),
        ({"start": "11", "lower": "0.1", "upper": "10"}, "start (11) must be below upper (10)"),
        ({"start": "-1", "lower": "0.1", "upper": "10"}, "w_d start: must be positive"),
        ({"start": "x", "lower": "0.1", "upper": "10"}, "w_d start: not a number"),
    ],
)
def test_weight_rows_are_checked_cell_and_row_wise(texts, problem) -> None:
    problems, bad = row_problems("w_d", texts)
    if problem is None:
        assert problems == [] and bad == set()
    else:
        assert any(problem in p for p in problems), problems
        assert bad


def test_max_iter_is_blank_or_a_positive_whole_number() -> None:
    assert parse_max_iter(" ") is None
    assert parse_max_iter("3") == 3
    for text in ("0", "1.5"):
        with pytest.raises(ValueError, match="max iterations"):
            parse_max_iter(text)


def info(iteration: int, elapsed: float, progress: float | None = None) -> IterationInfo:
    w = np.ones(5)
    return IterationInfo(iteration, 1.0, w, 1.0, w, 10, elapsed, progress)


def test_time_left_uses_progress_else_the_iteration_limit() -> None:
    assert time_left(info(2, 30.0, progress=0.25), None) == "≈ 1m30s left"
    assert time_left(info(2, 30.0), 10) == "≤ 2m00s left"
    assert time_left(info(2, 30.0), None) == "time left unknown"


def test_state_dir_follows_the_override_then_xdg(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("LATTUNE_STATE_DIR", str(tmp_path / "o"))
    assert state_dir() == tmp_path / "o"
    monkeypatch.delenv("LATTUNE_STATE_DIR")
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "x"))
    assert state_dir() == tmp_path / "x" / "lattune"


def test_recent_files_most_recent_first_deduplicated_and_bounded(tmp_path: Path) -> None:
    recent = RecentFiles(tmp_path / "state")
    for i in range(LIMIT + 3):
        recent.add(tmp_path / f"{i}.mcap")
    entries = recent.add(tmp_path / "4.mcap")
    assert entries[0] == (tmp_path / "4.mcap").resolve()
    assert len(entries) == LIMIT == len(set(entries))
    assert recent.load() == entries
    assert json.loads((tmp_path / "state" / "recent.json").read_text())["recent"][0].endswith(
        "4.mcap"
    )


def test_a_broken_recent_file_is_ignored(tmp_path: Path) -> None:
    (tmp_path / "recent.json").write_text("{not json")
    assert RecentFiles(tmp_path).load() == []


def test_every_tuners_options_are_explained_in_the_set_ups_help() -> None:
    from lattune_core import available_tuners

    for name, spec in available_tuners().items():
        text = option_help(spec.options)
        for option in option_specs(spec.options):
            assert option.help, f"{name}.{option.name} has no help"
            values = f" ({' / '.join(option.choices)})" if option.choices else ""
            assert f"- **{option.name}**{values}: {option.help}" in text


def test_a_tuners_yes_or_no_finding_reads_in_words() -> None:
    """lm's finding of which path it took read 'normal_equations: False' (seen in tmux on
    the Stanley plugin's result, whose gradients are numerical)."""
    assert detail_lines({"normal_equations": False, "nfev": 3}) == [
        "steps from the normal equations (JᵀJ, Jᵀr): no",
        "residual evaluations: 3",
    ]

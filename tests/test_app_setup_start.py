"""Where the set-up starts from, as a user opens logs: what the drive proposes (component,
its parameter file, the fitted plant), each said in the Start box
and undone there line by line (Ctrl+Z, a click);
what the draft carries from the last log (a limit), said there and cleared by F5; and a
set-up that says it is opening and does not type the keys pressed meanwhile."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest
from textual.widgets import Input, Select, Static

from lattune_core.components import get_component
from lattune_core.components.propose import Proposal
from lattune_core.config import TuningConfig
from lattune_core.io.actuator import kept_fit
from lattune_core.limits import Limit
from lattune_core.plants import Plant
from lattune_tui.app import LattuneApp
from lattune_tui.history import History
from lattune_tui.proposal import carried, defaults, run_name
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.confirm import ConfirmScreen
from lattune_tui.screens.drive import DriveScreen
from lattune_tui.screens.setup import ProposalLine, SetupScreen, backend_choices
from lattune_tui.session import Session
from lattune_tui.widgets.model_form import ModelForm

from conftest import SAMPLES
from pilot_helpers import (
    SIZE,
    burst,
    choose,
    footer_actions,
    make_app,
    open_setup,
    plain,
    setup_ready,
    sync,
    until,
)

AUTOWARE_DEFAULTS = SAMPLES / "autoware" / "lateral_controller_defaults.param.yaml"


def fresh_app(tmp_path: Path, log: Path) -> LattuneApp:
    """The app as ``lattune-tui LOG`` starts it: no config chosen on the command line."""
    return LattuneApp(
        log,
        start_dir=SAMPLES,
        recent=RecentFiles(tmp_path / "state"),
        history=History(tmp_path / "state"),
    )


def start_box(setup: SetupScreen) -> str:
    box = setup.query_one("#setup-origin")
    return " ".join(plain(line) for line in box.query(Static)) if box.display else ""


@sync
async def test_an_apollo_record_proposes_its_component_and_conf_each_undone_on_its_own(
    tmp_path: Path,
) -> None:
    """Ctrl+Z undoes the last line still in force, a click the line clicked; each line
    then says it was undone and what is in force. Ctrl+Z undid the whole proposal."""
    app = fresh_app(tmp_path, SAMPLES / "apollo_lqr.record")
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        keys = footer_actions(pilot)
        said = start_box(setup)
        assert "component apollo_lqr: the drive is an Apollo record" in said
        assert "params apollo/control_conf.pb.txt found beside the log" in said
        assert "Ctrl+Z undoes the last line; a click or Enter on a line undoes it" in said
        assert setup.query_one("#component", Select).value == "apollo_lqr"
        conf = SAMPLES / "apollo" / "control_conf.pb.txt"
        assert setup.query_one("#params", Input).value == str(conf)
        assert app.session.config.params == str(conf)
        # its dynamic bicycle has a dead time and lag, and no rate limit to type
        await choose(pilot, "#plant", "delay_lag")
        assert setup.query_one("#plant-delay", Input).display
        assert not setup.query_one("#plant-rate", Input).display

        await pilot.press("ctrl+z")  # the last line first: the control conf
        await until(pilot, lambda: app.session.config.params is None, "the file undone")
        await pilot.pause()
        said = start_box(setup)
        assert "component apollo_lqr: the drive is an Apollo record" in said
        assert "params control_conf.pb.txt undone: apollo_lqr's defaults in force" in said
        assert setup.query_one("#component", Select).value == "apollo_lqr"
        assert setup.query_one("#params", Input).value == ""
        assert app.session.config.component == "apollo_lqr"

        setup.query_one(ProposalLine).scroll_visible(animate=False)  # the plant scrolled on
        await pilot.pause()
        await pilot.click(ProposalLine)  # the first line: the component
        await until(pilot, lambda: app.session.config.component == "paper_mpc", "the undo")
        await pilot.pause()
        assert setup.query_one("#component", Select).value == "paper_mpc"
        said = start_box(setup)
        assert "component apollo_lqr undone: paper_mpc in force" in said
        assert "Ctrl+Z" not in said and "F5: paper_mpc's defaults" in said
        assert [part for part, _ in app.session.proposed] == ["component", "params"]
        assert app.session.undone == {"component", "params"}
        assert footer_actions(pilot) == keys  # the footer's keys stay as they were
        await pilot.press("ctrl+z")  # nothing left: said, nothing changed
        await until(
            pilot,
            lambda: any("nothing left to undo" in n.message for n in app._notifications),
            "the notice",
        )
        assert app.session.config.component == "paper_mpc"


@pytest.mark.slow
@sync
async def test_an_autoware_bag_proposes_autoware_and_the_plant_the_import_fitted(
    tmp_path: Path, autoware_sample
) -> None:
    shared = autoware_sample(15.0)[1].parent
    bag = shutil.copytree(shared, tmp_path / "logs" / shared.name)
    params = Path(shutil.copy(AUTOWARE_DEFAULTS, tmp_path / "logs"))
    settings, values = get_component("autoware_mpc").file_format().read(params)
    app = fresh_app(tmp_path, bag)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        fit = kept_fit(app.session.drives[0].metadata)
        assert fit is not None
        said = start_box(setup)
        assert "component autoware_mpc: the bag has a steering report and a control command" in said
        assert (
            f"plant delay_lag: dead time {fit.delay_s:.2f} s, lag {fit.tau_s:.3f} s identified "
            f"from the drive (R² {fit.r2:.4f})"
        ) in said
        assert setup.query_one("#plant", Select).value == "delay_lag"
        assert float(setup.query_one("#plant-delay", Input).value) == round(fit.delay_s, 3)
        assert float(setup.query_one("#plant-tau", Input).value) == round(fit.tau_s, 4)
        assert app.session.config.plant.delay_s == round(fit.delay_s, 3)
        # Autoware steers by angle: its rate limit in rad/s (the sample vehicle's 5 rad/s)
        assert plain(setup.query_one("#plant-rate-label", Static)) == "rate [rad/s]"
        shown = setup.query_one("#plant-rate", Input).value
        wheelbase = app.session.config.planner.wheelbase
        exact = app.session.config.plant.rate_limit
        assert shown == f"{exact * wheelbase:.6g}"  # 6 digits, not the float's 17
        assert setup.query_one(ModelForm).plant().rate_limit == exact  # untouched: exact
        assert plain(setup.query_one("#plant-delay-label", Static)) == "dead time [s]"
        assert not any(w.display for w in setup.query(".schedule"))  # it cannot be scheduled
        assert f"params {params.name} found beside the log" in said
        read = plain(setup.query_one("#params-read", Static))
        assert read == f"read: {len(values)} weights, {len(dataclasses.fields(settings))} settings"
        await choose(pilot, "#tuner", "ukf")  # offered marked ✗, refused before any run
        request, problems = setup.collect()
        assert request is None and problems[0].startswith("tuner ukf cannot run for autoware_mpc")
        spec = get_component("autoware_mpc")
        assert app.session.config.bounds.names == spec.weight_names


@pytest.mark.slow
@sync
async def test_the_last_logs_limit_is_said_on_the_next_and_f5_clears_it(
    tmp_path: Path, planted_path: Path
) -> None:
    app = make_app(tmp_path, SAMPLES / "test_track.mcap", tuner="lm")
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        assert start_box(setup) == ""  # the first log: nothing carried
        await pilot.press("f7", "ctrl+n", *"0.3")
        await until(pilot, lambda: bool(app.session.config.limits), "the limit kept")
        (limit,) = app.session.config.limits
        await pilot.press("escape")
        app.open_path(planted_path)
        await until(
            pilot,
            lambda: isinstance(app.screen, DriveScreen) and app.session.log == planted_path,
            "the next log",
        )
        setup = await open_setup(pilot)
        said = start_box(setup)
        assert f"1 limit from the last log ({limit.name})" in said
        assert "F5: paper_mpc's defaults" in said
        assert app.session.config.limits == (Limit(limit.name, 0.3),)

        await pilot.press("f5")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen), "the question")
        await pilot.press("y")
        await until(pilot, lambda: not app.session.config.limits, "the reset")
        await pilot.pause()
        assert start_box(setup) == ""
        assert app.session.config.tuner == "lm"  # the tuner chosen stays


@sync
async def test_the_setup_says_it_is_opening_and_keys_typed_meanwhile_are_not_typed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    shown_first: list[list[str | None]] = []
    build = SetupScreen._build

    async def building(screen: SetupScreen) -> None:
        shown_first.append([w.id for w in screen.children])
        await build(screen)

    monkeypatch.setattr(SetupScreen, "_build", building)
    app = make_app(tmp_path, SAMPLES / "test_track.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the drive summary")
        # `s` then `0.7`, as a user types them before the set-up is on screen
        await burst(pilot, [("s", "s"), ("0", "0"), ("full_stop", "."), ("7", "7")])
        await until(pilot, lambda: setup_ready(app), "the set-up")
        await pilot.pause()
        setup = app.screen
        assert shown_first == [[None, "setup-loading", None]]  # header, the line, footer
        assert not setup.query("#setup-loading")
        start = setup.query_one("#w_d-start", Input)
        assert app.focused is start
        assert start.value == "3.443"
        await pilot.press("end", "1")  # once shown, keys are typed as ever
        assert start.value == "3.4431"


@sync
async def test_fields_are_shown_where_they_apply_with_their_units(tmp_path: Path) -> None:
    """The ideal plant has no actuator fields; delay_lag shows them, in s and in the unit
    the paper planner's rate limit is in (it plans κ); its weights can be scheduled."""
    app = make_app(tmp_path, SAMPLES / "test_track.mcap")
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        assert setup.query_one("#plant", Select).value == "ideal"
        actuator = list(setup.query(".actuator"))
        assert actuator and not any(w.display for w in actuator)
        assert all(w.display for w in setup.query(".schedule"))
        await choose(pilot, "#plant", "delay_lag")
        assert all(w.display for w in actuator)
        label = setup.query_one("#plant-rate-label", Static)
        assert plain(label) == "rate [1/(m·s)]"
        assert label.size.width >= len(plain(label))  # the unit in view, not wrapped away
        assert plain(setup.query_one("#plant-tau-label", Static)) == "lag τ [s]"
        # the paper planner reads no parameter file: no params field (it was shown, and a
        # file typed there was refused); Autoware's shows it
        params = list(setup.query(".params"))
        assert params and not any(w.display for w in params)
        await choose(pilot, "#component", "autoware_mpc")
        assert all(w.display for w in params)
        assert plain(setup.query_one("#params-read", Static)) == "blank: the component's defaults"


def test_the_backend_help_names_the_components_own_choices() -> None:
    for name in ("autoware_mpc", "paper_mpc"):
        spec = get_component(name)
        said = backend_choices(spec)
        assert [part.split(":")[0] for part in said.split("; ")] == sorted(spec.backends)
        for backend in spec.backends:
            assert f"{backend}: {spec.backend_help[backend]}" in said
    assert "casadi" not in backend_choices(get_component("autoware_mpc"))


def test_what_the_draft_carries_is_said_part_by_part() -> None:
    base = TuningConfig()
    assert carried(base, None) == []
    bounds = base.bounds
    moved = dataclasses.replace(
        base,
        bounds=dataclasses.replace(bounds, p0=bounds.p0 * 2),
        plant=Plant("delay_lag", 0.1, 0.2),
        limits=(Limit("lateral_error_p95", 0.3),),
    )
    start = run_name("/logs/test_track.mcap", 3)
    assert carried(moved, start) == [
        "start: run 3's tuned weights (test_track.mcap)",
        "plant delay_lag from the last log",
        "1 limit from the last log (lateral_error_p95)",
    ]
    assert carried(moved, None)[0] == "start: the last log's start values"
    reset = defaults(dataclasses.replace(moved, tuner="lm"))
    assert carried(reset, None) == [] and reset.tuner == "lm"


def test_a_component_the_next_log_does_not_ask_for_is_said_to_be_the_last_logs() -> None:
    session = Session(config=TuningConfig(component="autoware_mpc"))
    session.open(Path("first.mcap"), (), None, [])
    assert session.origin() == []
    session.open(Path("nav2.mcap"), (), None, [], Proposal())  # no component matches it
    assert session.origin() == ["component autoware_mpc from the last log"]
    session.open(Path("more.mcap"), (), None, [], Proposal(matched=True))
    assert session.origin() == []


def test_a_plant_identified_from_the_drive_is_not_also_said_to_be_the_last_logs() -> None:
    """The last log's draft ran a delay_lag plant; the next bag's actuator fit proposes its
    own. The set-up said both 'plant delay_lag: … identified from the drive' and 'plant
    delay_lag from the last log' (seen in tmux): only the proposal's line, which says what
    is in force, whether taken or undone."""
    session = Session(config=TuningConfig(plant=Plant("delay_lag", 0.1, 0.2)))
    session.open(Path("first.mcap"), (), None, [])
    assert session.origin() == []
    fit = Proposal(matched=True, plant=Plant("delay_lag", 0.24, 0.268), plant_reason="identified")
    session.open(Path("bag.mcap"), (), None, [], fit)
    assert session.origin() == ["plant delay_lag: identified"]
    session.undo_proposal("plant")
    assert session.origin() == [
        "plant delay_lag from the drive undone: delay_lag, dead time 0.1 s, lag 0.2 s in force"
    ]


@sync
async def test_the_set_up_header_names_the_file_alone_where_its_path_would_be_cut(
    tmp_path, test_track_path
) -> None:
    """At 80 columns a log deep in folders was 'Set up · /work/…/nav2_twin/nav2_twin…' (seen
    in tmux): the header gives its name whole instead, as the run and results screens do."""
    deep = tmp_path / "recorded" / "2026-12-25" / "test-track-laptop" / "drives"
    deep.mkdir(parents=True)
    log = deep / "test_track.mcap"
    log.write_bytes(test_track_path.read_bytes())
    app = make_app(tmp_path, log)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        assert setup.sub_title == "Set up · test_track.mcap"


@sync
async def test_a_nav2_bag_after_an_autoware_set_up_proposes_the_paper_planner(
    tmp_path: Path,
) -> None:
    """The Nav2 bag (a planner's path and the poses that followed it) once kept the last
    log's component, said as 'component autoware_mpc from the last log'."""
    app = make_app(tmp_path, SAMPLES / "test_track.mcap", component="autoware_mpc")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the first log")
        app.open_path(SAMPLES / "nav2_twin")
        await until(pilot, lambda: app.session.log == SAMPLES / "nav2_twin", "the Nav2 bag")
        setup = await open_setup(pilot)
        said = start_box(setup)
        assert (
            "component paper_mpc: the bag has a planner's path and the poses that followed "
            "it, no steering report or control command"
        ) in said
        assert "component autoware_mpc from the last log" not in said
        assert setup.query_one("#component", Select).value == "paper_mpc"
        assert app.session.config.component == "paper_mpc"
        await pilot.press("shift+tab")  # from the first weight to the line above it
        assert isinstance(app.focused, ProposalLine) and app.focused.part == "component"
        await pilot.press("enter")  # undone: the last log's component is in force again
        await until(pilot, lambda: app.session.config.component == "autoware_mpc", "the undo")
        await pilot.pause()
        assert "component paper_mpc undone: autoware_mpc in force" in start_box(setup)
        assert setup.query_one("#component", Select).value == "autoware_mpc"
        assert isinstance(app.focused, ProposalLine)


@pytest.mark.filterwarnings("ignore::lattune_core.components.autoware_mpc.port.IgnoredKeyWarning")
def test_each_line_of_a_proposal_is_undone_on_its_own_and_says_what_is_in_force() -> None:
    """Autoware's component, file and fitted plant proposed over the paper planner's draft:
    the plant undone keeps the file and component; the component undone takes its file with
    it; each undone line says what is in force instead."""
    fitted = Plant("delay_lag", 0.24, 0.268, 1.79)
    proposal = Proposal(
        component="autoware_mpc",
        component_reason="the bag has a steering report and a control command",
        params=AUTOWARE_DEFAULTS,
        params_reason=f"{AUTOWARE_DEFAULTS.name} found beside the log",
        plant=fitted,
        plant_reason="dead time 0.24 s, lag 0.268 s identified from the drive (R² 0.9998)",
    )
    session = Session(config=TuningConfig(tuner="lm"))
    session.open(Path("bag"), (), None, [], proposal)
    assert [part for part, _ in session.proposed] == ["component", "params", "plant"]
    assert session.config.plant == fitted and session.config.params == str(AUTOWARE_DEFAULTS)
    default = get_component("autoware_mpc").default_plant
    session.undo_proposal("plant")
    assert session.config.component == "autoware_mpc"
    assert session.config.params == str(AUTOWARE_DEFAULTS) and session.config.plant == default
    assert session.origin()[2] == (
        f"plant delay_lag from the drive undone: delay_lag, dead time {default.delay_s:g} s, "
        f"lag {default.tau_s:g} s in force"
    )
    session.undo_proposal("component")
    assert session.config.to_dict() == TuningConfig(tuner="lm").to_dict()  # as it was
    assert session.origin() == [
        "component autoware_mpc undone: paper_mpc in force",
        f"params {AUTOWARE_DEFAULTS.name} undone with the component: paper_mpc's defaults in force",
        "plant delay_lag from the drive undone: ideal in force",
    ]
    again = Session(config=TuningConfig())
    again.open(Path("bag"), (), None, [], proposal)
    again.undo_proposal("params")  # the component stays, at its own defaults
    assert again.config.component == "autoware_mpc" and again.config.params is None
    assert again.config.plant == fitted
    assert again.origin()[1] == (
        f"params {AUTOWARE_DEFAULTS.name} undone: autoware_mpc's defaults in force"
    )


@pytest.mark.filterwarnings("ignore::lattune_core.components.autoware_mpc.port.IgnoredKeyWarning")
def test_an_undone_line_keeps_the_edits_made_since_the_proposal() -> None:
    """A tuner and its iterations chosen after Autoware's proposal survive undoing the plant
    and then the component: the draft was remade from the one before the proposal, and the
    user's lm with 7 iterations went back to gd without a word."""
    proposal = Proposal(
        component="autoware_mpc",
        component_reason="the bag has a steering report and a control command",
        params=AUTOWARE_DEFAULTS,
        params_reason=f"{AUTOWARE_DEFAULTS.name} found beside the log",
        plant=Plant("delay_lag", 0.24, 0.268, 1.79),
        plant_reason="dead time 0.24 s, lag 0.268 s identified from the drive (R² 0.9998)",
    )
    session = Session(config=TuningConfig())
    session.open(Path("bag"), (), None, [], proposal)
    edited = dataclasses.replace(session.config, tuner="lm", max_iter=7)
    session.edit(edited, ())
    session.undo_proposal("plant")
    assert (session.config.tuner, session.config.max_iter) == ("lm", 7)
    assert session.config.bounds == edited.bounds and session.config.params == edited.params
    session.undo_proposal("component")
    assert session.config.component == "paper_mpc"
    assert (session.config.tuner, session.config.max_iter) == ("lm", 7)


@pytest.fixture
def unreadable_files():
    """A component like the paper planner whose parameter file's reader needs a package
    that is not installed, as apollo_lqr's needs protobuf in the README's install."""
    from lattune_core.components import registry

    spec = dataclasses.replace(
        get_component("paper_mpc"),
        name="needs_extra",
        parameter_file="lattune_optional_package_not_installed.reader:FORMAT",
    )
    registry.register(spec)
    yield spec
    registry.unregister(spec.name)


@sync
async def test_a_component_whose_files_cannot_be_read_here_is_refused_not_a_crash(
    tmp_path: Path, unreadable_files
) -> None:
    """Choosing apollo_lqr in the set-up of the README's install (no protobuf) crashed the
    app with a traceback: its Settings box asked for the file format. Now the set-up
    says what is missing, and the other components stay choosable."""
    app = make_app(tmp_path, SAMPLES / "test_track.mcap")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: isinstance(app.screen, DriveScreen), "the log")
        setup = await open_setup(pilot)
        setup.query_one("#component", Select).value = "needs_extra"
        status = setup.query_one("#setup-status", Static)
        await until(pilot, lambda: "✗" in str(status.render()), "the refusal")
        said = " ".join(str(status.render()).split())
        assert "needs_extra's parameter file cannot be read here: it needs the module " in said
        assert "lattune_optional_package_not_installed, which is not installed" in said
        assert app.is_running
        setup.query_one("#component", Select).value = "paper_mpc"
        await until(pilot, lambda: "✓ ready" in str(status.render()), "paper_mpc again")

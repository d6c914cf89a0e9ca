"""Autoware's lateral MPC in the app, as a user goes: open an Autoware bag, choose the
component in the Model box (the weights table becomes its parameters), give a params file
(a bad one refused with the CLI's own message), run lm, see the steering angle δ plotted on
the run and results screens, export the .param.yaml and read it back."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from ruamel.yaml import YAML

from lattune_core.components import get_component
from lattune_core.components.autoware_mpc.params import read_params
from lattune_core.components.autoware_mpc.port import PARAMETERS, weights_from_params
from lattune_core.config import TuningConfig, config_from_dict
from lattune_core.errors import LattuneError
from lattune_tui.app import LattuneApp
from lattune_tui.cli import _config
from lattune_tui.history import History
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.export import ExportScreen
from lattune_tui.screens.results import ResultsScreen
from lattune_tui.screens.run import RunScreen
from lattune_tui.widgets.model_form import ModelForm
from lattune_tui.widgets.plot import Plot
from lattune_tui.widgets.weights_editor import WeightsEditor

from cli_process import lattune
from conftest import SAMPLES
from pilot_helpers import SIZE, choose, open_setup, run_to_results, sync, until
from pilot_helpers import type_into as type_text

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = ROOT / "sample_logs" / "autoware" / "lateral_controller_defaults.param.yaml"
SPEC = get_component("autoware_mpc")


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory, autoware_sample) -> Path:
    """A copy of the run's Autoware bag: the app exports beside the log it opened."""
    shared = autoware_sample(15.0)[1].parent
    return shutil.copytree(shared, tmp_path_factory.mktemp("bags") / shared.name)


def vehicle_file(folder: Path) -> Path:
    """Autoware's defaults as shipped (osqp) but for a lateral weight of its own."""
    path = folder / "vehicle.param.yaml"
    text = DEFAULTS.read_text()
    path.write_text(text.replace("mpc_weight_lat_error: 1.0", "mpc_weight_lat_error: 0.5"))
    return path


def keys(path: Path) -> list[str]:
    """The parameter file's keys, in its order."""
    return list(YAML(typ="safe").load(path.read_text())["/**"]["ros__parameters"])


def app_on(tmp_path: Path, log: Path, config: TuningConfig | None = None) -> LattuneApp:
    return LattuneApp(
        log,
        config or TuningConfig(),
        start_dir=SAMPLES,
        recent=RecentFiles(tmp_path / "state"),
        history=History(tmp_path / "state"),
    )


def keep_steer_plots(monkeypatch: pytest.MonkeyPatch) -> list[Plot]:
    """The δ plot of each run screen, kept as the screen mounts: a quick run's results
    replace the screen before a test polling for it may have seen it (seen under load)."""
    plots: list[Plot] = []
    on_mount = RunScreen.on_mount

    def keep(screen: RunScreen) -> None:
        plots.extend(screen.query("#plot-steer").results(Plot))
        on_mount(screen)

    monkeypatch.setattr(RunScreen, "on_mount", keep)
    return plots


def labels(plot: Plot) -> list[str]:
    return [series.label for series in plot._series]


@pytest.mark.slow
@sync
async def test_autowares_mpc_is_set_up_run_plotted_and_exported_from_the_app(
    tmp_path: Path, bag: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    params = vehicle_file(tmp_path)
    other_node = tmp_path / "pid.param.yaml"
    other_node.write_text("/**:\n  ros__parameters:\n    kp: 1.0\n")
    with pytest.raises(LattuneError) as refused:  # what --params says of it
        config_from_dict({"component": "autoware_mpc", "params": str(other_node)})
    app = app_on(tmp_path, bag)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        editor = setup.query_one(WeightsEditor)
        await choose(pilot, "#component", "autoware_mpc")
        await until(pilot, lambda: editor.names == SPEC.weight_names, "the component's weights")
        assert editor.held() == SPEC.held_default
        # the paper planner's own model gives way to Autoware's car, its sample vehicle
        assert setup.query_one(ModelForm).plant() == SPEC.default_plant
        np.testing.assert_array_equal(editor.bounds().p0, SPEC.p0)
        assert not setup.query_one("#planner-box").display  # its settings are the file's

        await type_text(pilot, "#params", str(other_node))
        await pilot.pause()
        request, problems = setup.collect()
        assert request is None and problems == [str(refused.value)]

        await type_text(pilot, "#params", str(params))
        await until(pilot, lambda: setup.collect()[0] is not None, "the params file read")
        lat_error = SPEC.weight_names.index("lat_error")
        assert editor.bounds().p0[lat_error] == 0.5
        await choose(pilot, "#tuner", "lm")
        await type_text(pilot, "#max-iter", "3")
        request, problems = setup.collect()
        assert problems == [] and request.config.params == str(params)

        plots = keep_steer_plots(monkeypatch)
        await pilot.press("ctrl+r")
        await until(pilot, lambda: isinstance(app.screen, ResultsScreen), "the results")
        assert len(plots) == 1  # the run screen's, its series as the run left them
        results = app.screen
        assert labels(plots[0]) == ["recorded", "start", "best"]
        assert labels(results.query_one("#plot-steer", Plot)) == ["recorded", "start", "tuned"]
        result = results.result
        assert result.component == "autoware_mpc" and result.cost_final < result.cost_initial

        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export screen")
        await pilot.press("ctrl+t", "ctrl+t")  # JSON → YAML → Autoware's own file
        await pilot.pause()
        path = Path(app.screen.query_one("#export-path").value)
        assert path.name.endswith("-lm.param.yaml")
        await pilot.press("ctrl+s")
        await until(pilot, lambda: path.exists(), "the .param.yaml written")

    written, tuned = weights_from_params(read_params(path)), result.parameters
    assert written == pytest.approx({p.name: tuned[p.name] for p in PARAMETERS}, rel=1e-12)
    assert keys(path) == keys(params)  # every key kept, in order
    again = config_from_dict({"component": "autoware_mpc", "params": str(path)})
    np.testing.assert_allclose(again.bounds.p0, result.weights, rtol=1e-12)


@sync
async def test_the_app_opened_with_params_starts_from_the_file(tmp_path: Path, bag: Path) -> None:
    params = vehicle_file(tmp_path)
    settings = _config(None, None, None, None, None, {}, None, params=params)  # LOG --params
    app = app_on(tmp_path, bag, settings)
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        form = setup.query_one(ModelForm)
        assert (form.component(), form.params()) == ("autoware_mpc", str(params))
        editor = setup.query_one(WeightsEditor)
        assert editor.bounds().p0[SPEC.weight_names.index("lat_error")] == 0.5
        # the paper planner reads no such file: it is put aside, not left as an error
        await choose(pilot, "#component", "paper_mpc")
        await until(pilot, lambda: setup.collect()[0] is not None, "the paper planner again")
        assert (form.params(), setup.collect()[1]) == (None, [])
        assert editor.names == get_component("paper_mpc").weight_names
        assert setup.query_one("#planner-box").display
        await choose(pilot, "#component", "autoware_mpc")  # and back: the file is put back
        await until(pilot, lambda: form.params() == str(params), "the file back")


@pytest.mark.slow
@sync
async def test_the_results_share_of_j_is_the_batchs(tmp_path: Path, bag: Path) -> None:
    """The same lm (one iteration) in the app and in --batch: the results' "share of J"
    names the component's channels (δ: steer) and gives the numbers --batch gives."""
    settings = _config(None, "lm", None, None, 1, {}, None, params=DEFAULTS)
    app = app_on(tmp_path, bag, settings)
    async with app.run_test(size=SIZE) as pilot:
        await open_setup(pilot)
        results = await run_to_results(pilot)
        notes = str(results.query_one("#results-notes-text").content)
    (shares,) = [line for line in notes.splitlines() if "share of J" in line]
    proc = lattune(
        "--batch", str(bag), "--params", str(DEFAULTS), "--tuner", "lm", "--max-iter", "1",
        "--format", "json",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    channels = json.loads(proc.stdout)["cost_channels"]
    start, tuned = channels["share_initial"], channels["share_final"]
    assert list(start) == [c.name for c in SPEC.channels] and "steer" in start
    expected = ", ".join(f"{n} {100 * start[n]:.3g} → {100 * tuned[n]:.3g} %" for n in start)
    assert shares == f"• share of J (start → tuned): {expected}"

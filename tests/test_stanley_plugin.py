"""The Stanley controller of ``examples/stanley_plugin``, installed as a user installs a
plugin (``pip install``, offline, into a folder of its own), and used as a user would:
listed with its version, checked by the conformance kit, tuned from the command line back
to the cost of the gains planted in a drive, its settings saved to a config and the run
reproduced from it bit for bit, its ``.stanley.yaml`` written back tuned; set up, tuned and
exported from the app's screens, and tuned on a Dask cluster whose workers find it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lattune_core.closed_loop import closed_loop
from lattune_core.components import get_component, registry
from lattune_core.config import TuningConfig, config_from_dict, save_config
from lattune_core.drive import DriveLog
from lattune_core.errors import ConfigError
from lattune_core.io import load_drive_log, write_drive_log
from lattune_core.sim import Simulation
from lattune_core.testing import check_component
from lattune_tui.app import LattuneApp
from lattune_tui.cli import main
from lattune_tui.history import History
from lattune_tui.recent import RecentFiles
from lattune_tui.screens.export import ExportScreen
from lattune_tui.widgets.weights_editor import WeightsEditor

from pilot_helpers import SIZE, choose, open_setup, run_to_results, sync, until

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "stanley_plugin"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The plugin pip-installed into a folder put on ``sys.path`` (the registry rescanned)."""
    where = tmp_path_factory.mktemp("stanley")
    source, target = where / "source", where / "site"
    shutil.copytree(EXAMPLE, source, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
         "--no-build-isolation", "--target", str(target), str(source)],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    sys.path.insert(0, str(target))
    registry.rescan()
    yield target
    sys.path.remove(str(target))
    for name in [m for m in sys.modules if m.split(".")[0] == "lattune_stanley"]:
        del sys.modules[name]
    registry.rescan()


@pytest.fixture(scope="module")
def drive_path(site: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from lattune_stanley.planted import planted_drive

    path = tmp_path_factory.mktemp("drive") / "planted_stanley.mcap"
    write_drive_log(path, planted_drive())
    return path


@pytest.fixture(scope="module")
def drive(drive_path: Path) -> DriveLog:
    return load_drive_log(drive_path)


@pytest.fixture(scope="module")
def tuned(site: Path, drive_path: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """``lattune-tui --batch LOG --component stanley --tuner lm``: the result document."""
    folder = tmp_path_factory.mktemp("tuned")
    lattune(site, folder, "--batch", drive_path, "--component", "stanley", "--tuner", "lm",
            "--out", "first.json")  # fmt: skip
    return json.loads((folder / "first.json").read_text())


def lattune(site: Path, cwd: Path, *args: str | Path) -> subprocess.CompletedProcess[str]:
    """``lattune-tui ARGS`` in a fresh interpreter that has the plugin on its path."""
    path = os.pathsep.join([str(site), *filter(None, [os.environ.get("PYTHONPATH")])])
    done = subprocess.run(
        [sys.executable, "-m", "lattune_tui", *map(str, args)],
        capture_output=True, text=True, timeout=600, cwd=cwd, check=False,
        env={**os.environ, "PYTHONPATH": path},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done


def in_process(capsys: pytest.CaptureFixture[str], *args: str | Path) -> str:
    """``lattune-tui ARGS`` run in this process, whose path has the plugin: its stdout
    (the interpreter's start-up is what most of a command's time is)."""
    code = main([str(arg) for arg in args])
    out = capsys.readouterr()
    assert code == 0, out.err
    return out.out


def gain_vector(gains: Mapping[str, float]) -> np.ndarray:
    return np.array([gains[name] for name in get_component("stanley").weight_names])


def planted_cost(drive: DriveLog) -> float:
    from lattune_stanley.planted import PLANTED

    return closed_loop(drive, Simulation(component="stanley"), PLANTED).cost


def test_it_is_found_with_its_distribution_and_version(site: Path, tmp_path: Path) -> None:
    found = {e.name: e for e in registry.entries()}["stanley"]
    assert (found.distribution, found.version, found.error) == ("lattune-stanley", "0.1.0", None)
    listing = lattune(site, tmp_path, "--list-components").stdout
    assert "stanley  (lattune-stanley 0.1.0)" in listing
    assert "parameter file: the Stanley controller's gains and vehicle (.stanley.yaml)" in listing
    assert "paper_mpc  (lattune-tui" in listing


def test_it_keeps_the_promises_the_kit_checks(site: Path, drive: DriveLog) -> None:
    report = check_component("stanley", drive)
    assert report.checked == [
        "found by name", "declared hooks", "warm-up", "determinism", "stoppable",
        "trace shapes", "checks", "named series", "config round trip", "pickling",
        "parameter file round trip",
    ]  # fmt: skip
    assert report.skipped == {
        "sensitivities": "the numpy backend computes none",
        "one-step function": "the numpy backend has none",
    }
    assert report.notes == []  # an entry point: Dask workers find it too


def test_the_planted_gains_are_what_the_drive_was_driven_with(site: Path, drive: DriveLog) -> None:
    """The drive is the closed loop with the planted gains plus the recording's noise: their
    cost is the noise's, far below the start's."""
    from lattune_stanley.planted import NOISE

    spec = get_component("stanley")
    start = closed_loop(drive, Simulation(component="stanley"), spec.p0).cost
    noise = drive.n_samples * sum(sigma**2 for sigma in NOISE.values())
    assert 0.8 * noise < planted_cost(drive) < 1.3 * noise
    assert start > 50 * planted_cost(drive)


def test_its_tuning_is_explained_from_numerical_gradients(site: Path, drive: DriveLog) -> None:
    """Without sensitivities, identifiability and the diagnosis come from a finite-difference
    Jacobian, and the result says the gradients are numerical."""
    from lattune_core import TuningProblem, tune

    result = tune(TuningProblem(drive, component="stanley"), "lm", {"max_nfev": 40})
    assert result.diagnosis is not None and result.diagnosis.explanations
    identifiability = result.extra["identifiability"]
    assert identifiability["available"] and identifiability.get("numerical")
    assert "numerical" in result.extra["gradients"]


def test_lm_tunes_it_from_the_cli_to_the_planted_cost_and_a_saved_config_reproduces_it(
    tuned: dict[str, Any],
    drive_path: Path,
    drive: DriveLog,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    first = tuned
    assert first["component"] == "stanley" and first["success"]
    assert first["cost_final"] <= 1.02 * planted_cost(drive)
    assert first["weights"]["k_soft"] == 1.0  # held by default
    config = config_from_dict({k: v for k, v in first["config"].items() if k != "tuner_options"})
    save_config(tmp_path / "saved.toml", config)
    saved = tomllib.loads((tmp_path / "saved.toml").read_text())
    assert saved["component"] == "stanley"
    assert saved["stanley"] == {
        "wheelbase": 2.79, "max_steer": 0.61, "steer_tau": 0.2, "steer_delay": 0.0,
    }  # fmt: skip
    in_process(capsys, "--batch", drive_path, "--config", "saved.toml", "--out", "again.json")
    again = json.loads((tmp_path / "again.json").read_text())
    assert again["weights"] == first["weights"]
    assert again["cost_final"] == first["cost_final"]
    assert again["nfev"] == first["nfev"]


@pytest.mark.slow
def test_dask_workers_find_it_by_its_entry_point_and_tune_it_to_the_same_bits(
    site: Path, drive_path: Path, tuned: dict[str, Any], tmp_path: Path
) -> None:
    """A local cluster's workers are processes of their own: they find the component by
    its entry point, and the run is the serial one's to the bit."""
    lattune(site, tmp_path, "--batch", drive_path, "--component", "stanley", "--tuner", "lm",
            "--dask", "local:1", "--out", "dask.json")  # fmt: skip
    on_dask = json.loads((tmp_path / "dask.json").read_text())
    assert on_dask["compute"]["kind"] == "dask" and on_dask["compute"]["workers"] == 1
    assert on_dask["weights"] == tuned["weights"]
    assert on_dask["cost_final"] == tuned["cost_final"]


def test_settings_from_a_config_change_the_run_and_survive_its_result(
    site: Path,
    drive_path: Path,
    drive: DriveLog,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A slower steering given in the config's [stanley] is what the run simulates and what
    the result's config says; the cost it reports is the in-process closed loop's."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "slow.toml").write_text(
        'component = "stanley"\ntuner = "lm"\nmax_iter = 2\n[stanley]\nsteer_tau = 0.35\n'
    )
    in_process(capsys, "--batch", drive_path, "--config", "slow.toml", "--out", "slow.json")
    result = json.loads((tmp_path / "slow.json").read_text())
    settings = get_component("stanley").settings_from_dict(result["config"]["stanley"], "stanley")
    assert settings.steer_tau == 0.35
    sim = Simulation(settings, component="stanley")
    tuned = gain_vector(result["weights"])
    assert closed_loop(drive, sim, tuned).cost == result["cost_final"]
    assert closed_loop(drive, Simulation(component="stanley"), tuned).cost != result["cost_final"]


def test_its_yaml_is_written_back_tuned_with_its_comments(
    site: Path,
    drive_path: Path,
    drive: DriveLog,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from lattune_stanley.param_file import FORMAT

    monkeypatch.chdir(tmp_path)
    shipped = site / "lattune_stanley" / "default.stanley.yaml"  # as pip installed it
    start = tmp_path / "start.stanley.yaml"
    start.write_text(shipped.read_text().replace("steer_tau: 0.2 ", "steer_tau: 0.25"))
    in_process(capsys, "--batch", drive_path, "--params", start, "--tuner", "lm",
               "--out", "tuned.stanley.yaml")  # fmt: skip
    text = (tmp_path / "tuned.stanley.yaml").read_text()
    settings, gains = FORMAT.read(tmp_path / "tuned.stanley.yaml")
    assert settings.steer_tau == 0.25  # the file's settings, not the defaults
    assert gains["k_soft"] == 1.0 and gains["k"] != 1.0 and gains["k_yaw"] != 0.1
    assert text.startswith("# lattune: tuned by lattune ")
    assert "# lattune: log: " in text and "sha256" in text
    for line in shipped.read_text().splitlines():  # every comment and untuned value kept
        if line.lstrip().startswith(("#", "vehicle", "wheelbase", "max_steer", "k_soft")):
            assert line in text
    sim = Simulation(settings, component="stanley")
    before = closed_loop(drive, sim, gain_vector(FORMAT.read(start)[1])).cost
    tuned = closed_loop(drive, sim, gain_vector(gains)).cost
    assert tuned < 0.1 * before
    scored = in_process(capsys, "--batch", drive_path, "--evaluate", "tuned.stanley.yaml",
                        "--format", "json")  # fmt: skip
    assert json.loads(scored)["evaluate"]["cost"] == tuned  # its settings and gains


def test_its_yaml_refuses_what_it_cannot_use(site: Path, tmp_path: Path) -> None:
    from lattune_stanley.param_file import FORMAT

    bad = tmp_path / "bad.stanley.yaml"
    cases = {
        "stanley:\n  gains:\n    k_p: 1.0\n": "stanley.gains: unknown k_p; known: k, k_soft, k_yaw",
        "stanley:\n  vehicle:\n    wheelbase: -1.0\n": "wheelbase must be positive",
        "stanley:\n  gains:\n    k: fast\n": "stanley.gains.k must be a number: 'fast'",
        "controller:\n  k: 1.0\n": "no 'stanley:' table",
    }
    for text, says in cases.items():
        bad.write_text(text)
        with pytest.raises(ConfigError, match=says.replace("(", r"\(").replace(")", r"\)")):
            FORMAT.read(bad)


def test_a_delay_lag_plant_is_the_steering_it_drives(site: Path, drive: DriveLog) -> None:
    """On delay_lag the plant's dead time, lag and rate limit are the steering's: with no
    lag the wheels take the command of one sample period before; a rate limit holds each
    step's change to L·r·Δt; the settings' lag alone is the ideal plant's, to the bit."""
    from lattune_stanley.controller import actuator_of, stanley_loop

    from lattune_core.plants import Plant

    spec = get_component("stanley")
    settings = spec.settings()
    ideal = closed_loop(drive, Simulation(component="stanley"), spec.p0)
    same = Simulation(plant=Plant("delay_lag", tau_s=settings.steer_tau), component="stanley")
    assert np.array_equal(closed_loop(drive, same, spec.p0).states, ideal.states)

    dead = Simulation(plant=Plant("delay_lag", delay_s=0.1), component="stanley")
    states, commands = stanley_loop(drive, settings, spec.p0, actuator_of(dead, spec.p0))
    assert states[1, 3] == states[0, 3]  # before the first command: the initial steering
    np.testing.assert_allclose(states[2:, 3], commands[:-1], rtol=0, atol=1e-12)

    rate = 0.01  # |κ̇| in 1/(m·s): a steering rate of L·r rad/s
    slow = Simulation(plant=Plant("delay_lag", tau_s=0.05, rate_limit=rate), component="stanley")
    steps = np.abs(np.diff(closed_loop(drive, slow, spec.p0).states[:, 3]))
    reach = settings.wheelbase * rate * np.diff(drive.t)
    assert np.all(steps <= reach * (1 + 1e-12)) and np.any(steps >= reach * (1 - 1e-12))


@sync
async def test_the_app_sets_it_up_tunes_it_and_exports_its_yaml(
    site: Path, drive_path: Path, drive: DriveLog, tmp_path: Path
) -> None:
    """Chosen in the set-up's Model box as a user would, its gains fill the weights table,
    lm tunes them to the planted gains' cost, and the export screen writes its own file."""
    from lattune_stanley.param_file import FORMAT

    spec = get_component("stanley")
    log = shutil.copy(drive_path, tmp_path / drive_path.name)  # the export goes beside it
    app = LattuneApp(
        Path(log), TuningConfig(), start_dir=tmp_path,
        recent=RecentFiles(tmp_path / "state"), history=History(tmp_path / "state"),
    )  # fmt: skip
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        editor = setup.query_one(WeightsEditor)
        await choose(pilot, "#component", "stanley")
        await until(pilot, lambda: editor.names == spec.weight_names, "the Stanley gains")
        assert editor.held() == ("k_soft",)
        np.testing.assert_array_equal(editor.bounds().p0, spec.p0)
        await choose(pilot, "#tuner", "lm")
        request, problems = setup.collect()
        assert problems == [] and request.config.component == "stanley"
        results = await run_to_results(pilot)
        result = results.result
        assert result.component == "stanley"
        assert result.cost_final <= 1.02 * planted_cost(drive)

        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ExportScreen), "the export screen")
        await pilot.press("ctrl+t", "ctrl+t")  # JSON → YAML → the component's own file
        await pilot.pause()
        path = Path(app.screen.query_one("#export-path").value)
        assert path.name.endswith(".stanley.yaml")
        await pilot.press("ctrl+s")
        await until(pilot, lambda: path.exists(), "the .stanley.yaml written")
    settings, gains = FORMAT.read(path)
    assert settings == spec.settings()
    assert gains == {name: result.parameters[name] for name in spec.weight_names}


def test_a_new_reference_applies_from_the_sample_it_is_published_at(
    site: Path, drive: DriveLog
) -> None:
    """The same road published again halfway is the same run to the bit; a road turned by
    0.05 rad from there steers the car otherwise from that sample on, not before."""
    import dataclasses

    from lattune_core.reference import ReferencePath

    spec = get_component("stanley")
    sim = Simulation(component="stanley")
    half = drive.n_samples // 2
    index = (np.arange(drive.n_samples) >= half).astype(int)
    road = drive.references[0]
    again = dataclasses.replace(drive, references=(road, road), reference_index=index)
    one = closed_loop(drive, sim, spec.p0).states
    assert np.array_equal(closed_loop(again, sim, spec.p0).states, one)
    turned = ReferencePath(road.s, road.theta + 0.05, road.kappa)
    moved = dataclasses.replace(drive, references=(road, turned), reference_index=index)
    states = closed_loop(moved, sim, spec.p0).states
    assert np.array_equal(states[: half + 1], one[: half + 1])
    assert np.all(states[half + 1 :, 1] != one[half + 1 :, 1])

"""Apollo's car from its own ``vehicle_param.pb.txt``: ``--vehicle`` on the command line and
``vehicle = FILE`` in a config, through the component contract's vehicle file. The car's
steer ratio reaches the controller and the plant, its steering latency the ``delay_lag``
plant's defaults, the file and its hash the result's config (a saved run reproduces), and
the KPIs read the chassis' steering percent as road-wheel radians of that car. A bad file is
one line, exit 2, nothing written."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from lattune_core.components import get_component
from lattune_core.components.apollo_lqr.settings import VehicleParams
from lattune_core.config import config_from_dict, file_sha256, load_config, save_config
from lattune_core.errors import ConfigError
from lattune_core.explain.kpis import kpi_report
from lattune_core.io.import_settings import ImportSettings
from lattune_core.io.load import load
from lattune_core.limits import Limit, measured
from lattune_tui.app import LattuneApp
from lattune_tui.cli import _config
from lattune_tui.history import History
from lattune_tui.listing import component_lines
from lattune_tui.recent import RecentFiles

from cli_process import lattune
from conftest import SAMPLES, SHARED
from pilot_helpers import SIZE, choose, open_setup, sync, type_into, until

SHIPPED = SHARED / "apollo" / "vehicle_param.pb.txt"
RECORD = SAMPLES / "apollo_lqr.record"
CONF = SAMPLES / "apollo" / "control_conf.pb.txt"


def edited(folder: Path, name: str, old: str, new: str) -> Path:
    """A copy of the shipped vehicle file with one line changed."""
    text = SHIPPED.read_text()
    assert old in text
    path = folder / name
    path.write_text(text.replace(old, new))
    return path


def written(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def other_car(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The MKZ with a quicker steering (ratio 12) and twice its steering dead time."""
    folder = tmp_path_factory.mktemp("vehicle")
    path = edited(folder, "quick.pb.txt", "steer_ratio: 16", "steer_ratio: 12")
    path.write_text(path.read_text().replace("dead_time: 0.1\n", "dead_time: 0.2\n", 1))
    return path


@pytest.fixture(scope="module")
def drive():
    """The sample record's drive, as the command line imports it."""
    (whole,) = load(RECORD, settings=ImportSettings())
    return whole


def apollo(**data) -> dict:
    return {"component": "apollo_lqr", "params": str(CONF), **data}


def cost(config, drive) -> float:
    problem = config.problem((drive,))
    return sum(run.cost for run in problem.evaluate(problem.bounds.p0))


def test_the_shipped_vehicle_file_is_the_default_car() -> None:
    config = config_from_dict(apollo(vehicle=str(SHIPPED)))
    assert config.planner.vehicle == VehicleParams()
    assert config.vehicle_sha256 == file_sha256(SHIPPED)
    assert config_from_dict(apollo()).planner == config.planner


def test_the_cars_steer_ratio_and_latency_reach_the_run(other_car: Path, drive) -> None:
    mkz = config_from_dict(apollo(vehicle=str(SHIPPED)))
    quick = config_from_dict(apollo(vehicle=str(other_car)))
    assert quick.planner.vehicle.steer_ratio == 12.0
    assert quick.planner.vehicle.steering_dead_time == 0.2
    assert quick.planner.with_vehicle(VehicleParams()) == mkz.planner  # the car alone differs
    assert cost(quick, drive) != pytest.approx(cost(mkz, drive), rel=1e-3)
    # the delay_lag plant starts from the car's steering latency (rise time 0.17 s: τ·ln 9)
    lagged = config_from_dict(apollo(vehicle=str(other_car), plant={"model": "delay_lag"}))
    assert lagged.plant.delay_s == 0.2
    assert lagged.plant.tau_s == pytest.approx(0.17 / math.log(9.0), rel=1e-15)
    given = apollo(vehicle=str(other_car), plant={"model": "delay_lag", "delay_s": 0.05})
    assert config_from_dict(given).plant.delay_s == 0.05  # what the config says, kept


def test_a_saved_config_reproduces_the_car_and_refuses_it_edited(
    other_car: Path, tmp_path: Path
) -> None:
    car = tmp_path / "car.pb.txt"
    car.write_text(other_car.read_text())
    config = config_from_dict(apollo(vehicle=str(car)))
    save_config(tmp_path / "run.toml", config)
    again = load_config(tmp_path / "run.toml")
    assert again.planner == config.planner and again.vehicle_sha256 == config.vehicle_sha256
    car.write_text(car.read_text().replace("steer_ratio: 12", "steer_ratio: 14"))
    with pytest.raises(ConfigError, match=r"vehicle = .* changed since this config was saved"):
        load_config(tmp_path / "run.toml")


def test_the_command_line_scores_with_the_car_and_records_it(
    other_car: Path, tmp_path: Path, drive
) -> None:
    report = tmp_path / "scored.json"
    done = lattune(
        "--batch", RECORD, "--params", CONF, "--vehicle", other_car,
        "--evaluate", CONF, "--out", report,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    document = json.loads(report.read_text())
    saved = document["config"]
    assert saved["vehicle"] == str(other_car)
    assert saved["vehicle_sha256"] == file_sha256(other_car)
    again = config_from_dict(saved)  # the run as its document says it
    assert again.planner.vehicle.steer_ratio == 12.0
    assert document["evaluate"]["cost"] == pytest.approx(cost(again, drive), rel=1e-12)
    mkz = config_from_dict(apollo())
    assert document["evaluate"]["cost"] != pytest.approx(cost(mkz, drive), rel=1e-3)


@pytest.mark.parametrize(
    ("make", "said"),
    [
        (lambda d: CONF, "not Apollo's vehicle file"),
        (lambda d: edited(d, "typed.pb.txt", "steer_ratio: 16", 'steer_ratio: "16"'), "float"),
        (lambda d: edited(d, "none.pb.txt", "steer_ratio: 16\n", ""), "steer_ratio must be set"),
        (lambda d: d / "absent.pb.txt", "cannot read"),
        (lambda d: written(d / "bare.pb.txt", "# brand: LINCOLN_MKZ\n"), "no vehicle_param"),
    ],
    ids=["a-control-conf", "wrong-type", "no-steer-ratio", "missing", "no-vehicle-param"],
)
def test_a_bad_vehicle_file_is_refused_naming_it(make, said: str, tmp_path: Path) -> None:
    bad = make(tmp_path)
    with pytest.raises(ConfigError) as refused:
        config_from_dict(apollo(vehicle=str(bad)))
    message = str(refused.value)
    assert "\n" not in message and str(bad) in message and said in message


def test_a_bad_vehicle_file_is_one_line_on_the_command_line_and_nothing_written(
    tmp_path: Path,
) -> None:
    out = tmp_path / "tuned.pb.txt"
    done = lattune("--batch", RECORD, "--params", CONF, "--vehicle", CONF, "--out", out)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{CONF}: not Apollo's vehicle file" in lines[0], done.stderr
    assert not out.exists()


def test_the_component_listing_names_its_vehicle_file() -> None:
    blocks: dict[str, list[str]] = {}
    for line in component_lines():  # a block per component: its name, then indented lines
        if not line.startswith(" "):
            name = line.split()[0]
        blocks.setdefault(name, []).append(line)
    said = "    vehicle file: Apollo's vehicle (vehicle_param.pb.txt), --vehicle FILE"
    assert said in blocks["apollo_lqr"]
    assert not any("vehicle file" in line for line in blocks["paper_mpc"])


def test_a_component_without_a_vehicle_file_refuses_one(tmp_path: Path) -> None:
    out = tmp_path / "w.json"
    done = lattune("--batch", SAMPLES / "planted.mcap", "--vehicle", SHIPPED, "--out", out)
    assert done.returncode == 2
    assert "paper_mpc takes no vehicle file" in done.stderr and not out.exists()


@pytest.fixture(scope="module")
def quick_run(other_car: Path, drive):
    """The shipped conf's run on the car with steer ratio 12, and its config."""
    config = config_from_dict(apollo(vehicle=str(other_car)))
    problem = config.problem((drive,))
    (run,) = problem.evaluate(problem.bounds.p0)
    return config, run


def test_the_steering_channel_weighs_a_percent_as_that_cars_angle(quick_run, drive) -> None:
    """J = Σ Δd² + Δθ² + Δκ² + (rad per percent)² Σ Δsteer², the car's rad per percent."""
    _, run = quick_run
    per_percent = 8.20304748437 / 12.0 / 100.0
    steer = float(np.sum((run.states[:, 3] - np.asarray(drive.steer)) ** 2)) * per_percent**2
    assert run.cost == pytest.approx(sum(run.deviations.values()) + steer, rel=1e-12)


def test_the_kpis_read_the_steering_percent_as_road_wheel_radians(quick_run, drive) -> None:
    """The steering KPIs of a run of the car with steer ratio 12, against NumPy straight from
    the definition: δ = percent/100 · max_steer_angle / steer_ratio, its rate Δδ/Δt."""
    config, run = quick_run
    report = kpi_report([drive], [run], [run], "apollo_lqr", settings=config.planner)
    per_percent = 8.20304748437 / 12.0 / 100.0
    delta = run.states[:, 3] * per_percent
    rate = np.diff(delta) / np.diff(drive.t)
    recorded = np.asarray(drive.steer) * per_percent
    tuned, units = report.tuned.values, report.tuned.units
    assert tuned["steering_rate_rms"] == pytest.approx(np.sqrt(np.mean(rate**2)), rel=1e-12)
    assert tuned["steering_rate_max"] == pytest.approx(np.max(np.abs(rate)), rel=1e-12)
    vs = np.sqrt(np.mean((delta - recorded) ** 2))
    assert tuned["steering_rms_vs_recorded"] == pytest.approx(vs, rel=1e-12)
    recorded_rate = np.diff(recorded) / np.diff(drive.t)
    assert report.recorded.values["steering_rate_max"] == pytest.approx(
        np.max(np.abs(recorded_rate)), rel=1e-12
    )
    assert units["steering_rate_rms"] == "rad/s" and units["steering_rms_vs_recorded"] == "rad"
    # a limit on it is in rad/s too, the same exact value the tuning is held to
    limit = Limit("steering_rate_max", 1.0)
    values = measured([limit], [drive], [run], "apollo_lqr", settings=config.planner)
    ((exact, _),) = values.values()
    assert exact == pytest.approx(np.max(np.abs(rate)), rel=1e-12)
    assert get_component("apollo_lqr").steer_unit == "%"


@pytest.mark.slow
@sync
async def test_the_set_up_keeps_the_car_for_apollo_and_drops_it_for_another(
    other_car: Path, tmp_path: Path
) -> None:
    """The app opened with --vehicle: the run it sets up drives that car, and the
    delay_lag plant chosen starts from its steering latency; another component chosen in
    the Model box takes no car (its config would be refused)."""
    config = _config(None, None, None, None, None, {}, None, params=CONF, vehicle=other_car)
    app = LattuneApp(
        RECORD, config, start_dir=SAMPLES, recent=RecentFiles(tmp_path / "state"),
        history=History(tmp_path / "state"),
    )  # fmt: skip
    async with app.run_test(size=SIZE) as pilot:
        setup = await open_setup(pilot)
        await until(pilot, lambda: setup.collect()[0] is not None, "the Apollo run")
        request = setup.collect()[0]
        assert request.config.vehicle == str(other_car)
        assert request.config.planner.vehicle.steer_ratio == 12.0
        config_from_dict(request.config.to_dict())  # as the history keeps it: it reloads
        await choose(pilot, "#plant", "delay_lag")
        await until(pilot, lambda: setup.collect()[0] is not None, "the run behind delay_lag")
        plant = setup.collect()[0].config.plant
        assert (plant.delay_s, plant.tau_s) == (0.2, 0.17 / math.log(9.0))
        await type_into(pilot, "#params", "")
        await choose(pilot, "#component", "paper_mpc")
        await until(pilot, lambda: setup.collect()[0] is not None, "the paper planner's run")
        paper = setup.collect()[0].config
        assert paper.component == "paper_mpc" and paper.vehicle is None
        config_from_dict(paper.to_dict())

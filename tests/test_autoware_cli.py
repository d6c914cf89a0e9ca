"""From an Autoware bag to the .param.yaml Autoware loads: --component, --params, --evaluate,
the export's round trip, the config's component and params, and each bad input refused
with one message, exit 2 and nothing written."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from ruamel.yaml import YAML

import lattune_core
import lattune_tui
from lattune_core.components.autoware_mpc.params import read_params
from lattune_core.components.autoware_mpc.port import PARAMETERS, MpcSettings
from lattune_core.config import config_from_dict
from lattune_core.errors import ConfigError
from lattune_tui.cli import main

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = ROOT / "sample_logs" / "autoware" / "lateral_controller_defaults.param.yaml"
COST = re.compile(r"cost (\S+) → (\S+) \(")


@pytest.fixture(scope="module")
def bag(autoware_sample) -> Path:
    return autoware_sample(15.0)[1].parent  # every command writes its --out elsewhere


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The user's copy of Autoware's defaults as shipped (osqp: the fast backend runs it)."""
    path = tmp_path_factory.mktemp("params") / "vehicle.param.yaml"
    path.write_text(DEFAULTS.read_text())
    return path


def keys(path: Path) -> list[str]:
    """Every key of a parameter file, nested ones dotted, in the file's order."""

    def walk(node, prefix: str) -> list[str]:
        out = []
        for key, value in node.items():
            out.append(prefix + key)
            if hasattr(value, "items"):
                out += walk(value, f"{prefix}{key}.")
        return out

    return walk(YAML(typ="rt").load(path.read_text()), "")


def test_tuned_weights_go_back_into_the_users_file_and_score_the_same(
    bag: Path, vehicle: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "tuned.param.yaml"
    code = main(["--batch", str(bag), "--params", str(vehicle), "--tuner", "lm",
                 "--max-iter", "8", "--out", str(out)])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 0, err
    start, final = map(float, COST.search(err).groups())
    assert final < start
    assert keys(out) == keys(vehicle)  # every key, in its order
    before, after = read_params(vehicle), read_params(out)
    free = {"lat_error", "heading_error_squared_vel", "steering_input_squared_vel", "lat_jerk"}
    for p in PARAMETERS:
        if p.name in free:
            assert getattr(after, p.key) != getattr(before, p.key), p.key
        elif p.name != "heading_error":  # free, but may stay at its 0
            assert getattr(after, p.key) == getattr(before, p.key), p.key
    text = out.read_text()
    assert text.startswith("# tuned by lattune") and f"started from {vehicle}" in text
    assert "(lattune: was 1.0)" in text  # the changed line keeps its comment and says so
    assert main(["--batch", str(bag), "--evaluate", str(out)]) == 0
    scored = capsys.readouterr().out
    assert f"cost J (sum over 1 drive): {final:.6g}" in scored


def test_without_params_the_tuned_weights_go_into_autowares_shipped_file(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "tuned.param.yaml"
    code = main(["--batch", str(bag), "--component", "autoware_mpc", "--tuner", "lm",
                 "--max-iter", "1", "--out", str(out)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert keys(out) == keys(DEFAULTS)  # every key of the shipped file, in its order
    text = out.read_text()
    assert "started from Autoware's shipped lateral_controller_defaults.param.yaml" in text
    before, after = read_params(DEFAULTS), read_params(out)
    assert after.mpc_weight_lat_error != before.mpc_weight_lat_error  # a free weight, tuned
    assert after.mpc_prediction_horizon == before.mpc_prediction_horizon


def test_the_config_chooses_the_component_and_its_file() -> None:
    config = config_from_dict({"component": "autoware_mpc", "params": str(DEFAULTS),
                               "backend": "reference"})  # fmt: skip
    assert isinstance(config.planner, MpcSettings) and config.planner.qp_solver_type == "osqp"
    assert config.held[0] == "steering_input" and "lat_error" not in config.held
    saved = config.to_dict()
    assert "planner" not in saved and saved["params"] == str(DEFAULTS)
    assert set(saved["cost"]) == {"scale", "d", "theta", "kappa", "steer", "steering", "weighting"}
    again = config_from_dict(saved)  # saved and read back: the same run
    assert again.planner == config.planner and again.to_dict() == saved
    with pytest.raises(
        ConfigError, match=r"planner \(autoware_mpc's settings go in \[autoware_mpc\]"
    ):
        config_from_dict({"component": "autoware_mpc", "planner": {"horizon": 5}})
    with pytest.raises(ConfigError, match="paper_mpc has no parameter file"):
        config_from_dict({"params": str(DEFAULTS)})


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--params", "{pid}"], "not a parameter file of autoware_mpc_lateral_controller"),
        (["--params", "{int}"], "mpc_weight_lat_error is 1, an integer"),
        (["--component", "paper_mpc"], "give --component autoware_mpc"),
        (["--params", "{vehicle}", "--hold", "w_u"], "--hold w_u: no such weight"),
        (["--params", "{vehicle}", "--config", "{steering}"], "has no steer recording"),
    ],
)
def test_bad_input_is_one_message_exit_2_nothing_written(
    args: list[str],
    message: str,
    vehicle: Path,
    tmp_path: Path,
    test_track_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    pid = tmp_path / "pid.param.yaml"
    pid.write_text("/**:\n  ros__parameters:\n    kp: 1.0\n    ki: 0.1\n")
    integer = tmp_path / "int.param.yaml"
    integer.write_text(
        vehicle.read_text().replace("mpc_weight_lat_error: 1.0", "mpc_weight_lat_error: 1")
    )
    steering = tmp_path / "steering.toml"
    steering.write_text('component = "autoware_mpc"\n[cost]\nsteering = "on"\n')
    names = {"pid": pid, "int": integer, "vehicle": vehicle, "steering": steering}
    out = tmp_path / "tuned.param.yaml"
    argv = ["--batch", str(test_track_path), *[a.format(**names) for a in args], "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    # the file's keys Autoware's re-simulation ignores are warned of, one line each, every run
    errors = [line for line in err if not line.startswith("lattune-tui: warning: ")]
    assert len(errors) == 1 and message in errors[0], err
    assert not out.exists()


def test_osqp_asked_for_but_not_installed(tmp_path: Path, test_track_path: Path) -> None:
    """A module path where ``import osqp`` fails, as on a machine without the package."""
    (tmp_path / "osqp.py").write_text("raise ImportError('No module named osqp')\n")
    out = tmp_path / "tuned.param.yaml"
    # this checkout's packages behind the fake osqp, and the shipped file's one warning
    # (its new_traj_duration_time, ignored in re-simulation) left out of stderr
    here = [Path(lattune_core.__file__).parents[1], Path(lattune_tui.__file__).parents[1]]
    path = ":".join(map(str, [tmp_path, *here]))
    shipped_warning = "ignore:new_traj_duration_time"
    proc = subprocess.run(
        [sys.executable, "-c", "import sys; from lattune_tui.cli import main; sys.exit(main())",
         "--batch", str(test_track_path), "--params", str(DEFAULTS), "--backend", "reference",
         "--out", str(out)],
        capture_output=True, text=True, timeout=120,
        env={"PYTHONPATH": path, "PATH": "/usr/bin:/bin", "PYTHONWARNINGS": shipped_warning},
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "qp_solver_type osqp needs the osqp package" in proc.stderr
    errors = [
        x for x in proc.stderr.strip().splitlines() if not x.startswith("lattune-tui: warning:")
    ]
    assert len(errors) == 1 and not out.exists()  # one refusal (besides the keys it ignores)


def test_a_json_result_with_a_zero_weight_is_scored(
    bag: Path, vehicle: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Autoware's heading_error starts at 0; the bounds allow 0, so --evaluate of a JSON
    result with it is scored as the .param.yaml it came from (not "not positive")."""
    result = tmp_path / "tuned.json"
    code = main(["--batch", str(bag), "--params", str(vehicle), "--tuner", "lm",
                 "--max-iter", "1", "--out", str(result)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    text = result.read_text().replace('"heading_error": ', '"heading_error": 0.0, "_was": ', 1)
    zeroed = tmp_path / "zeroed.json"
    zeroed.write_text(text)
    capsys.readouterr()
    code = main(["--batch", str(bag), "--params", str(vehicle), "--evaluate", str(zeroed)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "cost J (sum over 1 drive)" in captured.out


def test_a_saved_config_pins_its_parameter_file_by_hash(vehicle: Path, tmp_path: Path) -> None:
    from lattune_core.config import file_sha256, load_config, save_config

    params = tmp_path / "mine.param.yaml"
    params.write_text(vehicle.read_text())
    config = config_from_dict({"component": "autoware_mpc", "params": str(params)})
    assert config.params_sha256 == file_sha256(params)
    saved = tmp_path / "run.toml"
    save_config(saved, config)
    assert load_config(saved).to_dict() == config.to_dict()  # reproduced as saved
    edited = params.read_text().replace("mpc_weight_lat_error: 1.0", "mpc_weight_lat_error: 2.0")
    params.write_text(edited)
    with pytest.raises(ConfigError, match=r"param\.yaml' changed since this config was saved"):
        load_config(saved)

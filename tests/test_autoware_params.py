"""Autoware's lateral controller parameter file: read typed, written back key for key."""

from __future__ import annotations

from pathlib import Path

import pytest
from ruamel.yaml import YAML

from lattune_core.components.autoware_mpc.params import (
    ParamFileError,
    export_params,
    parse_params,
    read_params,
    settings_values,
    write_params,
)


def flat_items(text: str) -> list[tuple[str, object]]:
    """Every (dotted key, value) of the file's parameters, in the file's order."""
    ((_, body),) = YAML(typ="safe").load(text).items()

    def walk(prefix: str, mapping: dict) -> list[tuple[str, object]]:
        out: list[tuple[str, object]] = []
        for key, value in mapping.items():
            if isinstance(value, dict):
                out += walk(f"{prefix}{key}.", value)
            else:
                out.append((f"{prefix}{key}", value))
        return out

    return walk("", body["ros__parameters"])


@pytest.fixture(scope="module")
def defaults_path(shared_data) -> Path:
    return shared_data / "autoware" / "lateral_controller_defaults.param.yaml"


@pytest.fixture(scope="module")
def defaults_text(defaults_path) -> str:
    return defaults_path.read_text()


def test_the_defaults_read_and_written_back_keep_keys_order_values_and_comments(
    defaults_path, defaults_text
) -> None:
    settings = read_params(defaults_path)
    assert settings.mpc_prediction_horizon == 50
    assert settings.mpc_weight_steer_acc == pytest.approx(1e-6)
    assert settings.steer_rate_lim_dps_list_by_curvature == (40.0, 50.0, 60.0)
    assert settings.steering_offset.average_num == 1000
    # in Autoware's file, not declared by the node (it reads the mpc_-prefixed ones)
    assert settings.extra == {"acceleration_limit": 2.0, "velocity_time_constant": 0.3}

    written = write_params(defaults_text, settings_values(settings))
    assert flat_items(written) == flat_items(defaults_text)
    assert parse_params(written) == settings
    comments = [line.split("#", 1)[1] for line in defaults_text.splitlines() if "#" in line]
    assert all(comment in written for comment in comments)


def test_tuned_values_replace_only_their_lines_and_the_provenance_comes_first(
    defaults_text,
) -> None:
    tuned = {"mpc_weight_lat_error": 0.37, "mpc_weight_lat_jerk": 0.025}
    written = write_params(defaults_text, tuned, ["tuned by lattune", "log: drive.mcap"])
    assert written.startswith("# tuned by lattune\n# log: drive.mcap\n/**:")
    before, after = dict(flat_items(defaults_text)), dict(flat_items(written))
    assert list(after) == list(before)
    assert {k: v for k, v in after.items() if before[k] != v} == tuned
    line = next(x for x in written.splitlines() if "mpc_weight_lat_error:" in x)
    assert "lateral error weight in matrix Q" in line and "was 1.0" in line
    assert parse_params(written, "written").mpc_weight_lat_jerk == 0.025


def test_a_parameter_file_of_another_node_is_refused_with_one_message() -> None:
    longitudinal = "/**:\n  ros__parameters:\n    kp: 1.0\n    ki: 0.1\n    kd: 0.0\n"
    with pytest.raises(ParamFileError, match="another node"):
        parse_params(longitudinal, "pid.param.yaml")
    with pytest.raises(ParamFileError, match="ros__parameters"):
        parse_params("/**:\n  mpc_prediction_horizon: 50\n", "flat.yaml")


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("mpc_weight_lat_error: 1.0", "mpc_weight_lat_error: 1", r"integer.*write 1\.0"),
        ("mpc_prediction_horizon: 50", "mpc_prediction_horizon: 50.5", "must be an integer"),
        ("enable_path_smoothing: false", "enable_path_smoothing: no_thanks", "bool"),
        ("[40.0, 50.0, 60.0]", "[40, 50, 60]", "list of doubles"),
    ],
)
def test_a_key_of_the_wrong_type_is_refused_naming_it(defaults_text, old, new, match) -> None:
    key = old.split(":")[0] if ":" in old else "steer_rate_lim_dps_list_by_curvature"
    with pytest.raises(ParamFileError, match=match) as caught:
        parse_params(defaults_text.replace(old, new, 1), "mine.param.yaml")
    assert f"mine.param.yaml: {key}" in str(caught.value)


def test_a_refused_export_writes_nothing(defaults_text, tmp_path: Path) -> None:
    target = tmp_path / "tuned.param.yaml"
    with pytest.raises(ParamFileError, match="no parameter"):
        export_params(target, defaults_text, {"mpc_weight_lateral": 2.0})
    with pytest.raises(ParamFileError, match="cannot take"):
        export_params(target, defaults_text, {"mpc_prediction_horizon": 2.5})
    assert not target.exists()
    export_params(target, defaults_text, {"mpc_weight_lat_error": 0.5}, ["lattune"])
    assert read_params(target).mpc_weight_lat_error == 0.5
    with pytest.raises(FileExistsError):
        export_params(target, defaults_text, {"mpc_weight_lat_error": 0.6})
    assert read_params(target).mpc_weight_lat_error == 0.5

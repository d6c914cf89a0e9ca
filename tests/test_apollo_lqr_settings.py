"""The LQR's settings read from Apollo's own conf files, and bad confs refused."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("google.protobuf")

from lattune_core.components.apollo_lqr.settings import (
    LqrSettings,
    VehicleParams,
    control_conf_message,
    vehicle_params,
)
from lattune_core.errors import ConfigError


@pytest.fixture(scope="module")
def apollo(shared_data: Path) -> Path:
    return shared_data / "apollo"


def test_the_defaults_are_the_shipped_conf_and_vehicle(apollo: Path) -> None:
    vehicle = vehicle_params(apollo / "vehicle_param.pb.txt")
    conf = LqrSettings.from_message(control_conf_message(apollo / "control_conf.pb.txt"), vehicle)
    assert vehicle == VehicleParams()
    assert conf == LqrSettings()


def test_the_model_is_load_control_conf_s(apollo: Path) -> None:
    conf = LqrSettings.from_message(
        control_conf_message(apollo / "testdata/conf/control_conf.pb.txt")
    )
    # four corners of 520 kg on a 2.8448 m wheel base: the centre of mass half-way
    assert conf.mass == 2080.0
    assert conf.lf == conf.lr == pytest.approx(2.8448 / 2, rel=1e-15)
    assert conf.iz == pytest.approx(2 * 1040.0 * (2.8448 / 2) ** 2, rel=1e-15)
    assert conf.switch_speed == 2.0 and conf.matrix_q == (0.005, 0.0, 1.0, 0.0)
    assert conf.vehicle.steer_single_direction_max_degree == pytest.approx(470.0, abs=0.01)


def test_a_conf_without_the_lateral_section_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "control_conf.pb.txt"
    path.write_text("minimum_speed_protection: 0.1\n")
    with pytest.raises(ConfigError, match="no lat_controller_conf"):
        LqrSettings.from_message(control_conf_message(path))


def test_a_field_of_the_wrong_type_is_refused_with_its_place(tmp_path: Path) -> None:
    path = tmp_path / "control_conf.pb.txt"
    path.write_text('lat_controller_conf {\n  ts: "fast"\n}\n')
    with pytest.raises(ConfigError, match=r"control_conf.pb.txt: 2:\d+ .*ts"):
        control_conf_message(path)


def test_matrix_q_must_have_four_plus_preview_entries() -> None:
    with pytest.raises(ConfigError, match="matrix_q has 3 entries"):
        LqrSettings(matrix_q=(1.0, 0.0, 1.0))

"""Every key of Autoware's parameter file moves the re-simulation, or the docs say why not.

Each key of the shipped lateral_controller_defaults.param.yaml is changed in turn: a key
the docs list as ignored must leave the run exactly as it was, one they list as refused
must be refused, and every other key must change the steering of the run.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from lattune_core.components.autoware_mpc import port
from lattune_core.components.autoware_mpc.kernels import kernel_inputs, kernel_run
from lattune_core.components.autoware_mpc.params import (
    ParamFileError,
    parse_params,
    read_params,
    settings_values,
)
from lattune_core.components.autoware_mpc.port import (
    DelayLagPlant,
    IgnoredKeyWarning,
    MpcSettings,
    reference_run,
    weights_from_params,
)
from lattune_core.errors import ConfigError
from lattune_core.io import drive_from_arrays
from lattune_core.reference import ReferencePath

DOCS = Path(__file__).resolve().parents[1] / "docs" / "autoware_mpc.md"
ROW = re.compile(r"^\| `([a-z_.]+)` \| ([^|]+) \| ([^|]+) \|$")
# A change for each key that makes a difference where any would (else the value doubled,
# a flag flipped); and the setting it needs to matter in (the low-curvature weights need
# their threshold, the path filter's window the filter, the rate limits the osqp solver).
CHANGE = {
    "traj_resample_dist": 0.2,
    "curvature_list_for_steer_rate_lim": [0.02, 0.04, 0.2],
    "path_filter_moving_ave_num": 10,
    "curvature_smoothing_num_traj": 3,
    "curvature_smoothing_num_ref_steer": 3,
    "qp_solver_type": "osqp",
    "mpc_prediction_horizon": 30,
    "mpc_weight_steer_acc": 1e-2,
    "mpc_low_curvature_weight_steer_acc": 1e-2,
    "mpc_low_curvature_thresh_curvature": 0.01,
    "mpc_zero_ff_steer_deg": 10.0,
    "mpc_acceleration_limit": 0.2,  # below the drive's 0.5 m/s²: the limit binds
    "mpc_min_prediction_length": 50.0,
    "vehicle_model_type": "dynamics",
    "input_delay": 0.12,
    # the stop logic on a drive that never stands: each key with the others let through
    "stop_state_entry_ego_speed": 100.0,
    "stop_state_entry_target_speed": 100.0,
    "converged_steer_rad": 1e-9,
    "steering_offset.average_num": 10,
    "steering_offset.steering_offset_limit": 1e-5,
}
CONTEXT = {
    **{
        key: {"mpc_low_curvature_thresh_curvature": 0.01}
        for key in (
            "mpc_low_curvature_weight_lat_error",
            "mpc_low_curvature_weight_heading_error",
            "mpc_low_curvature_weight_heading_error_squared_vel",
            "mpc_low_curvature_weight_steering_input",
            "mpc_low_curvature_weight_steering_input_squared_vel",
            "mpc_low_curvature_weight_lat_jerk",
            "mpc_low_curvature_weight_steer_rate",
            "mpc_low_curvature_weight_steer_acc",
        )
    },
    "path_filter_moving_ave_num": {"enable_path_smoothing": True},
    "stop_state_entry_ego_speed": {"stop_state_entry_target_speed": 100.0},
    "stop_state_entry_target_speed": {"stop_state_entry_ego_speed": 100.0},
    "converged_steer_rad": {
        "stop_state_entry_ego_speed": 100.0,
        "stop_state_entry_target_speed": 100.0,
    },
    "keep_steer_control_until_converged": {
        "stop_state_entry_ego_speed": 100.0,
        "stop_state_entry_target_speed": 100.0,
        "converged_steer_rad": 1e-9,
    },
    "steer_rate_lim_dps_list_by_curvature": {"qp_solver_type": "osqp"},
    "steer_rate_lim_dps_list_by_velocity": {"qp_solver_type": "osqp"},
    # the tables' keys matter where their limits bind
    "curvature_list_for_steer_rate_lim": {
        "qp_solver_type": "osqp",
        "steer_rate_lim_dps_list_by_curvature": [2.0, 2.5, 3.0],
    },
    "velocity_list_for_steer_rate_lim": {
        "qp_solver_type": "osqp",
        "steer_rate_lim_dps_list_by_velocity": [3.0, 2.5, 2.0],
    },
}


def changed(value):
    if isinstance(value, bool):
        return not value
    if isinstance(value, tuple):
        return [v * 0.05 for v in value]
    if isinstance(value, int | float):
        return value * 2 if value else 0.5
    raise AssertionError(f"no change for {value!r}")


def documented() -> dict[str, str]:
    """The docs' table of the file's keys: key → what the re-simulation does with it."""
    section = DOCS.read_text(encoding="utf-8").split("**The file's keys.**", 1)[1]
    rows = (ROW.match(line) for line in section.split("\n\n", 2)[1].splitlines())
    return {m[1]: m[2].strip() for m in rows if m and m[1] != "key"}


@pytest.fixture(scope="module")
def text(shared_data) -> str:
    path = shared_data / "autoware" / "lateral_controller_defaults.param.yaml"
    return path.read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def drive():
    """An accelerating car (the velocity filter acts; past 5.56 m/s on the straight the
    offset estimator learns) into a 0.05 1/m curve, 0.3 m off."""
    s_ref = np.arange(0.0, 300.0, 1.0)
    theta = np.where(s_ref > 35.0, (s_ref - 35.0) * 0.05, 0.0)
    road = ReferencePath(s_ref, theta, np.where(s_ref > 35.0, 0.05, 0.0))
    t = np.arange(0.0, 4.0, 1.0 / 30.0)
    s = 20.0 + 5.0 * t + 0.25 * t**2
    th, kappa, _ = road.sample(s)
    return drive_from_arrays(t, s, 5.0 + 0.5 * t, 0 * t + 0.3, th, kappa, road)


def run(drive, params) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgnoredKeyWarning)
        settings = MpcSettings.from_params(params)
    weights = weights_from_params(params)
    plant = DelayLagPlant(steer_bias=0.01)  # the offset estimator has an offset to learn
    if settings.qp_solver_type == "osqp":
        return reference_run(drive, settings, weights, plant)[1]
    return kernel_run(drive, kernel_inputs(drive, settings, plant), weights)[1]


@pytest.mark.slow
def test_every_key_of_the_file_moves_the_run_or_is_documented(text, drive) -> None:
    params = parse_params(text).replace({"qp_solver_type": "unconstraint_fast"})
    keys = settings_values(params)
    extra = set(params.extra)
    docs = documented()
    assert extra == {"acceleration_limit", "velocity_time_constant"} <= set(docs)
    assert set(docs) <= set(keys) | extra, "the docs list keys the file does not have"
    base_runs: dict[str, np.ndarray] = {}
    for key, value in keys.items():
        context = CONTEXT.get(key, {})
        base = params.replace(context)
        change = {**context, key: CHANGE[key] if key in CHANGE else changed(value)}
        what = docs.get(key, "used")
        if what.startswith("refused"):
            with pytest.raises(ConfigError, match=key):
                MpcSettings.from_params(params.replace(change))
            continue
        before = base_runs.setdefault(str(context), run(drive, base))
        after = run(drive, params.replace(change))
        moved = float(np.abs(after - before).max())
        if what.startswith("ignored"):
            assert moved == 0.0, f"{key} is documented as ignored but moves the run by {moved}"
        else:
            assert moved > 1e-9, f"{key} = {change[key]!r} does not move the run"


def test_the_keys_the_node_does_not_declare_are_not_required(text) -> None:
    lines = [
        line
        for line in text.splitlines()
        if not line.lstrip().startswith(("acceleration_limit:", "velocity_time_constant:"))
    ]
    params = parse_params("\n".join(lines))
    assert "acceleration_limit" not in params.extra
    # a declared key is still required
    declared = [line for line in lines if not line.lstrip().startswith("input_delay:")]
    with pytest.raises(ParamFileError, match="lacks input_delay"):
        parse_params("\n".join(declared))


def test_an_ignored_key_is_warned_about_once_by_name(text, monkeypatch, tmp_path) -> None:
    monkeypatch.setattr(port, "_warned", set())
    path = tmp_path / "lateral.param.yaml"
    path.write_text(text, encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        MpcSettings.from_params(read_params(path))
        MpcSettings.from_params(read_params(path))
    names = [str(w.message).split(":")[0] for w in caught if w.category is IgnoredKeyWarning]
    assert sorted(names) == sorted(port.IGNORED_KEYS)
    docs = documented()
    assert all("warned" in docs[name] for name in names)


def test_an_enable_flag_the_port_does_not_model_is_refused_with_the_fix(text) -> None:
    params = parse_params(text)
    for key in port.UNMODELLED_FLAGS:
        with pytest.raises(ConfigError, match=f"{key}: true: .*set it false"):
            MpcSettings.from_params(params.replace({key: True}))

"""Apollo's own tests of its lateral controller, run against the port.

Apollo's numbers are transcribed from ``peer_tests/lat_controller_test.cc`` and
``testdata/simple_control_test/result_simple_test_0.pb.txt`` (the golden of
``simple_control_test.cc``), with the harness of ``control_test_base.cc``: the test conf
``testdata/conf/control_conf.pb.txt``, a fresh controller, one step.

The golden file cannot be reproduced from the shipped inputs, by this port or by Apollo's
own current code: it was written in 2017 (sequence 7932, 2017-05-24) by an earlier
``LatController`` from other frames, and ``ControlTestBase::test_control`` only logs
"found diff" and passes when a result differs. The tests below show each term that
differs and why, and check the relations between the golden's fields that the port's
formulas share.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("google.protobuf")

from lattune_core.components.apollo_lqr import control_step
from lattune_core.components.apollo_lqr.filters import lpf_coefficients
from lattune_core.components.apollo_lqr.reference import (
    LatController,
    normalize_angle,
    trajectory_of,
    vehicle_state,
)
from lattune_core.components.apollo_lqr.settings import (
    LqrSettings,
    control_conf_message,
    read_text_message,
)
from lattune_core.io.apollo.proto.modules.common_msgs.chassis_msgs import chassis_pb2
from lattune_core.io.apollo.proto.modules.common_msgs.control_msgs import control_cmd_pb2
from lattune_core.io.apollo.proto.modules.common_msgs.localization_msgs import localization_pb2
from lattune_core.io.apollo.proto.modules.common_msgs.planning_msgs import planning_pb2


@pytest.fixture(scope="module")
def apollo(shared_data: Path) -> Path:
    return shared_data / "apollo"


@pytest.fixture(scope="module")
def test_conf(apollo: Path):
    """The golden tests' conf; MRAC off: the golden predates it (Apollo 5.0, 2019) and the
    port refuses it."""
    conf = control_conf_message(apollo / "testdata/conf/control_conf.pb.txt")
    assert conf.lat_controller_conf.enable_steer_mrac_control
    conf.lat_controller_conf.enable_steer_mrac_control = False
    return conf


@pytest.fixture(scope="module")
def golden(apollo: Path):
    path = apollo / "testdata/simple_control_test/result_simple_test_0.pb.txt"
    return read_text_message(path, control_cmd_pb2.ControlCommand)


@pytest.fixture(scope="module")
def simple_step(apollo: Path, test_conf) -> dict[str, float]:
    case = apollo / "testdata/simple_control_test"
    return control_step(
        test_conf,
        apollo / "vehicle_param.pb.txt",
        case / "1_localization.pb.txt",
        case / "1_chassis.pb.txt",
        case / "1_planning.pb.txt",
    )


# -- lat_controller_test.cc: ComputeLateralErrors -----------------------------------------


def test_compute_lateral_errors_matches_lat_controller_test(apollo: Path, test_conf) -> None:
    """``LatControllerTest.ComputeLateralErrors``: the errors at the rear axle (the test calls
    the function with the vehicle state's x, y), map-reference unify off, tolerance 1e-3."""
    case = apollo / "testdata/lateral_controller_test"
    settings = replace(LqrSettings.from_message(test_conf), enable_map_reference_unify=False)
    localization = read_text_message(
        case / "1_localization.pb.txt", localization_pb2.LocalizationEstimate
    )
    chassis = read_text_message(case / "1_chassis.pb.txt", chassis_pb2.Chassis)
    planning = read_text_message(case / "1_planning.pb.txt", planning_pb2.ADCTrajectory)
    state = vehicle_state(localization, chassis, settings)
    debug: dict[str, float] = {}
    LatController(settings).compute_lateral_errors(
        state.x,
        state.y,
        state.heading,
        state.linear_velocity,
        state.angular_velocity,
        state.linear_acceleration,
        trajectory_of(planning),
        debug,
    )
    expected = {
        "heading_error": -0.03549,
        "heading_error_rate": 0.0044552856731,
        "lateral_error": 1.30917375441,
        "lateral_error_rate": 0.0,
        "ref_heading": -1.81266,
        "curvature": -0.00237307,
    }
    for name, value in expected.items():
        assert debug[name] == pytest.approx(value, abs=1e-3), name
    # the port is closer than Apollo's tolerance: the test's values are rounded prints
    assert debug["heading_error_rate"] == pytest.approx(0.0044552856731, abs=1e-7)
    assert debug["ref_heading"] == pytest.approx(-1.81266, abs=1e-5)


# -- simple_control_test.cc: the golden result_simple_test_0 -------------------------------


def test_the_golden_is_of_other_inputs_than_the_shipped_ones(
    apollo: Path, golden, simple_step: dict[str, float]
) -> None:
    """The state fields differ because the frames differ: the port's heading, speed and
    steering are the shipped frames' own (as ``VehicleStateProvider`` reads them), and the
    golden's are not those."""
    case = apollo / "testdata/simple_control_test"
    localization = read_text_message(
        case / "1_localization.pb.txt", localization_pb2.LocalizationEstimate
    )
    chassis = read_text_message(case / "1_chassis.pb.txt", chassis_pb2.Chassis)
    lat = golden.debug.simple_lat_debug
    assert simple_step["heading"] == localization.pose.heading == 1.24020744288
    assert lat.heading == -1.90242888464
    assert simple_step["ref_speed"] == chassis.speed_mps == pytest.approx(2.68611121178)
    assert lat.ref_speed == 1.0
    assert simple_step["steering_position"] == chassis.steering_percentage
    assert lat.steering_position == 15.2553195953
    # the golden's header is a later frame (sequence 7932) than the planning's (257)
    assert golden.header.sequence_num == 7932


def test_the_golden_lateral_error_rate_is_not_v_sin_heading_error(golden) -> None:
    """The source (and the port) set ė = v sin θe; the golden's ė is not its own ref_speed
    times sin of its own heading error: the 2017 controller computed it otherwise."""
    lat = golden.debug.simple_lat_debug
    assert lat.lateral_error_rate == 0.000176367888248
    assert lat.ref_speed * math.sin(lat.heading_error) == pytest.approx(-0.072048, abs=1e-6)


def test_the_golden_gains_are_not_the_sources_lqr_at_its_speed(test_conf, golden) -> None:
    """Its contributions over its own state imply K(0,0..2); ``SolveLQRProblem`` with the
    test conf (Q = diag(0.005, 0, 1, 0), eps 0.01, 100 iterations) at its ref_speed of
    1 m/s gives gains 3 to 12 times smaller: 100 iterations from P = Q at ts = 0.01 s are
    far from converged, and Apollo's stopping rule (the signed largest change of P below
    eps) does not fire here. Let it iterate until that rule fires (981 iterations) and it
    gives the golden's gains to 1.5 %: the 2017 controller's solve had converged."""
    lat = golden.debug.simple_lat_debug
    settings = LqrSettings.from_message(test_conf)
    controller = LatController(settings)
    conv = controller.percent_per_rad
    state = (lat.lateral_error, lat.lateral_error_rate, lat.heading_error)
    contributions = (
        lat.steer_angle_lateral_contribution,
        lat.steer_angle_lateral_rate_contribution,
        lat.steer_angle_heading_contribution,
    )
    implied = np.array([c / (-x * conv) for c, x in zip(contributions, state, strict=True)])
    np.testing.assert_allclose(implied, [0.0380409, 2.52143e-4, 1.02421], rtol=1e-5)
    k = controller.gain(lat.ref_speed)[0, :3]
    assert controller.iterations == settings.max_iteration == 100
    assert np.all(implied / k > 3)
    converged = LatController(replace(settings, max_iteration=10_000))
    longer = converged.gain(lat.ref_speed)[0, :3]
    assert converged.iterations == 981
    np.testing.assert_allclose(implied / longer, 1.0, rtol=0.015)


def test_the_golden_fields_keep_the_ports_relations(golden) -> None:
    """What the golden and the port share: feedback = the sum of the four contributions,
    heading error = heading − ref heading (wrapped), to the golden's printed precision."""
    lat = golden.debug.simple_lat_debug
    contributions = (
        lat.steer_angle_lateral_contribution
        + lat.steer_angle_lateral_rate_contribution
        + lat.steer_angle_heading_contribution
        + lat.steer_angle_heading_rate_contribution
    )
    assert contributions == pytest.approx(lat.steer_angle_feedback, rel=1e-10)
    assert normalize_angle(lat.heading - lat.ref_heading) == pytest.approx(
        lat.heading_error, abs=1e-11
    )


def test_the_golden_steering_is_unfiltered_the_sources_is_filtered(
    golden, simple_step: dict[str, float], test_conf
) -> None:
    """``steering_target`` 15.9242153832: the golden's steer angle is feedback plus
    feed-forward (plus 8.7e-5, a term the 2017 controller had), unfiltered. The source
    passes the limited command through the Butterworth low-pass, which from rest gives the
    first step's gain (about 0.064 at 10 Hz and 100 Hz), so a fresh controller's first
    command is that fraction: the port's is, exactly."""
    lat = golden.debug.simple_lat_debug
    assert golden.steering_target == lat.steer_angle == 15.9242153832
    unfiltered = lat.steer_angle_feedback + lat.steer_angle_feedforward
    assert lat.steer_angle - unfiltered == pytest.approx(8.71e-5, abs=1e-7)
    lat_conf = test_conf.lat_controller_conf
    _, numerators = lpf_coefficients(lat_conf.ts, lat_conf.cutoff_freq)
    assert numerators[0] == pytest.approx(0.0640, abs=1e-4)
    assert simple_step["steer_angle"] == numerators[0] * simple_step["steer_angle_limited"]
    assert simple_step["steering_target"] == simple_step["steer_angle"]


def test_control_step_on_the_shipped_frames_is_the_sources_arithmetic(
    simple_step: dict[str, float], apollo: Path
) -> None:
    """The shipped frames through the port: the feedback is −K x in percent, each
    contribution its term, the feed-forward the source's; the centre of mass lies lr ahead
    of the rear axle (``state_transform_to_com_drive``)."""
    contributions = [
        simple_step[f"steer_angle_{name}_contribution"]
        for name in ("lateral", "lateral_rate", "heading", "heading_rate")
    ]
    assert sum(contributions) == pytest.approx(simple_step["steer_angle_feedback"], rel=1e-12)
    assert simple_step["steer_angle_limited"] == pytest.approx(
        simple_step["steer_angle_feedback"]
        + simple_step["steer_angle_feedforward"]
        + simple_step["steer_angle_feedback_augment"],
        rel=1e-12,
    )
    # the test conf has no lead-lag compensation
    assert simple_step["steer_angle_feedback_augment"] == 0.0
    assert simple_step["heading_error"] == pytest.approx(
        normalize_angle(simple_step["heading"] - simple_step["ref_heading"]), abs=1e-15
    )

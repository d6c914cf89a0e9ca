"""The node's logic around the MPC: the steering offset estimator, the stop / keep-steering logic.

A drive with a 5 s stop and a plant whose steering report is biased runs through both;
the loop is held step by step to MpcLateralController::run written out below, line by
line, and the compiled kernel (with its sensitivities) to the loop.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
import pytest

from lattune_bench.samples_autoware import PLANTED_AUTOWARE_WEIGHTS
from lattune_core.components.autoware_mpc.kernels import (
    kernel_inputs,
    kernel_run,
    kernel_sensitivities,
)
from lattune_core.components.autoware_mpc.node import (
    NodeSettings,
    SteeringOffsetEstimator,
    stoppable,
)
from lattune_core.components.autoware_mpc.port import (
    AutowareMpc,
    DelayLagPlant,
    MpcSettings,
    delayed_command,
    initial_steer,
    planned_speed,
    plant_step,
    prepare_reference,
    reference_loop,
)
from lattune_core.io import drive_from_arrays
from lattune_core.reference import ReferencePath

BIAS = 0.01  # rad, the steering report over the wheels' angle
SETTINGS = MpcSettings(
    qp_solver_type="unconstraint_fast",
    node=NodeSettings(offset_average_num=60),  # the offset converges within the drive
    float32_command=False,  # kept double: central differences see the cast's 1e-8 rad steps
)


def test_the_offset_estimator_is_the_mean_of_its_store_of_zeros_clamped() -> None:
    settings = NodeSettings(offset_average_num=4, offset_limit=0.02)
    estimator = SteeringOffsetEstimator(2.79, settings)
    straight = 0.01  # measured steering; the yaw rate says the wheels are straight
    offsets = []
    for _ in range(6):
        estimator.update(10.0, 0.0, straight)
        offsets.append(estimator.offset)
    # the store starts as 4 zeros: the mean climbs by a quarter of 0.01 each update
    np.testing.assert_allclose(offsets, [0.0025, 0.005, 0.0075, 0.01, 0.01, 0.01])
    estimator.update(3.0, 0.0, 0.03)  # below update_vel_threshold: no update
    estimator.update(10.0, 0.0, 0.04)  # over update_steer_threshold: none either
    assert estimator.offset == pytest.approx(0.01)
    # a yaw rate that matches the steering leaves no offset; beyond the limit it clamps
    turning = SteeringOffsetEstimator(2.79, NodeSettings(offset_average_num=1))
    turning.update(10.0, 10.0 * math.tan(0.03) / 2.79, 0.03)
    assert abs(turning.offset) < 1e-15
    biased = SteeringOffsetEstimator(2.79, NodeSettings(offset_average_num=1))
    biased.update(10.0, 0.0, 0.03)
    assert biased.offset == 0.02


def test_stoppable_needs_the_ego_standing_and_a_stop_within_a_metre() -> None:
    knots = np.arange(0.0, 10.0, 1.0)
    planned = np.array([5.0, 5.0, 3.0, 0.0, 2.0, 5.0, 5.0, 5.0, 5.0, 5.0])
    settings = NodeSettings()
    s_ego = np.array([2.2, 2.2, 0.4, 3.4, 1.4])
    v_ego = np.array([0.0, 0.5, 0.0, 0.0, 0.0])
    # 2.2: nearest knot 2, then 3 (a stop) within a metre; moving: no; 0.4: knots 0..2
    # carry no stop; 3.4: on the stop; 1.4: knots 1, 2, 3 (covered 2 m > 1 m at knot 3)
    out = stoppable(knots, planned, s_ego, v_ego, settings)
    assert out.tolist() == [True, False, False, True, True]


def stop_drive():
    """8 m/s on a straight into a gentle curve, a stop of 5 s on it, then away again."""
    s_ref = np.arange(0.0, 300.0, 1.0)
    theta = np.where(s_ref > 40.0, (s_ref - 40.0) * 0.01, 0.0)
    road = ReferencePath(s_ref, theta, np.where(s_ref > 40.0, 0.01, 0.0))
    t = np.arange(0.0, 12.0, 1.0 / 30.0)
    v = np.interp(t, [0.0, 3.0, 5.0, 10.0, 12.0], [8.0, 8.0, 0.0, 0.0, 4.0])
    s = 5.0 + np.concatenate([[0.0], np.cumsum(np.diff(t) * 0.5 * (v[1:] + v[:-1]))])
    th, kappa, _ = road.sample(s)
    return drive_from_arrays(t, s, v, 0 * t + 0.2, th, kappa, road)


@pytest.fixture(scope="module")
def drive():
    return stop_drive()


def node_run(drive, settings, weights, plant):
    """MpcLateralController::run around calculateMPC, written out (one tick a loop)."""
    ref = prepare_reference(drive, settings)
    steer0 = initial_steer(drive, plant)
    mpc = AutowareMpc(settings, weights, steer0)
    node, wheelbase = settings.node, settings.wheelbase
    store = deque([0.0] * node.offset_average_num)  # steering_offset_storage_(num, 0.0)
    offset_mean = 0.0
    path = drive.references[0]
    knots_vx = planned_speed(drive, path.s).astype(np.float32)
    grid = np.empty((len(ref.ticks), 3))
    grid[0] = drive.d[0], drive.theta[0], steer0
    history = np.empty(len(ref.ticks) - 1)
    ctrl_cmd_prev = None
    steer_cmd_prev = steer0
    for j in range(len(history)):
        d, theta, steer = grid[j]
        v = float(ref.v_now[j])
        limit = node.offset_limit
        # m_current_steering.steering_tire_angle -= steering_offset_->getOffset()
        current_steering = steer + plant.steer_bias - min(max(offset_mean, -limit), limit)
        if ctrl_cmd_prev is None:  # !m_is_ctrl_cmd_prev_initialized
            ctrl_cmd_prev = current_steering
        lat_err = ref.lat_c[j] * d + ref.lat_e[j]
        x0 = np.array([lat_err, theta - ref.heading_now[j], current_steering])
        result = mpc.step(x0, ref.step(j), v)  # calculateMPC, resetPrevResult on failure
        ctrl_cmd = result.command
        # steering_offset_->updateOffset(twist, input steering)
        unbiased = steer + plant.steer_bias
        if abs(v) > node.offset_vel_threshold and abs(unbiased) < node.offset_steer_threshold:
            yaw_rate = v * math.tan(steer) / plant.wheelbase
            store.append(unbiased - math.atan2(yaw_rate * wheelbase, v))
            if len(store) > node.offset_average_num:
                store.popleft()
            offset_mean = sum(store) / len(store)
        ctrl_cmd += min(max(offset_mean, -limit), limit)
        # isStoppedState()
        stopped = False
        if abs(v) <= node.stop_ego_speed:
            converged = abs(ctrl_cmd_prev - current_steering) < node.converged_steer_rad
            if not (node.keep_steer_control_until_converged and not converged):
                nearest = int(
                    np.argmin(np.abs(path.s - float(np.interp(ref.ticks[j], drive.t, drive.s))))
                )
                min_vel, covered = knots_vx[nearest], 0.0
                for i in range(nearest + 1, len(path.s)):
                    min_vel = min(min_vel, knots_vx[i])
                    covered += path.s[i] - path.s[i - 1]
                    if covered > 1.0:
                        break
                stopped = abs(float(min_vel)) < node.stop_target_speed
        if stopped:
            mpc.input_buffer = [ctrl_cmd_prev] * len(mpc.input_buffer)
            mpc.prev = ctrl_cmd_prev  # m_raw_steer_cmd_prev
            out = ctrl_cmd_prev
        else:
            if not result.ok:
                ctrl_cmd = steer_cmd_prev  # getStopControlCommand
            ctrl_cmd_prev = ctrl_cmd
            out = ctrl_cmd
        steer_cmd_prev = out  # createCtrlCmdMsg
        history[j] = out
        command = delayed_command(history, j, plant, settings.ctrl_period, steer0)
        grid[j + 1] = plant_step(
            d, theta, steer, command, plant, settings.ctrl_period, float(ref.v_mid[j]),
            float(ref.heading_mid[j]),
        )  # fmt: skip
    return history, ref


@pytest.mark.slow
def test_the_loop_is_the_node_written_out_step_by_step(drive) -> None:
    plant = DelayLagPlant(steer_bias=BIAS)
    history, ref = node_run(drive, SETTINGS, PLANTED_AUTOWARE_WEIGHTS, plant)
    trace = reference_loop(drive, SETTINGS, PLANTED_AUTOWARE_WEIGHTS, plant)
    np.testing.assert_array_equal(trace.commands, history)
    # the stop: standing from t = 5 s to 10 s, the command held from the first stopped step
    standing = np.flatnonzero(ref.stoppable)
    assert ref.ticks[standing[0]] == pytest.approx(5.0, abs=0.1) and standing.size > 100
    held = trace.commands[standing]
    assert np.all(held == trace.commands[standing[0] - 1])
    # the offset: learnt on the straight at 8 m/s, the command carries it back
    off = dataclasses.replace(
        SETTINGS, node=dataclasses.replace(SETTINGS.node, offset_removal=False)
    )
    unremoved = reference_loop(drive, off, PLANTED_AUTOWARE_WEIGHTS, plant)
    assert np.abs(unremoved.commands - trace.commands).max() > 0.005


def test_without_a_stop_or_a_bias_the_node_logic_changes_nothing(drive) -> None:
    plain = dataclasses.replace(
        SETTINGS,
        node=dataclasses.replace(SETTINGS.node, offset_removal=False, stop_ego_speed=-1.0),
    )
    moving = dataclasses.replace(drive, v=drive.v + 1.0)  # never standing
    runs = [
        kernel_run(
            moving, kernel_inputs(moving, settings, DelayLagPlant()), PLANTED_AUTOWARE_WEIGHTS
        )
        for settings in (SETTINGS, plain)
    ]
    np.testing.assert_allclose(runs[0][1], runs[1][1], rtol=0, atol=1e-15)


def test_the_kernel_runs_the_node_logic_as_the_loop_with_exact_sensitivities(drive) -> None:
    plant = DelayLagPlant(steer_bias=BIAS)
    trace = reference_loop(drive, SETTINGS, PLANTED_AUTOWARE_WEIGHTS, plant)
    inputs = kernel_inputs(drive, SETTINGS, plant)
    _, steer, failure = kernel_run(drive, inputs, PLANTED_AUTOWARE_WEIGHTS)
    assert failure is None
    np.testing.assert_allclose(steer, np.interp(drive.t, trace.ticks, trace.grid[:, 2]), atol=1e-9)
    names = ["lat_error", "steering_input_squared_vel"]
    _, _, sens, _ = kernel_sensitivities(drive, inputs, PLANTED_AUTOWARE_WEIGHTS, names)
    for j, name in enumerate(names):
        h = 1e-5 * PLANTED_AUTOWARE_WEIGHTS[name]
        up = {**PLANTED_AUTOWARE_WEIGHTS, name: PLANTED_AUTOWARE_WEIGHTS[name] + h}
        down = {**PLANTED_AUTOWARE_WEIGHTS, name: PLANTED_AUTOWARE_WEIGHTS[name] - h}
        diff = (kernel_run(drive, inputs, up)[0] - kernel_run(drive, inputs, down)[0]) / (2 * h)
        scale = np.abs(diff).max(axis=0)
        np.testing.assert_allclose(sens[:, :3, j], diff, atol=1e-5 * scale.max())

"""What the node does around its MPC: the steering offset estimator and the stop logic.

``MpcLateralController::run`` (autoware.universe ``control/autoware_mpc_lateral_controller``,
b8ce82e, mpc_lateral_controller.cpp 278-342) wraps each ``calculateMPC``:

1. the measured steering loses the estimated offset (``steering_offset.cpp`` 32-56:
   the mean of the last ``average_num`` values of steering − atan2(ω L, v), taken while
   |v| > ``update_vel_threshold`` and |steering| < ``update_steer_threshold``, the store
   starting as zeros, clamped to ±``steering_offset_limit``);
2. the MPC runs on it; a failed solve resets prev/pprev to it;
3. the estimator takes this step's measurement and the command gets the new offset back;
4. in the stop state (``isStoppedState``, 433-472: |v| ≤ ``stop_state_entry_ego_speed``,
   the trajectory's lowest planned speed from the nearest point over the next metre below
   ``stop_state_entry_target_speed`` and, with ``keep_steer_control_until_converged``,
   the last command within ``converged_steer_rad`` of the steering) the node publishes its
   previous command again, and the delay buffer and the previous raw input become it;
5. otherwise a failed solve publishes the last published command, and the command
   becomes the previous one.

:func:`stoppable` is the weight-independent part of step 4 (speeds and the trajectory);
the convergence test runs in the loop. The trajectory never changes shape in
re-simulation (one path), so ``isTrajectoryShapeChanged`` is false and
``new_traj_duration_time`` / ``new_traj_end_dist`` have no effect here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .params import LateralControllerSettings

STOP_MARGIN_M = 1.0  # isStoppedState's distance_margin


@dataclass(frozen=True)
class NodeSettings:
    """The node's offset estimator and stop logic (the parameter file's keys; its defaults)."""

    offset_removal: bool = True  # steering_offset.enable_auto_steering_offset_removal
    offset_vel_threshold: float = 5.56
    offset_steer_threshold: float = 0.035
    offset_average_num: int = 1000
    offset_limit: float = 0.02
    stop_ego_speed: float = 0.001  # stop_state_entry_ego_speed
    stop_target_speed: float = 0.001  # stop_state_entry_target_speed
    converged_steer_rad: float = 0.1
    keep_steer_control_until_converged: bool = True

    @classmethod
    def from_params(cls, params: LateralControllerSettings) -> NodeSettings:
        offset = params.steering_offset
        return cls(
            offset_removal=offset.enable_auto_steering_offset_removal,
            offset_vel_threshold=offset.update_vel_threshold,
            offset_steer_threshold=offset.update_steer_threshold,
            offset_average_num=offset.average_num,
            offset_limit=offset.steering_offset_limit,
            stop_ego_speed=params.stop_state_entry_ego_speed,
            stop_target_speed=params.stop_state_entry_target_speed,
            converged_steer_rad=params.converged_steer_rad,
            keep_steer_control_until_converged=params.keep_steer_control_until_converged,
        )


class SteeringOffsetEstimator:
    """steering_offset.cpp: the running mean of steering − atan2(ω L, v), clamped."""

    def __init__(self, wheelbase: float, settings: NodeSettings) -> None:
        self.wheelbase = wheelbase
        self.settings = settings
        self.storage: deque[float] = deque([0.0] * settings.offset_average_num)
        self.value = 0.0

    def update(self, speed: float, yaw_rate: float, steering: float) -> None:
        """updateOffset: only while fast enough and steering nearly straight."""
        s = self.settings
        if not (abs(speed) > s.offset_vel_threshold and abs(steering) < s.offset_steer_threshold):
            return
        self.storage.append(steering - math.atan2(yaw_rate * self.wheelbase, speed))
        if len(self.storage) > s.offset_average_num:
            self.storage.popleft()
        self.value = sum(self.storage) / len(self.storage)  # std::accumulate, in order

    @property
    def offset(self) -> float:
        """getOffset: clamped to ±steering_offset_limit."""
        limit = self.settings.offset_limit
        return min(max(self.value, -limit), limit)


def stoppable(
    knots_s: np.ndarray,
    knots_vx: np.ndarray,
    s_ego: np.ndarray,
    v_ego: np.ndarray,
    settings: NodeSettings,
) -> np.ndarray:
    """isStoppedState before its convergence test, at each step.

    |v| ≤ stop_ego_speed and the lowest planned speed (float32, as in the message) from
    the trajectory point nearest the ego over the next metre below stop_target_speed.
    """
    vx = np.asarray(knots_vx, np.float32)
    nearest = np.clip(np.searchsorted(knots_s, s_ego), 1, len(knots_s) - 1)
    nearest -= (s_ego - knots_s[nearest - 1]) <= (knots_s[nearest] - s_ego)
    out = np.zeros(len(s_ego), dtype=bool)
    for j in np.flatnonzero(np.abs(v_ego) <= settings.stop_ego_speed):
        i = int(nearest[j])
        lowest, covered = vx[i], 0.0
        for k in range(i + 1, len(vx)):
            lowest = min(lowest, vx[k])
            covered += float(knots_s[k] - knots_s[k - 1])
            if covered > STOP_MARGIN_M:
                break
        out[j] = abs(float(lowest)) < settings.stop_target_speed
    return out


__all__ = ["STOP_MARGIN_M", "NodeSettings", "SteeringOffsetEstimator", "stoppable"]

"""Apollo's ``LatController`` in forward gear, ported straight from ``lat_controller.cc``.

This is the NumPy reference, the truth the compiled kernel is tested against; each method
is the C++ function of the same name (Apollo as kept in wheelos/apollo-lite @ 81df115):

- ``ComputeControlCommand``: the navigation-mode trajectory update, the trajectory moved to
  the centre of mass (``trajectory_transform_to_com_drive``), the forward model, then
  ``UpdateState``, ``UpdateMatrix`` (A with its 1/v terms, v ≥ ``minimum_speed_protection``,
  Tustin), ``UpdateMatrixCompound`` (preview), Q from ``matrix_q`` with the gain schedulers
  on Q(0,0) and Q(2,2), :func:`solve_lqr` as ``SolveLQRProblem`` iterates, feedback −K x and
  ``ComputeFeedForward`` in percent of the steering range, the lead-lag augment below the
  switch speed, the lateral-acceleration limit, the Butterworth filter, the ±100 % clamp,
  the steer lock at standstill and the steer-rate limit;
- ``ComputeLateralErrors``: the nearest trajectory point by position (the centre of mass
  where ``state_transform_to_com_drive``), the look-ahead stations blended over the switch
  speed window, ė = v sin θe, θ̇e = ω − κ_ref v_ref, the navigation-mode mean filters;
- ``VehicleStateProvider::Update`` for the state a step reads (:func:`vehicle_state`).

Not ported: reverse gear (refused), MRAC (``enable_steer_mrac_control``, refused: off in
the shipped conf), ``query_time_nearest_point_only`` (it reads the wall clock), the CSV log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ...errors import ConfigError
from .filters import DigitalFilter, LeadlagController, MeanFilter, lpf_coefficients
from .interpolation import Interpolation1D
from .settings import LqrSettings, control_conf_message, read_text_message, vehicle_params

GEAR_NEUTRAL, GEAR_DRIVE, GEAR_REVERSE, GEAR_NONE = 0, 1, 2, 6
COMPLETE_AUTO_DRIVE = 1
BASIC_STATE_SIZE = 4


def normalize_angle(angle: float) -> float:
    """``NormalizeAngle``: into [−π, π) with C's fmod."""
    a = math.fmod(angle + math.pi, 2.0 * math.pi)
    if a < 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def lerp(x0: float, t0: float, x1: float, t1: float, t: float) -> float:
    if abs(t1 - t0) <= 1.0e-10:
        return x0
    r = (t - t0) / (t1 - t0)
    return x0 + r * (x1 - x0)


def quaternion_to_heading(qw: float, qx: float, qy: float, qz: float) -> float:
    """``QuaternionToHeading``: the ZXY Euler yaw (0 pointing North) plus π/2."""
    yaw = math.atan2(2.0 * (qw * qz - qx * qy), 2.0 * (qw * qw + qy * qy) - 1.0)
    return normalize_angle(yaw + math.pi / 2)


def rotate(q: tuple[float, float, float, float], v: np.ndarray) -> np.ndarray:
    """Eigen's ``Quaternion(qw, qx, qy, qz).toRotationMatrix() * v`` (unit quaternion)."""
    w, x, y, z = q
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return r @ v


# -- the planning trajectory ---------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Trajectory:
    """An ``ADCTrajectory``'s points as arrays (``TrajectoryAnalyzer``'s copy of them)."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    relative_time: np.ndarray
    header_time: float = 0.0

    def __post_init__(self) -> None:
        if len(self.x) == 0:
            raise ConfigError("the planning trajectory has no trajectory point")

    def nearest_by_position(self, x: float, y: float) -> int:
        """``QueryNearestPointByPosition``: the first point of least squared distance."""
        dx = self.x - x
        dy = self.y - y
        return int(np.argmin(dx * dx + dy * dy))

    def nearest_by_relative_time(self, t: float, forward_only: bool = False) -> int:
        """``QueryNearestPointByRelativeTime``: lower_bound, then the nearer neighbour."""
        i = int(np.searchsorted(self.relative_time, t, side="left"))
        if i == 0:
            return 0
        if i == len(self.relative_time):
            return i - 1
        if forward_only:
            return i
        if self.relative_time[i] - t < t - self.relative_time[i - 1]:
            return i
        return i - 1

    def transform_to_com(self, rear_to_com: float) -> Trajectory:
        """``TrajectoryTransformToCOM``: each point moved lr along its heading."""
        return replace(
            self,
            x=rear_to_com * np.cos(self.theta) + self.x,
            y=rear_to_com * np.sin(self.theta) + self.y,
        )

    def moved(self, cos_t: float, sin_t: float, tx: float, ty: float, dtheta: float) -> Trajectory:
        """The navigation-mode position update: rotated by −Δθ and shifted (per point)."""
        x_new = cos_t * self.x - sin_t * self.y + tx
        y_new = sin_t * self.x + cos_t * self.y + ty
        theta = np.array([normalize_angle(float(th) - dtheta) for th in self.theta])
        return replace(self, x=x_new, y=y_new, theta=theta)


# -- the vehicle state ---------------------------------------------------------------------


@dataclass(frozen=True)
class VehicleState:
    """What ``VehicleStateProvider`` holds after ``Update`` and the step reads from it."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    heading: float = 0.0
    linear_velocity: float = 0.0
    angular_velocity: float = 0.0
    linear_acceleration: float = 0.0
    gear: int = GEAR_NONE
    driving_mode: int = 0
    steering_percentage: float = 0.0
    orientation: tuple[float, float, float, float] | None = None  # (qw, qx, qy, qz)

    def com_position(self, rear_to_com: float, transform_drive: bool) -> tuple[float, float]:
        """``ComputeCOMPosition``: lr along the body's forward (y) axis, rotated by the pose."""
        shift = rear_to_com if transform_drive and self.gear == GEAR_DRIVE else 0.0
        v = np.array([0.0, shift, 0.0])
        pos = np.array([self.x, self.y, self.z])
        com = rotate(self.orientation, v) + pos if self.orientation is not None else v + pos
        return float(com[0]), float(com[1])


def vehicle_state(
    localization: Any, chassis: Any, settings: LqrSettings, navigation_mode: bool = False
) -> VehicleState:
    """``VehicleStateProvider::Update`` of a fresh provider from the two messages."""
    values: dict[str, Any] = {}
    if not localization.HasField("pose"):
        raise ConfigError("the localization has no pose")
    if not navigation_mode:
        pose = localization.pose
        if pose.HasField("position"):
            values |= {"x": pose.position.x, "y": pose.position.y, "z": pose.position.z}
        q = pose.orientation
        if pose.HasField("orientation"):
            values["orientation"] = (q.qw, q.qx, q.qy, q.qz)
        if pose.HasField("heading"):
            values["heading"] = pose.heading
        else:
            values["heading"] = quaternion_to_heading(q.qw, q.qx, q.qy, q.qz)
        if settings.enable_map_reference_unify:
            rate, accel = "angular_velocity_vrf", "linear_acceleration_vrf"
        else:
            rate, accel = "angular_velocity", "linear_acceleration"
        for name in (rate, accel):
            if not pose.HasField(name):
                raise ConfigError(f"the localization's pose has no {name}")
        values["angular_velocity"] = getattr(pose, rate).z
        values["linear_acceleration"] = getattr(pose, accel).y
    values["gear"] = chassis.gear_location if chassis.HasField("gear_location") else GEAR_NONE
    if chassis.HasField("speed_mps"):
        values["linear_velocity"] = chassis.speed_mps
    if chassis.HasField("steering_percentage"):
        values["steering_percentage"] = chassis.steering_percentage
    values["driving_mode"] = chassis.driving_mode
    return VehicleState(**values)


def trajectory_of(planning: Any) -> Trajectory:
    """A ``TrajectoryAnalyzer``'s points from an ``ADCTrajectory``."""
    points = planning.trajectory_point

    def column(get: Any) -> np.ndarray:
        return np.array([get(p) for p in points], dtype=float)

    return Trajectory(
        x=column(lambda p: p.path_point.x),
        y=column(lambda p: p.path_point.y),
        z=column(lambda p: p.path_point.z),
        theta=column(lambda p: p.path_point.theta),
        kappa=column(lambda p: p.path_point.kappa),
        s=column(lambda p: p.path_point.s),
        v=column(lambda p: p.v),
        a=column(lambda p: p.a),
        relative_time=column(lambda p: p.relative_time),
        header_time=planning.header.timestamp_sec,
    )


# -- the LQR ---------------------------------------------------------------------------------


def solve_lqr(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, tolerance: float, max_iter: int
) -> tuple[np.ndarray, int]:
    """``SolveLQRProblem`` (M = 0): (K, iterations run).

    P starts at Q and iterates the Riccati difference equation while fewer than
    ``max_iter`` iterations ran and |max(P⁺ − P)| > ``tolerance`` (the source's signed
    ``maxCoeff``, then ``fabs``, kept as written); K = (R + BᵀPB)⁻¹ BᵀPA.
    """
    at, bt = a.T, b.T
    p = q.copy()
    iterations = 0
    diff = math.inf
    while iterations < max_iter and diff > tolerance:
        iterations += 1
        p_next = at @ p @ a - (at @ p @ b) @ np.linalg.inv(r + bt @ p @ b) @ (bt @ p @ a) + q
        diff = abs(float((p_next - p).max()))
        p = p_next
    return np.linalg.inv(r + bt @ p @ b) @ (bt @ p @ a), iterations


class LatController:
    """One ``LatController`` after ``Init`` (forward gear); :meth:`compute` is one step."""

    def __init__(self, settings: LqrSettings) -> None:
        if settings.enable_steer_mrac_control:
            raise ConfigError(
                "lat_controller_conf: enable_steer_mrac_control is set; the MRAC steering "
                "adaption is not ported (the shipped conf has it off)"
            )
        self.settings = settings
        s = settings
        self.ts = s.ts
        self.cf, self.cr = s.cf, s.cr
        self.mass, self.lf, self.lr, self.iz = s.mass, s.lf, s.lr, s.iz
        self.wheelbase = s.vehicle.wheel_base
        self.steer_ratio = s.vehicle.steer_ratio
        self.steer_single_direction_max_degree = s.vehicle.steer_single_direction_max_degree
        self.low_speed_bound = s.switch_speed
        self.low_speed_window = s.switch_speed_window
        self.size = BASIC_STATE_SIZE + s.preview_window
        self.matrix_a = np.zeros((4, 4))
        self.matrix_a[2, 3] = 1.0  # Init's θ̇e row; ComputeControlCommand never resets it
        self.matrix_a_coeff = np.zeros((self.size, self.size))
        self.matrix_b = np.zeros((4, 1))
        self.matrix_adc = np.zeros((self.size, self.size))
        self.matrix_bdc = np.zeros((self.size, 1))
        self.matrix_state = np.zeros((self.size, 1))
        self.matrix_k = np.zeros((1, self.size))
        self.matrix_r = np.eye(1)
        self.matrix_q = np.diag(np.asarray(s.matrix_q, dtype=float))
        self.matrix_q_updated = self.matrix_q.copy()
        self.digital_filter = DigitalFilter(*lpf_coefficients(s.ts, s.cutoff_freq))
        self.lateral_error_filter = MeanFilter(s.mean_filter_window_size)
        self.heading_error_filter = MeanFilter(s.mean_filter_window_size)
        self.lat_err_interpolation = Interpolation1D(s.lat_err_gain_scheduler)
        self.heading_err_interpolation = Interpolation1D(s.heading_err_gain_scheduler)
        self.leadlag = (
            LeadlagController(
                s.leadlag_alpha,
                s.leadlag_beta,
                s.leadlag_tau,
                s.leadlag_innerstate_saturation_level,
                s.ts,
            )
            if s.enable_reverse_leadlag_compensation
            else None
        )
        self.previous_lateral_acceleration = 0.0
        self.previous_heading_rate = 0.0
        self.previous_ref_heading_rate = 0.0
        self.previous_heading_acceleration = 0.0
        self.previous_ref_heading_acceleration = 0.0
        self.pre_steer_angle = 0.0
        self.current_trajectory_timestamp = -1.0
        self.init_vehicle = (0.0, 0.0, 0.0)
        self.iterations = 0  # of the last LQR solve

    def reset(self) -> None:
        """``Reset``: the state vector to zero (filters and history are kept, as there)."""
        self.matrix_state[:] = 0.0

    @property
    def percent_per_rad(self) -> float:
        return 180 / math.pi * self.steer_ratio / self.steer_single_direction_max_degree * 100

    def compute(
        self,
        state: VehicleState,
        trajectory: Trajectory,
        navigation_mode: bool = False,
        localization_pose: tuple[float, float, float] | None = None,
    ) -> dict[str, float]:
        """``ComputeControlCommand``: the ``simple_lat_debug`` fields and ``steering_target``.

        ``localization_pose`` (x, y, heading) is what navigation mode's position update
        reads from the localization message (the vehicle state skips it there).
        """
        s = self.settings
        if state.gear == GEAR_REVERSE:
            raise ConfigError("reverse gear: the port of Apollo's LQR is forward gear only")
        if navigation_mode and s.enable_navigation_mode_position_update:
            trajectory = self._navigation_update(trajectory, localization_pose or (0.0, 0.0, 0.0))
        drive = state.gear == GEAR_DRIVE
        if s.trajectory_transform_to_com_drive and drive and s.enable_look_ahead_back_control:
            trajectory = trajectory.transform_to_com(self.lr)
        self._forward_model()
        driving_orientation = state.heading  # UpdateDrivingOrientation, forward

        debug: dict[str, float] = {}
        self._update_state(state, trajectory, driving_orientation, navigation_mode, debug)
        self._update_matrix(state.linear_velocity)
        self._update_matrix_compound()
        v = state.linear_velocity
        self._solve(v)
        k, x = self.matrix_k, self.matrix_state
        conv = self.percent_per_rad
        steer_angle_feedback = (
            -(k @ x)[0, 0] * 180 / math.pi * self.steer_ratio
            / self.steer_single_direction_max_degree * 100
        )  # fmt: skip
        steer_angle_feedforward = self._feedforward(debug["curvature"], v)
        augment = 0.0
        low_speed = s.enable_feedback_augment_on_high_speed or abs(v) < self.low_speed_bound
        if self.leadlag is not None and low_speed:
            augment = (
                self.leadlag.control(-x[0, 0], self.ts) * 180 / math.pi * self.steer_ratio
                / self.steer_single_direction_max_degree * 100
            )  # fmt: skip
            if abs(v) > self.low_speed_bound - self.low_speed_window:
                augment = lerp(
                    augment,
                    self.low_speed_bound - self.low_speed_window,
                    0.0,
                    self.low_speed_bound,
                    abs(v),
                )
        steer_angle = steer_angle_feedback + steer_angle_feedforward + augment
        if s.set_steer_limit:
            ratio = s.max_lateral_acceleration * self.wheelbase / (v * v) if v != 0 else math.inf
            steer_limit = (
                math.atan(ratio) * self.steer_ratio * 180 / math.pi
                / self.steer_single_direction_max_degree * 100
            )  # fmt: skip
        else:
            steer_limit = 100.0
        if s.enable_maximum_steer_rate_limit:
            steer_diff_with_max_rate = (
                s.vehicle.max_steer_angle_rate * self.ts * 180 / math.pi
                / self.steer_single_direction_max_degree * 100
            )  # fmt: skip
        else:
            steer_diff_with_max_rate = 100.0
        steer_angle_limited = min(max(steer_angle, -steer_limit), steer_limit)
        steer_angle = self.digital_filter.filter(steer_angle_limited)
        steer_angle = min(max(steer_angle, -100.0), 100.0)
        if (
            abs(v) < s.lock_steer_speed
            and state.gear in (GEAR_DRIVE, GEAR_REVERSE)
            and state.driving_mode == COMPLETE_AUTO_DRIVE
        ):
            steer_angle = self.pre_steer_angle
        steering_target = min(
            max(steer_angle, self.pre_steer_angle - steer_diff_with_max_rate),
            self.pre_steer_angle + steer_diff_with_max_rate,
        )
        self.pre_steer_angle = steering_target
        contributions = [-k[0, i] * x[i, 0] * conv for i in range(4)]
        debug |= {
            "steer_angle_limited": steer_angle_limited,
            "heading": driving_orientation,
            "steer_angle": steer_angle,
            "steer_angle_feedforward": steer_angle_feedforward,
            "steer_angle_lateral_contribution": contributions[0],
            "steer_angle_lateral_rate_contribution": contributions[1],
            "steer_angle_heading_contribution": contributions[2],
            "steer_angle_heading_rate_contribution": contributions[3],
            "steer_angle_feedback": steer_angle_feedback,
            "steer_angle_feedback_augment": augment,
            "steering_position": state.steering_percentage,
            "ref_speed": v,
            "steering_target": steering_target,
        }
        return debug

    def _forward_model(self) -> None:
        """The forward-gear A, its 1/v coefficients and B, as ``ComputeControlCommand``
        rebuilds them each step."""
        cf, cr, lf, lr, m, iz = self.cf, self.cr, self.lf, self.lr, self.mass, self.iz
        self.matrix_a[0, 1] = 1.0
        self.matrix_a_coeff[0, 2] = 0.0
        self.matrix_a[1, 2] = (cf + cr) / m
        self.matrix_a[3, 2] = (lf * cf - lr * cr) / iz
        self.matrix_a_coeff[1, 1] = -(cf + cr) / m
        self.matrix_a_coeff[1, 3] = (lr * cr - lf * cf) / m
        self.matrix_a_coeff[3, 1] = (lr * cr - lf * cf) / iz
        self.matrix_a_coeff[3, 3] = -1.0 * (lf * lf * cf + lr * lr * cr) / iz
        self.matrix_b[1, 0] = cf / m
        self.matrix_b[3, 0] = lf * cf / iz
        self.matrix_bd = self.matrix_b * self.ts

    def _solve(self, v: float) -> None:
        """Q from ``matrix_q``, the schedulers on Q(0,0), Q(2,2), and the LQR gain K."""
        s = self.settings
        self.matrix_q = np.diag(np.asarray(s.matrix_q, dtype=float))
        if s.enable_gain_scheduler:
            self.matrix_q_updated[0, 0] = self.matrix_q[0, 0] * (
                self.lat_err_interpolation.interpolate(abs(v))
            )
            self.matrix_q_updated[2, 2] = self.matrix_q[2, 2] * (
                self.heading_err_interpolation.interpolate(abs(v))
            )
            q = self.matrix_q_updated
        else:
            q = self.matrix_q
        self.matrix_k, self.iterations = solve_lqr(
            self.matrix_adc, self.matrix_bdc, q, self.matrix_r, s.eps, s.max_iteration
        )

    def gain(self, v: float) -> np.ndarray:
        """K at speed v: a pure function of v (A's 1/v terms, the schedulers' |v|)."""
        self._forward_model()
        self._update_matrix(v)
        self._update_matrix_compound()
        self._solve(v)
        return self.matrix_k.copy()

    def _navigation_update(
        self, trajectory: Trajectory, pose: tuple[float, float, float]
    ) -> Trajectory:
        x, y, heading = pose
        if trajectory.header_time - self.current_trajectory_timestamp > 1.0e-6:
            self.init_vehicle = pose
            self.current_trajectory_timestamp = trajectory.header_time
            return trajectory
        x0, y0, h0 = self.init_vehicle
        x_diff_map, y_diff_map, theta_diff = x - x0, y - y0, heading - h0
        cos_map_veh, sin_map_veh = math.cos(h0), math.sin(h0)
        x_diff_veh = cos_map_veh * x_diff_map + sin_map_veh * y_diff_map
        y_diff_veh = -sin_map_veh * x_diff_map + cos_map_veh * y_diff_map
        cos_t, sin_t = math.cos(-theta_diff), math.sin(-theta_diff)
        tx = -(cos_t * x_diff_veh - sin_t * y_diff_veh)
        ty = -(sin_t * x_diff_veh + cos_t * y_diff_veh)
        return trajectory.moved(cos_t, sin_t, tx, ty, theta_diff)

    def _update_state(
        self,
        state: VehicleState,
        trajectory: Trajectory,
        driving_orientation: float,
        navigation_mode: bool,
        debug: dict[str, float],
    ) -> None:
        """``UpdateState``: the errors at the centre of mass, then the state vector."""
        if navigation_mode:
            x, y = 0.0, 0.0
        else:
            x, y = state.com_position(self.lr, self.settings.state_transform_to_com_drive)
        self.compute_lateral_errors(
            x,
            y,
            driving_orientation,
            state.linear_velocity,
            state.angular_velocity,
            state.linear_acceleration,
            trajectory,
            debug,
        )
        if self.settings.enable_look_ahead_back_control:
            self.matrix_state[0, 0] = debug["lateral_error_feedback"]
            self.matrix_state[2, 0] = debug["heading_error_feedback"]
        else:
            self.matrix_state[0, 0] = debug["lateral_error"]
            self.matrix_state[2, 0] = debug["heading_error"]
        self.matrix_state[1, 0] = debug["lateral_error_rate"]
        self.matrix_state[3, 0] = debug["heading_error_rate"]
        forward = self.settings.query_forward_time_point_only
        for i in range(self.settings.preview_window):
            preview = trajectory.nearest_by_relative_time(self.ts * (i + 1), forward)
            px, py = float(trajectory.x[preview]), float(trajectory.y[preview])
            matched = trajectory.nearest_by_position(px, py)
            dx = px - float(trajectory.x[matched])
            dy = py - float(trajectory.y[matched])
            theta = float(trajectory.theta[matched])
            self.matrix_state[BASIC_STATE_SIZE + i, 0] = math.cos(theta) * dy - math.sin(theta) * dx

    def compute_lateral_errors(
        self,
        x: float,
        y: float,
        theta: float,
        linear_v: float,
        angular_v: float,
        linear_a: float,
        trajectory: Trajectory,
        debug: dict[str, float],
    ) -> None:
        """``ComputeLateralErrors`` (forward gear): fills ``debug`` with the errors."""
        s = self.settings
        i = trajectory.nearest_by_position(x, y)
        tx, ty = float(trajectory.x[i]), float(trajectory.y[i])
        ttheta, tkappa = float(trajectory.theta[i]), float(trajectory.kappa[i])
        dx, dy = x - tx, y - ty
        lateral_error = math.cos(ttheta) * dy - math.sin(ttheta) * dx
        if s.enable_navigation_mode_error_filter:
            lateral_error = self.lateral_error_filter.update(lateral_error)
        heading_error = normalize_angle(theta - ttheta)
        if s.enable_navigation_mode_error_filter:
            heading_error = self.heading_error_filter.update(heading_error)
        speed = abs(linear_v)
        if speed >= self.low_speed_bound:
            lookahead_station = s.lookahead_station_high_speed
        elif speed < self.low_speed_bound - self.low_speed_window:
            lookahead_station = s.lookahead_station
        else:
            lookahead_station = lerp(
                s.lookahead_station,
                self.low_speed_bound - self.low_speed_window,
                s.lookahead_station_high_speed,
                self.low_speed_bound,
                speed,
            )
        ahead = trajectory.nearest_by_relative_time(
            float(trajectory.relative_time[i])
            + lookahead_station / (max(speed, 0.1) * math.cos(heading_error)),
            s.query_forward_time_point_only,
        )
        heading_error_feedback = normalize_angle(
            heading_error + ttheta - float(trajectory.theta[ahead])
        )
        lateral_error_feedback = lateral_error + lookahead_station * math.sin(heading_error)
        lateral_error_dot = linear_v * math.sin(heading_error)
        lateral_error_dot_dot = linear_a * math.sin(heading_error)
        heading_rate = angular_v
        ref_heading_rate = tkappa * float(trajectory.v[i])
        heading_acceleration = (heading_rate - self.previous_heading_rate) / self.ts
        ref_heading_acceleration = (ref_heading_rate - self.previous_ref_heading_rate) / self.ts
        heading_jerk = (heading_acceleration - self.previous_heading_acceleration) / self.ts
        ref_heading_jerk = (
            ref_heading_acceleration - self.previous_ref_heading_acceleration
        ) / self.ts
        debug |= {
            "lateral_error": lateral_error,
            "ref_heading": ttheta,
            "heading_error": heading_error,
            "heading_error_feedback": heading_error_feedback,
            "lateral_error_feedback": lateral_error_feedback,
            "lateral_error_rate": lateral_error_dot,
            "lateral_acceleration": lateral_error_dot_dot,
            "lateral_jerk": (lateral_error_dot_dot - self.previous_lateral_acceleration) / self.ts,
            "heading_rate": heading_rate,
            "ref_heading_rate": ref_heading_rate,
            "heading_error_rate": heading_rate - ref_heading_rate,
            "heading_acceleration": heading_acceleration,
            "ref_heading_acceleration": ref_heading_acceleration,
            "heading_error_acceleration": heading_acceleration - ref_heading_acceleration,
            "heading_jerk": heading_jerk,
            "ref_heading_jerk": ref_heading_jerk,
            "heading_error_jerk": heading_jerk - ref_heading_jerk,
            "curvature": tkappa,
        }
        self.previous_lateral_acceleration = lateral_error_dot_dot
        self.previous_heading_rate = heading_rate
        self.previous_ref_heading_rate = ref_heading_rate
        self.previous_heading_acceleration = heading_acceleration
        self.previous_ref_heading_acceleration = ref_heading_acceleration

    def _update_matrix(self, linear_velocity: float) -> None:
        """``UpdateMatrix``, forward: A's 1/v terms, then Tustin."""
        v = max(linear_velocity, self.settings.minimum_speed_protection)
        a, c = self.matrix_a, self.matrix_a_coeff
        a[0, 2] = 0.0
        a[1, 1] = c[1, 1] / v
        a[1, 3] = c[1, 3] / v
        a[3, 1] = c[3, 1] / v
        a[3, 3] = c[3, 3] / v
        eye = np.eye(4)
        self.matrix_ad = np.linalg.inv(eye - self.ts * 0.5 * a) @ (eye + self.ts * 0.5 * a)

    def _update_matrix_compound(self) -> None:
        self.matrix_adc[:4, :4] = self.matrix_ad
        self.matrix_bdc[:4, :] = self.matrix_bd
        if self.settings.preview_window > 0:
            self.matrix_bdc[-1, 0] = 1
            for i in range(self.settings.preview_window - 1):
                self.matrix_adc[BASIC_STATE_SIZE + i, BASIC_STATE_SIZE + 1 + i] = 1

    def _feedforward(self, ref_curvature: float, v: float) -> float:
        """``ComputeFeedForward``, forward gear: in percent of the steering range."""
        lf, lr, m, cf, cr, wb = self.lf, self.lr, self.mass, self.cf, self.cr, self.wheelbase
        kv = lr * m / 2 / cf / wb - lf * m / 2 / cr / wb
        return (
            (
                wb * ref_curvature
                + kv * v * v * ref_curvature
                - self.matrix_k[0, 2]
                * (lr * ref_curvature - lf * m * v * v * ref_curvature / 2 / cr / wb)
            )
            * 180 / math.pi * self.steer_ratio / self.steer_single_direction_max_degree * 100
        )  # fmt: skip


# -- one step as Apollo's golden tests run it ------------------------------------------------


def _message(value: Any, module: str, name: str) -> Any:
    if not isinstance(value, str) and not hasattr(value, "__fspath__"):
        return value
    import importlib

    package = "lattune_core.io.apollo.proto.modules.common_msgs."
    return read_text_message(value, getattr(importlib.import_module(package + module), name))


def control_step(
    conf: Any,
    vehicle: Any,
    localization: Any,
    chassis: Any,
    planning: Any,
    navigation_mode: bool = False,
) -> dict[str, float]:
    """One step of a freshly reset ``LatController``, as Apollo's golden tests run it.

    Each argument is a parsed message (``ControlConf``, ``VehicleConfig``,
    ``LocalizationEstimate``, ``Chassis``, ``ADCTrajectory``) or the path of its ``.pb.txt``;
    ``vehicle`` may also be a :class:`~.settings.VehicleParams`. The trajectory is first
    cleaned as ``ControlComponent::CheckInput`` does (points slower than
    ``minimum_speed_resolution`` and gentler than ``max_acceleration_when_stopped`` get
    v = a = 0). Returns the ``simple_lat_debug`` fields by their proto names and the
    command's ``steering_target`` (percent).
    """
    conf = control_conf_message(conf)
    settings = LqrSettings.from_message(conf, vehicle_params(vehicle))
    localization = _message(
        localization, "localization_msgs.localization_pb2", "LocalizationEstimate"
    )
    chassis = _message(chassis, "chassis_msgs.chassis_pb2", "Chassis")
    planning = _message(planning, "planning_msgs.planning_pb2", "ADCTrajectory")
    state = vehicle_state(localization, chassis, settings, navigation_mode)
    trajectory = trajectory_of(planning)
    stopped = (np.abs(trajectory.v) < conf.minimum_speed_resolution) & (
        np.abs(trajectory.a) < conf.max_acceleration_when_stopped
    )
    trajectory = replace(
        trajectory, v=np.where(stopped, 0.0, trajectory.v), a=np.where(stopped, 0.0, trajectory.a)
    )
    controller = LatController(settings)
    controller.reset()
    pose = localization.pose
    heading = (
        pose.heading
        if pose.HasField("heading")
        else quaternion_to_heading(
            pose.orientation.qw, pose.orientation.qx, pose.orientation.qy, pose.orientation.qz
        )
    )
    return controller.compute(
        state, trajectory, navigation_mode, (pose.position.x, pose.position.y, heading)
    )

"""Autoware's lateral MPC (autoware_mpc_lateral_controller, kinematics model) in closed loop.

This is the NumPy reference: each controller step is written straight from
autoware.universe ``control/autoware_mpc_lateral_controller/src/mpc.cpp`` (commit b8ce82e,
2025-03) and is the truth the compiled kernel (:mod:`.kernels`) is tested against.

Faithful to ``mpc.cpp`` (function names in brackets):

- state [lat_err, yaw_err, steer], the model linearised about δ_r = atan(L κ) (clamped to
  the steering limit), speed floored at 1e-4, the steering first-order lag
  ``vehicle_model_steer_tau``, Tustin discretisation of A, B and the W term
  (``KinematicsBicycleModel::calculateDiscreteMatrix``);
- horizon N = ``mpc_prediction_horizon`` at DT = max(``mpc_prediction_dt``, the time to
  cover ``mpc_min_prediction_length`` over N − 1 steps) (``getPredictionDeltaTime``), the
  reference resampled by time from ``input_delay`` ahead (``resampleMPCTrajectoryByTime``);
- the cost of ``generateMPCMatrix``: Q = diag(lat_error, heading_error + v²
  heading_error_squared_vel), R = steering_input + v² steering_input_squared_vel with the
  reference speed of each step, the terminal weights replacing Q at step N − 1 (the v² term
  still added), lateral jerk v² lat_jerk / DT² on consecutive inputs, the low-curvature
  weight set where |κ| < ``mpc_low_curvature_thresh_curvature``, feed-forward
  atan(L κ_smooth) zeroed below ``mpc_zero_ff_steer_deg``; steer rate and steer
  acceleration with their ``ctrl_period`` first-step terms (``addSteerWeightR``,
  ``addSteerWeightF``), added to R1 and so, as in mpc.cpp, also multiplied into the
  feed-forward term of f; ``addSteerWeightF``'s steer-rate term −steer_rate/DT² without the
  previous input is kept as written, and steer rate and acceleration take the nominal
  weights only, as there (so ``low_curvature_steer_rate`` and ``low_curvature_steer_acc``
  have no effect, as in Autoware);
- delay compensation: the state pushed through the buffer of the last
  std::round(input_delay / ctrl_period) commands at ``ctrl_period``
  (``updateStateForDelayCompensation``; half away from zero, so 0.075 s is 3 periods of
  0.03 s), ``input_delay`` rounded to that many periods as the node does; the buffer
  starts at zeros (``std::deque<double>(delay_step, 0.0)``);
- ``qp_solver_type`` ``unconstraint_fast`` (u = −H⁻¹f, refused when |det H| < 1e-9 as
  ``QPSolverEigenLeastSquareLLT``) and ``osqp`` (the `osqp` package; steering limit and the
  steering-rate limits of ``calcSteerRateLimitOnTrajectory``, the first row against the
  previous raw input over ``ctrl_period``; tolerances 1e-4 with polishing, which is how we
  read Autoware's ``OSQPInterface`` defaults, not checked against its source); before
  either, the matrices' NaN/Inf check of ``MPC::isValid`` (a failed step if it fails);
- the output clamped to the steering limit, then the 2nd-order Butterworth low-pass at
  ``steering_lpf_cutoff_hz`` sampled at ``ctrl_period`` (``Butterworth2dFilter``, at rest
  at zero to start); the filtered command is cast to float32 (``ctrl_cmd``'s
  ``steering_tire_angle``) and that is what the actuator gets and the delay buffer keeps,
  the raw first input goes into prev/pprev; a failed solve
  holds the previous command and resets prev/pprev to the measured steering
  (``resetPrevResult``), as the node does.

Different from Autoware (re-simulation along a lattune :class:`~lattune_core.drive.DriveLog`):

- the reference trajectory is the node's (:mod:`.trajectory`): the drive's
  :class:`~lattune_core.reference.ReferencePath` as the trajectory the node receives,
  re-prepared at every step as
  ``setReferenceTrajectory`` and ``applyVelocityDynamicsFilter`` do (resampled every
  ``traj_resample_dist`` from the ego, the optional moving-average path filter, yaw from
  x, y, the three-point curvatures ``k`` and ``smooth_k``, the planned speed filtered from
  the ego's, the 0.1 m/s floor of the time, vx = 0 at the last point), with the speed
  the car had at each point standing in for the planned speed (a drive does not record
  the trajectory's);
- the node's steering offset estimator and stop / keep-steering logic run as
  ``MpcLateralController::run`` runs them (:mod:`.node`), the trajectory's shape
  never changing; the controller starts engaged at the first sample, prev/pprev at the
  measured steering as ``resetPrevResult`` leaves them before engagement;
- apart from the command's float32 cast, double precision (the measured steering of the
  node's ``SteeringReport`` is a float32 too; here it is the plant's double);
- ``use_steer_prediction`` is not modelled (false in the defaults): the measured steering
  is the plant's;
- forward driving only (mpc.cpp's sign_vx is +1); a car that reaches its path's end is
  refused (the node would have no trajectory ahead).

The plant (:class:`DelayLagPlant`): steering with a dead time and a first-order lag
(optionally rate-limited) driving a kinematic bicycle at the rear axle,
ḋ = v sin(θ − θ_r(s)), θ̇ = v tan(δ)/L, with s and v replayed from the recording; a
dead time that is not a whole number of control periods interpolates linearly between the
two commands around it. Each control period is one step: the lag exactly, d and θ with the
midpoint rule. The run returns d, θ, κ = tan(δ)/L and δ at the recorded sample times,
interpolated linearly on the control grid.
"""

from __future__ import annotations

import contextlib
import io
import math
import threading
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...drive import DriveLog
from ...errors import ConfigError, LattuneWarning
from ...extras import install_hint
from .filtering import MIN_SPEED, TrajectoryFilteringParam
from .node import NodeSettings, SteeringOffsetEstimator, stoppable
from .params import LateralControllerSettings

CTRL_PERIOD = 0.03  # s, the trajectory follower's ctrl_period in autoware_launch
WHEELBASE = 2.79  # m, Autoware's sample vehicle
MAX_STEER = 0.70  # rad, its max_steer_angle
# The sample vehicle's steering actuator as Autoware's simple_planning_simulator runs it
# (autoware_launch's sample_vehicle_description/config/simulator_model.param.yaml):
DEAD_TIME = 0.24  # s, steer_time_delay (the MPC's input_delay in its defaults too)
STEER_TAU = 0.27  # s, steer_time_constant (the MPC's vehicle_model_steer_tau)
STEER_RATE_LIM = 5.0  # rad/s, steer_rate_lim


@dataclass(frozen=True)
class WeightParameter:
    """One tunable weight: its lattune name, the parameter-file key, default and bounds."""

    name: str
    key: str
    default: float
    lower: float
    upper: float


_NOMINAL = (
    "lat_error",
    "heading_error",
    "heading_error_squared_vel",
    "steering_input",
    "steering_input_squared_vel",
    "lat_jerk",
    "steer_rate",
    "steer_acc",
)
# The defaults of lateral_controller_defaults.param.yaml (a test compares them to the file).
_DEFAULTS = {
    "lat_error": 1.0,
    "heading_error": 0.0,
    "heading_error_squared_vel": 0.3,
    "steering_input": 1.0,
    "steering_input_squared_vel": 0.25,
    "lat_jerk": 0.1,
    "steer_rate": 0.0,
    "steer_acc": 1e-6,
    "low_curvature_lat_error": 0.1,
    "low_curvature_heading_error": 0.0,
    "low_curvature_heading_error_squared_vel": 0.3,
    "low_curvature_steering_input": 1.0,
    "low_curvature_steering_input_squared_vel": 0.25,
    "low_curvature_lat_jerk": 0.0,
    "low_curvature_steer_rate": 0.0,
    "low_curvature_steer_acc": 1e-6,
    "terminal_lat_error": 1.0,
    "terminal_heading_error": 0.1,
}
# Upper bounds of the weights whose default is 0 (their lower bound is 0): the scale of
# the weight they sit beside (lat_error 1, steering_input 1) times 10.
_ZERO_DEFAULT_UPPER = {"heading_error": 10.0, "steer_rate": 1.0, "lat_jerk": 10.0}


def _key(name: str) -> str:
    if name.startswith("low_curvature_"):
        return f"mpc_low_curvature_weight_{name.removeprefix('low_curvature_')}"
    return f"mpc_weight_{name}"


def _bounds(name: str, default: float) -> tuple[float, float]:
    """Three decades either side of the default; [0, upper] for a weight that defaults to 0."""
    if default == 0.0:
        return 0.0, _ZERO_DEFAULT_UPPER[name.removeprefix("low_curvature_")]
    return default * 1e-3, default * 1e3


PARAMETERS: tuple[WeightParameter, ...] = tuple(
    WeightParameter(name, _key(name), default, *_bounds(name, default))
    for name, default in _DEFAULTS.items()
)
PARAMETER_NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
DEFAULT_FREE: tuple[str, ...] = (
    "lat_error",
    "heading_error",
    "heading_error_squared_vel",
    "steering_input_squared_vel",
    "lat_jerk",
)
DEFAULT_HELD: tuple[str, ...] = ("steering_input",)


def weights_from_params(params: LateralControllerSettings) -> dict[str, float]:
    """Every weight's value in a parameter file (the start of a tuning)."""
    return {p.name: float(getattr(params, p.key)) for p in PARAMETERS}


def weight_vector(weights: Mapping[str, float]) -> np.ndarray:
    """The weights in :data:`PARAMETER_NAMES` order; unknown names are refused."""
    unknown = set(weights) - set(PARAMETER_NAMES)
    if unknown:
        raise ConfigError(f"not a weight of autoware_mpc: {', '.join(sorted(unknown))}")
    missing = set(PARAMETER_NAMES) - set(weights)
    if missing:
        raise ConfigError(f"autoware_mpc needs every weight; missing {', '.join(sorted(missing))}")
    return np.array([float(weights[name]) for name in PARAMETER_NAMES])


# The node's enable flags whose feature lattune does not re-simulate: refused when on.
UNMODELLED_FLAGS = {
    "use_steer_prediction": (
        "the node's MPC would read its steering predictor (a first-order model of the "
        "commands), not the measured steering; lattune does not model the predictor"
    ),
    "extend_trajectory_for_end_yaw_control": (
        "the node would extend the trajectory 10 m along its last yaw; lattune does not"
    ),
}


class IgnoredKeyWarning(LattuneWarning):
    """A parameter that moves the node's command but not lattune's re-simulation."""


# Declared keys that move the node's command and that the re-simulation leaves out, with
# when they matter and why; each is warned about once by name (docs/autoware_mpc.md lists
# every key the re-simulation ignores, these and those without effect on the command).
IGNORED_KEYS: dict[str, tuple[Any, str]] = {
    "new_traj_duration_time": (
        lambda p: p.keep_steer_control_until_converged,
        "with new_traj_end_dist, the node keeps steering at a stop for this long after the "
        "trajectory's end moved; the re-simulated trajectory is one path, its end never moves",
    ),
}
_warned: set[str] = set()
_warned_lock = threading.Lock()


def warn_ignored(params: LateralControllerSettings) -> None:
    """One :class:`IgnoredKeyWarning` per key of :data:`IGNORED_KEYS` that matters in ``params``."""
    for key, (matters, why) in IGNORED_KEYS.items():
        if not matters(params):
            continue
        with _warned_lock:
            if key in _warned:
                continue
            _warned.add(key)
        warnings.warn(f"{key}: ignored in re-simulation ({why})", IgnoredKeyWarning, stacklevel=3)


@dataclass(frozen=True)
class MpcSettings:
    """The controller's fixed settings: the parameter file's plus the vehicle's and the period."""

    horizon: int = 50
    prediction_dt: float = 0.1
    zero_ff_steer_deg: float = 0.5
    input_delay: float = 0.24
    min_prediction_length: float = 5.0
    steer_tau: float = 0.27
    low_curvature_thresh_curvature: float = 0.0
    steer_rate_lim_by_curvature: tuple[tuple[float, float], ...] = (
        (0.001, math.radians(40.0)),
        (0.002, math.radians(50.0)),
        (0.01, math.radians(60.0)),
    )
    steer_rate_lim_by_velocity: tuple[tuple[float, float], ...] = (
        (10.0, math.radians(60.0)),
        (15.0, math.radians(50.0)),
        (20.0, math.radians(40.0)),
    )
    steering_lpf_cutoff_hz: float = 3.0
    qp_solver_type: str = "osqp"
    wheelbase: float = WHEELBASE
    steer_lim: float = MAX_STEER
    ctrl_period: float = CTRL_PERIOD
    trajectory: TrajectoryFilteringParam = field(default_factory=TrajectoryFilteringParam)
    node: NodeSettings = field(default_factory=NodeSettings)
    # The node sends the command as a float32; False keeps it double, which only tests of
    # derivatives against finite differences want (the cast is a step of ~1e-8 rad).
    float32_command: bool = True
    # OSQPInterface's eps_abs and eps_rel. At 1e-4 OSQP can stop with the first input
    # 1e-3 to 1e-2 rad from the QP's optimum (where its polish fails or is skipped), which
    # the fast backend's active-set solve finds exactly; 1e-7 runs OSQP to that optimum, to
    # check the two against (1e-9 can run out of OSQPInterface's 4000 iterations).
    osqp_eps: float = 1.0e-4

    def __post_init__(self) -> None:
        if self.qp_solver_type not in ("unconstraint_fast", "osqp"):
            raise ConfigError(
                f"qp_solver_type {self.qp_solver_type!r}: choose unconstraint_fast or osqp"
            )
        if self.horizon < 3:
            raise ConfigError(f"mpc_prediction_horizon {self.horizon}: at least 3")

    @classmethod
    def from_params(
        cls,
        params: LateralControllerSettings,
        *,
        wheelbase: float = WHEELBASE,
        steer_lim: float = MAX_STEER,
        ctrl_period: float = CTRL_PERIOD,
    ) -> MpcSettings:
        """The settings the node builds from its parameter file (MpcLateralController's ctor)."""
        if params.vehicle_model_type != "kinematics":
            raise ConfigError(
                f"vehicle_model_type {params.vehicle_model_type!r}: lattune re-simulates "
                "the 'kinematics' model only"
            )
        for key, why in UNMODELLED_FLAGS.items():
            if getattr(params, key):
                raise ConfigError(f"{key}: true: {why}; set it false to re-simulate")
        warn_ignored(params)
        curvature = params.curvature_list_for_steer_rate_lim
        velocity = params.velocity_list_for_steer_rate_lim
        by_curvature = params.steer_rate_lim_dps_list_by_curvature
        by_velocity = params.steer_rate_lim_dps_list_by_velocity
        if len(curvature) != len(by_curvature) or len(velocity) != len(by_velocity):
            raise ConfigError("each steer_rate_lim_dps_list_* needs as many entries as its list")
        delay_step = round_half_away(params.input_delay / ctrl_period)
        return cls(
            horizon=params.mpc_prediction_horizon,
            prediction_dt=params.mpc_prediction_dt,
            zero_ff_steer_deg=params.mpc_zero_ff_steer_deg,
            input_delay=delay_step * ctrl_period,
            min_prediction_length=params.mpc_min_prediction_length,
            steer_tau=params.vehicle_model_steer_tau,
            low_curvature_thresh_curvature=params.mpc_low_curvature_thresh_curvature,
            steer_rate_lim_by_curvature=tuple(
                (k, math.radians(r)) for k, r in zip(curvature, by_curvature, strict=True)
            ),
            steer_rate_lim_by_velocity=tuple(
                (v, math.radians(r)) for v, r in zip(velocity, by_velocity, strict=True)
            ),
            steering_lpf_cutoff_hz=params.steering_lpf_cutoff_hz,
            qp_solver_type=params.qp_solver_type,
            wheelbase=wheelbase,
            steer_lim=steer_lim,
            ctrl_period=ctrl_period,
            trajectory=TrajectoryFilteringParam(
                traj_resample_dist=params.traj_resample_dist,
                enable_path_smoothing=params.enable_path_smoothing,
                path_filter_moving_ave_num=params.path_filter_moving_ave_num,
                curvature_smoothing_num_traj=params.curvature_smoothing_num_traj,
                curvature_smoothing_num_ref_steer=params.curvature_smoothing_num_ref_steer,
                acceleration_limit=params.mpc_acceleration_limit,
                velocity_time_constant=params.mpc_velocity_time_constant,
            ),
            node=NodeSettings.from_params(params),
        )

    @property
    def delay_steps(self) -> int:
        """Length of the command buffer for delay compensation (m_input_buffer)."""
        return round_half_away(self.input_delay / self.ctrl_period)


def round_half_away(x: float) -> int:
    """C++'s std::round: to the nearest integer, halves away from zero (Python's round
    takes halves to even: 2.5 → 2, where std::round gives 3)."""
    whole = math.floor(abs(x))
    return int(math.copysign(whole + (abs(x) - whole >= 0.5), x))


@dataclass(frozen=True)
class DelayLagPlant:
    """The steering actuator and the car: dead time, first-order lag, bicycle at the rear axle."""

    dead_time: float = DEAD_TIME
    tau: float = STEER_TAU
    wheelbase: float = WHEELBASE
    max_steer: float = MAX_STEER
    rate_limit: float | None = None  # rad/s; None: not limited
    steer_bias: float = 0.0  # rad, the steering report's offset from the wheels' angle

    def __post_init__(self) -> None:
        if self.dead_time < 0.0 or self.tau <= 0.0 or self.wheelbase <= 0.0:
            raise ConfigError("delay_lag plant: dead time ≥ 0, τ > 0 and wheelbase > 0")


# -- the control ticks and the recorded motion at them -----------------------------------


def _motion(drive: DriveLog, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Recorded arc length and speed at times ``tau``, going on at the last speed past the end."""
    t, s, v = drive.t, drive.s, drive.v
    s_at = np.interp(tau, t, s) + np.where(tau > t[-1], (tau - t[-1]) * v[-1], 0.0)
    return s_at, np.interp(tau, t, v)


def control_times(drive: DriveLog, ctrl_period: float) -> np.ndarray:
    """The control ticks from the first sample, one past the last so every sample is covered."""
    n = math.floor((drive.t[-1] - drive.t[0]) / ctrl_period + 1e-9) + 2
    return drive.t[0] + ctrl_period * np.arange(n)


@dataclass(frozen=True, eq=False)
class PreparedReference:
    """What every control step reads from the trajectory; weight-independent, one row a step.

    ``ticks`` has one more entry than the rows: the plant's state after the last step. The
    MPC's lateral error is ``lat_c · d + lat_e`` (d the plant's offset from the drive's
    path), its heading error θ − ``heading_now``.
    """

    ticks: np.ndarray  # (M,) control times
    dt: np.ndarray  # (M-1,) prediction_dt of getPredictionDeltaTime
    vx: np.ndarray  # (M-1, N) reference speed of each horizon step
    k: np.ndarray  # (M-1, N) curvature of each step
    smooth_k: np.ndarray  # (M-1, N) the feed-forward's curvature
    delay_v: np.ndarray  # (M-1, delay_steps) speed at each buffered command
    delay_k: np.ndarray  # (M-1, delay_steps) curvature there
    heading_now: np.ndarray  # (M-1,) the nearest pose's yaw (for yaw_err)
    lat_c: np.ndarray  # (M-1,)
    lat_e: np.ndarray  # (M-1,)
    v_now: np.ndarray  # (M-1,) the car's speed
    v_mid: np.ndarray  # (M-1,) speed half-way through the period (the plant's step)
    heading_mid: np.ndarray  # (M-1,) θ_r there
    stoppable: np.ndarray  # (M-1,) bool: the node's stop state but for its convergence test
    rate_limits: np.ndarray  # (M-1, N) calcSteerRateLimitOnTrajectory of each step, rad/s

    def step(self, j: int) -> StepReference:
        return StepReference(
            float(self.dt[j]),
            self.vx[j],
            self.k[j],
            self.smooth_k[j],
            self.delay_v[j],
            self.delay_k[j],
        )


@dataclass(frozen=True, eq=False)
class StepReference:
    """One controller step's trajectory: DT, speed and curvatures of the horizon, the delay's."""

    dt: float
    vx: np.ndarray
    k: np.ndarray
    smooth_k: np.ndarray
    delay_v: np.ndarray
    delay_k: np.ndarray


def planned_speed(drive: DriveLog, knots: np.ndarray) -> np.ndarray:
    """The speed the car had when it first reached each knot of a path, the planned speed's
    stand-in (a drive does not record the trajectory's); the first and last speeds outside.

    A knot within half a knot spacing of where the car went slower than 0.1 m/s (the
    trajectory time's floor, below which the node's timing does not see the speed) gets 0:
    the planner's stop point, which the node's stop logic looks for.
    """
    s, v = drive.s, drive.v
    i = np.searchsorted(s, knots, side="left")
    inside = (i > 0) & (i < len(s))
    j = np.clip(i, 1, len(s) - 1)
    span = s[j] - s[j - 1]
    ratio = np.divide(knots - s[j - 1], span, out=np.ones_like(knots), where=span > 0)
    between = v[j - 1] + (v[j] - v[j - 1]) * ratio
    out = np.where(inside, between, np.where(i == 0, v[0], v[-1]))
    slow = s[np.abs(v) < MIN_SPEED]  # sorted, as s is
    if slow.size and len(knots) > 1:
        k = np.searchsorted(slow, knots)
        left = slow[np.clip(k - 1, 0, slow.size - 1)]
        right = slow[np.clip(k, 0, slow.size - 1)]
        near = np.minimum(np.abs(knots - left), np.abs(right - knots))
        gaps = np.diff(knots)
        reach = 0.5 * np.minimum(np.r_[np.inf, gaps], np.r_[gaps, np.inf])
        out = np.where(near <= reach, 0.0, out)
    return out


def prepare_reference(drive: DriveLog, settings: MpcSettings) -> PreparedReference:
    """Each control step's trajectory, as the node prepares it (:mod:`.trajectory`).

    The reference path of a step is the one in effect at the latest sample at or before it.
    """
    cp = settings.ctrl_period
    ticks = control_times(drive, cp)
    now = ticks[:-1]
    s_now, v_now = _motion(drive, now)
    s_mid, v_mid = _motion(drive, now + 0.5 * cp)
    samples = np.clip(np.searchsorted(drive.t, now, side="right") - 1, 0, drive.n_samples - 1)
    paths = np.asarray(drive.reference_index)[samples]
    heading_mid = np.empty_like(s_mid)
    stops = np.zeros(len(now), dtype=bool)
    for index in np.unique(paths):
        rows = paths == index
        path = drive.references[int(index)]
        heading_mid[rows] = path.sample(s_mid[rows])[0]
        planned = planned_speed(drive, path.s)
        stops[rows] = stoppable(path.s, planned, s_now[rows], v_now[rows], settings.node)
    parts = _autoware(drive, settings, s_now, v_now, paths)
    rates = steer_rate_limit_table(parts[2], parts[1], v_now, settings)  # from k and vx
    return PreparedReference(ticks, *parts, v_now, v_mid, heading_mid, stops, rates)


def _autoware(
    drive: DriveLog, settings: MpcSettings, s_now: np.ndarray, v_now: np.ndarray, paths: np.ndarray
) -> tuple[np.ndarray, ...]:
    """The node's preparation (:mod:`.trajectory`, compiled: numba loads here), per path in
    effect."""
    from .trajectory import prepare_steps, raw_trajectory

    m, n, nd = len(s_now), settings.horizon, settings.delay_steps
    parts = [np.empty(m), *(np.empty((m, n)) for _ in range(3))]
    parts += [np.empty((m, nd)), np.empty((m, nd)), np.empty(m), np.empty(m), np.empty(m)]
    for index in np.unique(paths):
        rows = paths == index
        path = drive.references[int(index)]
        raw = raw_trajectory(path.s, path.theta, planned_speed(drive, path.s))
        try:
            steps = prepare_steps(
                raw,
                path.s,
                path.theta,
                s_now[rows],
                v_now[rows],
                settings.trajectory,
                horizon=n,
                prediction_dt=settings.prediction_dt,
                input_delay=settings.input_delay,
                min_prediction_length=settings.min_prediction_length,
                ctrl_period=settings.ctrl_period,
                delay_steps=nd,
            )
        except ValueError as error:
            raise ConfigError(
                f"Autoware's reference along the drive's path {int(index)}: {error} (the car "
                "has reached the path's end, where the node has no trajectory ahead: end the "
                "drive before it)"
            ) from None
        fields = (
            steps.dt,
            steps.vx,
            steps.k,
            steps.smooth_k,
            steps.delay_v,
            steps.delay_k,
            steps.heading,
            steps.lat_c,
            steps.lat_e,
        )
        for out, value in zip(parts, fields, strict=True):
            out[rows] = value
    return tuple(parts)


# -- one controller step, straight from mpc.cpp ------------------------------------------


def discrete_matrices(
    velocity: float, curvature: float, dt: float, settings: MpcSettings
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """KinematicsBicycleModel::calculateDiscreteMatrix: Ad, Bd, Cd, Wd."""
    wheelbase, steer_lim, tau = settings.wheelbase, settings.steer_lim, settings.steer_tau
    delta_r = math.atan(wheelbase * curvature)
    if abs(delta_r) >= steer_lim:
        delta_r = steer_lim * float(np.sign(delta_r))
    cos_delta_r_squared_inv = 1.0 / (math.cos(delta_r) * math.cos(delta_r))
    v = velocity
    if abs(v) < 1e-4:
        v = 1e-4 * (1.0 if velocity >= 0 else -1.0)
    a = np.array(
        [
            [0.0, v, 0.0],
            [0.0, 0.0, v / wheelbase * cos_delta_r_squared_inv],
            [0.0, 0.0, -1.0 / tau],
        ]
    )
    b = np.array([[0.0], [0.0], [1.0 / tau]])
    c = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    w = np.array(
        [
            [0.0],
            [
                -v * curvature
                + v / wheelbase * (math.tan(delta_r) - delta_r * cos_delta_r_squared_inv)
            ],
            [0.0],
        ]
    )
    eye = np.eye(3)
    i_dt2a_inv = np.linalg.inv(eye - dt * 0.5 * a)
    return i_dt2a_inv @ (eye + dt * 0.5 * a), i_dt2a_inv @ b * dt, c, i_dt2a_inv @ w * dt


@dataclass(frozen=True, eq=False)
class MpcMatrix:
    """MPCMatrix: Xex = Aex x0 + Bex Uex + Wex, the weights and the feed-forward."""

    aex: np.ndarray
    bex: np.ndarray
    wex: np.ndarray
    cex: np.ndarray
    qex: np.ndarray
    r1ex: np.ndarray
    r2ex: np.ndarray
    uref_ex: np.ndarray


def _weight(w: Mapping[str, float], settings: MpcSettings, curvature: float) -> dict[str, float]:
    """MPC::getWeight: the low-curvature set where |κ| < the threshold."""
    low = abs(curvature) < settings.low_curvature_thresh_curvature
    return {n: w[f"low_curvature_{n}" if low else n] for n in _NOMINAL}


def generate_mpc_matrix(
    ref: StepReference, settings: MpcSettings, w: Mapping[str, float]
) -> MpcMatrix:
    """MPC::generateMPCMatrix, then addSteerWeightR on R1ex."""
    n, dt = settings.horizon, ref.dt
    aex = np.zeros((3 * n, 3))
    bex = np.zeros((3 * n, n))
    wex = np.zeros((3 * n, 1))
    cex = np.zeros((2 * n, 3 * n))
    qex = np.zeros((2 * n, 2 * n))
    r1ex = np.zeros((n, n))
    r2ex = np.zeros((n, n))
    uref_ex = np.zeros((n, 1))
    for i in range(n):
        ref_vx = float(ref.vx[i])
        ref_vx_squared = ref_vx * ref_vx
        ref_k = float(ref.k[i])
        ref_smooth_k = float(ref.smooth_k[i])
        ad, bd, cd, wd = discrete_matrices(ref_vx, ref_k, dt, settings)
        weight = _weight(w, settings, ref_k)
        q = np.diag([weight["lat_error"], weight["heading_error"]])
        r = weight["steering_input"]
        if i == n - 1:
            q = np.diag([w["terminal_lat_error"], w["terminal_heading_error"]])
        q[1, 1] += ref_vx_squared * weight["heading_error_squared_vel"]
        r += ref_vx_squared * weight["steering_input_squared_vel"]
        rows = slice(3 * i, 3 * i + 3)
        if i == 0:
            aex[rows] = ad
            bex[rows, 0:1] = bd
            wex[rows] = wd
        else:
            prev = slice(3 * (i - 1), 3 * i)
            aex[rows] = ad @ aex[prev]
            bex[rows, :i] = ad @ bex[prev, :i]  # mpc.cpp's loop over j < i, column by column
            wex[rows] = ad @ wex[prev] + wd
        bex[rows, i : i + 1] = bd
        cex[2 * i : 2 * i + 2, rows] = cd
        qex[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = q
        r1ex[i, i] = r
        uref = math.atan(settings.wheelbase * ref_smooth_k)  # calculateReferenceInput
        if abs(uref) < math.radians(settings.zero_ff_steer_deg):
            uref = 0.0
        uref_ex[i, 0] = uref
    for i in range(n - 1):
        ref_vx = float(ref.vx[i])
        j = ref_vx * ref_vx * _weight(w, settings, float(ref.k[i]))["lat_jerk"] / (dt * dt)
        r2ex[i : i + 2, i : i + 2] += np.array([[j, -j], [-j, j]])
    _add_steer_weight_r(r1ex, dt, settings, w)
    return MpcMatrix(aex, bex, wex, cex, qex, r1ex, r2ex, uref_ex)


def _add_steer_weight_r(
    r: np.ndarray, dt: float, settings: MpcSettings, w: Mapping[str, float]
) -> None:
    """MPC::addSteerWeightR (nominal steer_rate and steer_acc, as mpc.cpp reads them)."""
    n, cp = settings.horizon, settings.ctrl_period
    steer_rate_r = w["steer_rate"] / (dt * dt)
    d2 = steer_rate_r * np.array([[1.0, -1.0], [-1.0, 1.0]])
    for i in range(n - 1):
        r[i : i + 2, i : i + 2] += d2
    r[0, 0] += w["steer_rate"] / (cp * cp)
    acc = w["steer_acc"]
    steer_acc_r = acc / dt**4
    steer_acc_r_cp1 = acc / (dt**3 * cp)
    steer_acc_r_cp2 = acc / (dt**2 * cp**2)
    steer_acc_r_cp4 = acc / cp**4
    d3 = steer_acc_r * np.array([[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]])
    for i in range(1, n - 1):
        r[i - 1 : i + 2, i - 1 : i + 2] += d3
    r[0, 0] += steer_acc_r + steer_acc_r_cp2 + steer_acc_r_cp1 * 2.0
    r[1, 0] += -steer_acc_r - steer_acc_r_cp1
    r[0, 1] += -steer_acc_r - steer_acc_r_cp1
    r[1, 1] += steer_acc_r
    r[0, 0] += steer_acc_r_cp4


def _add_steer_weight_f(
    f: np.ndarray,
    dt: float,
    settings: MpcSettings,
    w: Mapping[str, float],
    prev: float,
    pprev: float,
) -> None:
    """MPC::addSteerWeightF, as written (its steer-rate term has no previous input)."""
    cp = settings.ctrl_period
    f[0] += -2.0 * w["steer_rate"] / dt**2 * 0.5
    acc = w["steer_acc"]
    steer_acc_r_cp1 = acc / (dt**3 * cp)
    steer_acc_r_cp2 = acc / (dt**2 * cp**2)
    steer_acc_r_cp4 = acc / cp**4
    f[0] += ((-2.0 * prev + pprev) * steer_acc_r_cp4) * 0.5
    f[0] += (-2.0 * prev * (steer_acc_r_cp1 + steer_acc_r_cp2)) * 0.5
    f[1] += (2.0 * prev * steer_acc_r_cp1) * 0.5


def qp_terms(
    m: MpcMatrix,
    x0: np.ndarray,
    dt: float,
    settings: MpcSettings,
    w: Mapping[str, float],
    prev: float,
    pprev: float,
) -> tuple[np.ndarray, np.ndarray]:
    """H and f of executeOptimization: ½ Uᵀ H U + fᵀ U."""
    cb = m.cex @ m.bex
    qcb = m.qex @ cb
    h = cb.T @ qcb + m.r1ex + m.r2ex
    h = np.triu(h) + np.triu(h, 1).T  # as mpc.cpp: the upper triangle, mirrored
    f = ((m.cex @ (m.aex @ x0.reshape(3, 1) + m.wex)).T @ qcb - m.uref_ex.T @ m.r1ex).ravel()
    _add_steer_weight_f(f, dt, settings, w, prev, pprev)
    return h, f


def _interp_limits(table: tuple[tuple[float, float], ...], current: np.ndarray) -> np.ndarray:
    """calcSteerRateLimitOnTrajectory's interp at every entry of ``current``: zero-order hold
    outside the table, linear inside, and its fallback for what matches no segment (NaN)."""
    reference = [p[0] for p in table]
    limits = [p[1] for p in table]
    out = np.full(np.shape(current), reference[-1], dtype=float)  # the fallback, as written
    done = current <= reference[0]
    out[done] = limits[0]
    high = ~done & (current >= reference[-1])
    out[high] = limits[-1]
    done |= high
    for i in range(len(reference) - 1):
        inside = ~done & (reference[i] <= current) & (current <= reference[i + 1])
        span = max(reference[i + 1] - reference[i], 1.0e-5)
        ratio = np.clip((current - reference[i]) / span, 0.0, 1.0)
        out[inside] = (limits[i] + ratio * (limits[i + 1] - limits[i]))[inside]
        done |= inside
    return out


def steer_rate_limits(
    ref: StepReference, settings: MpcSettings, current_velocity: float
) -> np.ndarray:
    """MPC::calcSteerRateLimitOnTrajectory (100 rad/s when the car stands)."""
    if abs(current_velocity) < 0.01:
        return 100.0 * np.ones(settings.horizon)
    return np.minimum(
        _interp_limits(settings.steer_rate_lim_by_curvature, ref.k),
        _interp_limits(settings.steer_rate_lim_by_velocity, ref.vx),
    )


def steer_rate_limit_table(
    k: np.ndarray, vx: np.ndarray, v_now: np.ndarray, settings: MpcSettings
) -> np.ndarray:
    """:func:`steer_rate_limits` of every control step at once, one row a step (M−1, N),
    from each step's horizon curvatures ``k``, speeds ``vx`` and the car's speed ``v_now``."""
    limits = np.minimum(
        _interp_limits(settings.steer_rate_lim_by_curvature, k),
        _interp_limits(settings.steer_rate_lim_by_velocity, vx),
    )
    limits[np.abs(v_now) < 0.01] = 100.0
    return limits


def is_valid(m: MpcMatrix) -> bool:
    """MPC::isValid: no NaN or Inf in the prediction and weight matrices."""
    return all(
        np.isfinite(a).all() for a in (m.aex, m.bex, m.cex, m.wex, m.qex, m.r1ex, m.r2ex, m.uref_ex)
    )


def solve_unconstraint_fast(h: np.ndarray, f: np.ndarray) -> np.ndarray | None:
    """QPSolverEigenLeastSquareLLT: u = −H⁻¹ f, refused when |det H| < 1e-9."""
    if abs(np.linalg.det(h)) < 1.0e-9:
        return None
    return -np.linalg.solve(h, f)


_OSQP_QUIET = threading.Lock()


def _osqp():
    try:
        import osqp
    except ImportError:
        hint = install_hint(__name__, "osqp") or "pip install 'osqp>=1.0'"
        raise ConfigError(
            f"qp_solver_type osqp needs the osqp package: {hint} (or choose unconstraint_fast)"
        ) from None
    return osqp


def solve_osqp(
    h: np.ndarray,
    f: np.ndarray,
    settings: MpcSettings,
    rate_limits: np.ndarray,
    dt: float,
    prev: float,
) -> np.ndarray | None:
    """QPSolverOSQP with executeOptimization's bounds: |u| ≤ steer_lim, the rate rows."""
    from scipy import sparse

    osqp = _osqp()
    n = settings.horizon
    a = np.eye(n)
    for i in range(1, n):
        a[i, i - 1] = -1.0
    lb = -settings.steer_lim * np.ones(n)
    ub = settings.steer_lim * np.ones(n)
    ub_a = rate_limits * dt
    lb_a = -rate_limits * dt
    ub_a[0] = prev + rate_limits[0] * settings.ctrl_period
    lb_a[0] = prev - rate_limits[0] * settings.ctrl_period
    solver = osqp.OSQP()
    solver.setup(
        P=sparse.csc_matrix(np.triu(h)),
        q=f,
        A=sparse.csc_matrix(np.vstack([np.eye(n), a])),
        l=np.concatenate([lb, lb_a]),
        u=np.concatenate([ub, ub_a]),
        eps_abs=settings.osqp_eps,
        eps_rel=settings.osqp_eps,
        polishing=True,
        verbose=False,
    )
    with _OSQP_QUIET, contextlib.redirect_stdout(io.StringIO()):
        # OSQP prints "Polishing not needed" through Python's stdout even when not verbose;
        # the lock keeps threads from restoring each other's stdout in the wrong order.
        result = solver.solve(raise_error=False)  # a failed solve is a status, as in Autoware
    if result.info.status_val != 1 or np.isnan(result.x).any():
        return None
    return np.asarray(result.x, dtype=float)


class Butterworth2dFilter:
    """lowpass_filter.cpp: 2nd-order Butterworth by the bilinear transform."""

    def __init__(self, dt: float, f_cutoff_hz: float) -> None:
        f_sampling_hz = 1.0 / dt
        xi = 1.0 / math.tan(math.pi * f_cutoff_hz / f_sampling_hz)
        xi_2 = xi * xi
        q = math.sqrt(2.0)
        self.b0 = 1.0 / (1.0 + q * xi + xi_2)
        self.b1 = 2.0 * self.b0
        self.b2 = self.b0
        self.a1 = 2.0 * (xi_2 - 1.0) * self.b0
        self.a2 = -(1.0 - q * xi + xi_2) * self.b0
        self.y1 = self.y2 = self.u1 = self.u2 = 0.0  # at rest at zero, as the node starts it

    def filter(self, u0: float) -> float:
        y0 = self.b2 * self.u2 + self.b1 * self.u1 + self.b0 * u0 + self.a2 * self.y2
        y0 += self.a1 * self.y1
        self.y2, self.y1 = self.y1, y0
        self.u2, self.u1 = self.u1, u0
        return y0


@dataclass
class StepResult:
    """One calculateMPC: the filtered command, its rate, the raw first input, success."""

    command: float
    rate: float
    raw: float
    ok: bool


class AutowareMpc:
    """The controller's state between steps: delay buffer, prev/pprev, filter, last command."""

    def __init__(self, settings: MpcSettings, weights: Mapping[str, float], steer0: float):
        weight_vector(weights)  # every weight, no unknown name
        self.settings = settings
        self.weights = dict(weights)
        self.input_buffer = [0.0] * settings.delay_steps  # the node's deque of zeros
        clamped = min(max(steer0, -settings.steer_lim), settings.steer_lim)
        self.prev = self.pprev = clamped  # resetPrevResult before engagement
        self.lpf = Butterworth2dFilter(settings.ctrl_period, settings.steering_lpf_cutoff_hz)
        self.command = steer0
        if settings.qp_solver_type == "osqp":
            _osqp()

    def delay_compensated(self, x0: np.ndarray, ref: StepReference) -> np.ndarray:
        """MPC::updateStateForDelayCompensation."""
        x = x0.reshape(3, 1)
        for i, u in enumerate(self.input_buffer):
            ad, bd, _, wd = discrete_matrices(
                float(ref.delay_v[i]),
                float(ref.delay_k[i]),
                self.settings.ctrl_period,
                self.settings,
            )
            x = ad @ x + bd * u + wd
        return x.ravel()

    def step(self, x0: np.ndarray, ref: StepReference, current_velocity: float) -> StepResult:
        """MPC::calculateMPC from x0 = [lat_err, yaw_err, steer] (then the node's bookkeeping)."""
        s, w = self.settings, self.weights
        x0_delayed = self.delay_compensated(x0, ref)
        with np.errstate(invalid="ignore", over="ignore"):  # is_valid says so, as isValid
            m = generate_mpc_matrix(ref, s, w)
        u = None
        if is_valid(m):
            h, f = qp_terms(m, x0_delayed, ref.dt, s, w, self.prev, self.pprev)
            if s.qp_solver_type == "osqp":
                rates = steer_rate_limits(ref, s, current_velocity)
                u = solve_osqp(h, f, s, rates, ref.dt, self.prev)
            else:
                u = solve_unconstraint_fast(h, f)
        if u is None or not np.isfinite(u).all():
            clamped = min(max(float(x0[2]), -s.steer_lim), s.steer_lim)
            self.prev = self.pprev = clamped  # resetPrevResult
            return StepResult(self.command, 0.0, float("nan"), False)
        u_saturated = min(max(float(u[0]), -s.steer_lim), s.steer_lim)
        u_filtered = self.lpf.filter(u_saturated)
        sent = float(np.float32(u_filtered)) if s.float32_command else u_filtered
        xex = m.aex @ x0_delayed.reshape(3, 1) + m.bex @ u.reshape(-1, 1) + m.wex
        rate = (float(xex[2, 0]) - float(x0_delayed[2])) / ref.dt  # calcDesiredSteeringRate
        self.input_buffer = [*self.input_buffer[1:], sent] if self.input_buffer else []
        self.pprev, self.prev = self.prev, float(u[0])
        self.command = sent
        return StepResult(sent, rate, float(u[0]), True)


# -- the plant and the closed loop -------------------------------------------------------


def initial_steer(drive: DriveLog, plant: DelayLagPlant) -> float:
    """The wheels' angle at the start: the recorded steering report less the plant's
    ``steer_bias`` if the drive has one, else atan(L κ₀)."""
    steer = getattr(drive, "steer", None)
    if steer is not None:
        return float(steer[0]) - plant.steer_bias
    return math.atan(plant.wheelbase * float(drive.kappa[0]))


def delayed_command(
    history: np.ndarray, j: int, plant: DelayLagPlant, period: float, steer0: float
) -> float:
    """The command the actuator sees from tick ``j``: the one sent ``dead_time`` earlier.

    Before the first command it sees the initial steering.
    """
    lag = plant.dead_time / period
    m = math.floor(lag + 1e-9)
    alpha = max(lag - m, 0.0)
    newer = history[j - m] if j - m >= 0 else steer0
    older = history[j - m - 1] if j - m - 1 >= 0 else steer0
    return (1.0 - alpha) * newer + alpha * older


def plant_step(
    d: float,
    theta: float,
    steer: float,
    command: float,
    plant: DelayLagPlant,
    period: float,
    v_mid: float,
    theta_r_mid: float,
) -> tuple[float, float, float]:
    """One control period: the lag exactly (then the rate limit), d and θ by the midpoint."""
    new_steer = command + (steer - command) * math.exp(-period / plant.tau)
    if plant.rate_limit is not None:
        step = plant.rate_limit * period
        new_steer = min(max(new_steer, steer - step), steer + step)
    new_steer = min(max(new_steer, -plant.max_steer), plant.max_steer)
    new_theta = theta + period * v_mid * math.tan(0.5 * (steer + new_steer)) / plant.wheelbase
    new_d = d + period * v_mid * math.sin(0.5 * (theta + new_theta) - theta_r_mid)
    return new_d, new_theta, new_steer


@dataclass(frozen=True, eq=False)
class LoopTrace:
    """A closed loop on its control grid: the plant [d, θ, δ] at each tick, the commands."""

    ticks: np.ndarray  # (M,)
    grid: np.ndarray  # (M, 3): the plant's state at each tick
    commands: np.ndarray  # (M-1,): the filtered command sent at each tick
    failures: tuple[float, ...]  # the ticks whose QP failed (their command was held)


def reference_loop(
    drive: DriveLog,
    settings: MpcSettings,
    weights: Mapping[str, float],
    plant: DelayLagPlant | None = None,
) -> LoopTrace:
    """The closed loop along ``drive`` on the control grid (see :func:`reference_run`)."""
    plant = plant or DelayLagPlant()
    period = settings.ctrl_period
    ref = prepare_reference(drive, settings)
    steer0 = initial_steer(drive, plant)
    mpc = AutowareMpc(settings, weights, steer0)
    grid = np.empty((len(ref.ticks), 3))
    grid[0] = drive.d[0], drive.theta[0], steer0
    history = np.empty(len(ref.ticks) - 1)
    failures: list[float] = []
    node = settings.node
    estimator = SteeringOffsetEstimator(settings.wheelbase, node) if node.offset_removal else None
    ctrl_prev: float | None = None  # m_ctrl_cmd_prev
    published = steer0  # m_steer_cmd_prev (the port starts engaged at the initial steering)
    for j in range(len(ref.ticks) - 1):
        d, theta, steer = grid[j]
        speed = float(ref.v_now[j])
        measured = steer + plant.steer_bias
        current = measured - (estimator.offset if estimator else 0.0)
        if ctrl_prev is None:
            ctrl_prev = current  # getInitialControlCommand
        x0 = np.array([ref.lat_c[j] * d + ref.lat_e[j], theta - ref.heading_now[j], current])
        step = mpc.step(x0, ref.step(j), speed)
        if not step.ok:
            failures.append(float(ref.ticks[j]))
        command = step.command
        if estimator is not None:
            estimator.update(speed, speed * math.tan(steer) / plant.wheelbase, measured)
            command += estimator.offset
        converged = abs(ctrl_prev - current) < node.converged_steer_rad
        if ref.stoppable[j] and (converged or not node.keep_steer_control_until_converged):
            mpc.input_buffer = [ctrl_prev] * len(mpc.input_buffer)
            mpc.prev = ctrl_prev
            command = ctrl_prev
        else:
            if not step.ok:
                command = published  # getStopControlCommand
            ctrl_prev = command
        published = command
        history[j] = command
        command = delayed_command(history, j, plant, period, steer0)
        grid[j + 1] = plant_step(
            d, theta, steer, command, plant, period, float(ref.v_mid[j]), float(ref.heading_mid[j])
        )
    return LoopTrace(ref.ticks, grid, history, tuple(failures))


def reference_run(
    drive: DriveLog,
    settings: MpcSettings,
    weights: Mapping[str, float],
    plant: DelayLagPlant | None = None,
) -> tuple[np.ndarray, np.ndarray, str | None]:
    """The closed loop along ``drive``: (states [d, θ, κ] per sample, steering δ, failure).

    ``failure`` says where the QP failed (the command was held there, as the node does),
    None when every step solved.
    """
    plant = plant or DelayLagPlant()
    trace = reference_loop(drive, settings, weights, plant)
    states = _at_samples(drive, trace.ticks, trace.grid, plant)
    steer = np.interp(drive.t, trace.ticks, trace.grid[:, 2])
    return states, steer, failure_message(trace.failures)


def _at_samples(
    drive: DriveLog, ticks: np.ndarray, grid: np.ndarray, plant: DelayLagPlant
) -> np.ndarray:
    d = np.interp(drive.t, ticks, grid[:, 0])
    theta = np.interp(drive.t, ticks, grid[:, 1])
    kappa = np.tan(np.interp(drive.t, ticks, grid[:, 2])) / plant.wheelbase
    return np.column_stack([d, theta, kappa])


def failure_message(times: Sequence[float]) -> str | None:
    """Where the QP failed (None when every step solved)."""
    if not times:
        return None
    return f"the MPC's QP failed at {len(times)} control steps, first at t = {times[0]:.2f} s"


__all__ = [
    "CTRL_PERIOD",
    "DEFAULT_FREE",
    "DEFAULT_HELD",
    "IGNORED_KEYS",
    "PARAMETERS",
    "PARAMETER_NAMES",
    "UNMODELLED_FLAGS",
    "AutowareMpc",
    "Butterworth2dFilter",
    "DelayLagPlant",
    "IgnoredKeyWarning",
    "LoopTrace",
    "MpcMatrix",
    "MpcSettings",
    "PreparedReference",
    "StepReference",
    "StepResult",
    "WeightParameter",
    "discrete_matrices",
    "failure_message",
    "generate_mpc_matrix",
    "initial_steer",
    "is_valid",
    "planned_speed",
    "prepare_reference",
    "qp_terms",
    "reference_loop",
    "reference_run",
    "round_half_away",
    "solve_osqp",
    "solve_unconstraint_fast",
    "steer_rate_limit_table",
    "steer_rate_limits",
    "warn_ignored",
    "weight_vector",
    "weights_from_params",
]

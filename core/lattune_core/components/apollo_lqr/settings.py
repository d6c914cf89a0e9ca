"""What Apollo's ``LatController`` reads from its confs, as one frozen record.

``LoadControlConf`` and ``Init`` read ``lat_controller_conf`` (sample time, tyre stiffnesses,
corner masses, LQR weights and solver limits, filters, gain schedulers, look-ahead/back
stations, lead-lag and MRAC switches), three fields of the control conf around it
(``minimum_speed_protection``, ``query_relative_time``, the lon conf's ``switch_speed`` and
``switch_speed_window``) and the vehicle's wheel base, steer ratio and steering limits.

The source's switches are gflags (``control_gflags.cc``); the control conf has fields of the
same names (``enable_gain_scheduler``, ``set_steer_limit``, ``lock_steer_speed``, the
navigation-mode filter and position update), which the golden tests' conf sets and which
lattune reads in their place. The gflags without a conf field keep the source's defaults
(``enable_maximum_steer_rate_limit`` and ``trajectory_transform_to_com_drive`` off,
``state_transform_to_com_drive`` and ``enable_map_reference_unify`` on).

Masses are integers in the conf (``int32 mass_fl``) and the model's derived quantities are
computed as ``LoadControlConf`` does: lf = L (1 − m_f/m), lr = L (1 − m_r/m),
iz = lf² m_f + lr² m_r.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ...errors import ConfigError

Scheduler = tuple[tuple[float, float], ...]  # (speed m/s, ratio) knots, as in the conf


@dataclass(frozen=True)
class VehicleParams:
    """The ``vehicle_param`` fields the controller and its plant use (Lincoln MKZ defaults)."""

    wheel_base: float = 2.8448  # m
    steer_ratio: float = 16.0
    max_steer_angle: float = 8.20304748437  # rad, at the steering wheel
    max_steer_angle_rate: float = 8.55211  # rad/s, at the steering wheel
    steering_dead_time: float = 0.1  # s, steering_latency_param.dead_time
    steering_rise_time: float = 0.17  # s, steering_latency_param.rise_time

    @property
    def steer_single_direction_max_degree(self) -> float:
        return self.max_steer_angle / math.pi * 180

    @classmethod
    def from_message(cls, message: Any) -> VehicleParams:
        """From a ``VehicleConfig`` (its ``vehicle_param``) or a ``VehicleParam``."""
        param = message.vehicle_param if hasattr(message, "vehicle_param") else message
        latency = param.steering_latency_param
        values = {
            "wheel_base": param.wheel_base,
            "steer_ratio": param.steer_ratio,
            "max_steer_angle": param.max_steer_angle,
            "max_steer_angle_rate": param.max_steer_angle_rate,
            "steering_dead_time": latency.dead_time,
            "steering_rise_time": latency.rise_time,
        }
        for name in ("wheel_base", "steer_ratio", "max_steer_angle"):
            if not (math.isfinite(values[name]) and values[name] > 0):
                raise ConfigError(f"vehicle_param: {name} must be set and positive")
        return cls(**{k: float(v) for k, v in values.items()})


@dataclass(frozen=True)
class LqrSettings:
    """The lateral LQR's conf (``lat_controller_conf`` and the fields it reads elsewhere)."""

    ts: float = 0.01
    preview_window: int = 0
    cf: float = 155494.663
    cr: float = 155494.663
    mass_fl: int = 520
    mass_fr: int = 520
    mass_rl: int = 520
    mass_rr: int = 520
    eps: float = 0.01
    matrix_q: tuple[float, ...] = (0.05, 0.0, 1.0, 0.0)
    cutoff_freq: int = 10
    mean_filter_window_size: int = 10
    max_iteration: int = 150
    max_lateral_acceleration: float = 5.0
    lat_err_gain_scheduler: Scheduler = (
        (4.0, 1.0),
        (8.0, 0.6),
        (12.0, 0.2),
        (20.0, 0.1),
        (25.0, 0.05),
    )
    heading_err_gain_scheduler: Scheduler = (
        (4.0, 1.0),
        (8.0, 0.6),
        (12.0, 0.4),
        (20.0, 0.2),
        (25.0, 0.1),
    )
    enable_reverse_leadlag_compensation: bool = True
    leadlag_innerstate_saturation_level: float = 3000.0
    leadlag_alpha: float = 1.0
    leadlag_beta: float = 1.0
    leadlag_tau: float = 0.0
    enable_steer_mrac_control: bool = False
    enable_look_ahead_back_control: bool = True
    lookahead_station: float = 1.4224
    lookback_station: float = 2.8448
    lookahead_station_high_speed: float = 1.4224
    lookback_station_high_speed: float = 2.8448
    # the control conf around lat_controller_conf
    minimum_speed_protection: float = 0.1
    query_relative_time: float = 0.8
    switch_speed: float = 3.0  # lon_controller_conf
    switch_speed_window: float = 1.0  # lon_controller_conf
    # switches: gflags in the source, read from the control conf's same-named fields
    enable_gain_scheduler: bool = True
    set_steer_limit: bool = True
    lock_steer_speed: float = 0.081
    enable_navigation_mode_error_filter: bool = False
    enable_navigation_mode_position_update: bool = True
    # gflags without a conf field, at the source's defaults
    enable_maximum_steer_rate_limit: bool = False
    trajectory_transform_to_com_drive: bool = False
    state_transform_to_com_drive: bool = True
    enable_map_reference_unify: bool = True
    enable_feedback_augment_on_high_speed: bool = False
    query_forward_time_point_only: bool = False
    vehicle: VehicleParams = field(default_factory=VehicleParams)

    def __post_init__(self) -> None:
        if not self.ts > 0:
            raise ConfigError(f"lat_controller_conf: ts must be positive, got {self.ts!r}")
        size = 4 + self.preview_window
        if len(self.matrix_q) != size:
            raise ConfigError(
                f"lat_controller_conf: matrix_q has {len(self.matrix_q)} entries, "
                f"4 + preview_window = {size} expected"
            )
        if self.mass_front <= 0 or self.mass_rear <= 0:
            raise ConfigError("lat_controller_conf: the corner masses must be positive")
        for name in ("lat_err_gain_scheduler", "heading_err_gain_scheduler"):
            if not getattr(self, name):
                raise ConfigError(f"lat_controller_conf: {name} has no scheduler entries")

    # -- the model of LoadControlConf ---------------------------------------------------

    @property
    def mass_front(self) -> float:
        return float(self.mass_fl) + float(self.mass_fr)

    @property
    def mass_rear(self) -> float:
        return float(self.mass_rl) + float(self.mass_rr)

    @property
    def mass(self) -> float:
        return self.mass_front + self.mass_rear

    @property
    def lf(self) -> float:
        return self.vehicle.wheel_base * (1.0 - self.mass_front / self.mass)

    @property
    def lr(self) -> float:
        return self.vehicle.wheel_base * (1.0 - self.mass_rear / self.mass)

    @property
    def iz(self) -> float:
        return self.lf * self.lf * self.mass_front + self.lr * self.lr * self.mass_rear

    def with_vehicle(self, vehicle: VehicleParams) -> LqrSettings:
        return replace(self, vehicle=vehicle)

    # -- from Apollo's messages ------------------------------------------------------------

    @classmethod
    def from_message(cls, conf: Any, vehicle: VehicleParams | None = None) -> LqrSettings:
        """From a parsed ``ControlConf`` (its ``lat_controller_conf``, lon conf and switches)."""
        if not conf.HasField("lat_controller_conf"):
            raise ConfigError("the control conf has no lat_controller_conf")
        lat = conf.lat_controller_conf
        values: dict[str, Any] = {
            name: getattr(lat, name)
            for name in (
                "ts",
                "preview_window",
                "cf",
                "cr",
                "mass_fl",
                "mass_fr",
                "mass_rl",
                "mass_rr",
                "eps",
                "cutoff_freq",
                "mean_filter_window_size",
                "max_iteration",
                "max_lateral_acceleration",
                "enable_reverse_leadlag_compensation",
                "enable_steer_mrac_control",
                "enable_look_ahead_back_control",
                "lookahead_station",
                "lookback_station",
                "lookahead_station_high_speed",
                "lookback_station_high_speed",
            )
        }
        values["matrix_q"] = tuple(lat.matrix_q)
        for name in ("lat_err_gain_scheduler", "heading_err_gain_scheduler"):
            values[name] = tuple((s.speed, s.ratio) for s in getattr(lat, name).scheduler)
        leadlag = lat.reverse_leadlag_conf
        values["leadlag_innerstate_saturation_level"] = leadlag.innerstate_saturation_level
        values["leadlag_alpha"] = leadlag.alpha
        values["leadlag_beta"] = leadlag.beta
        values["leadlag_tau"] = leadlag.tau
        for name in (
            "minimum_speed_protection",
            "query_relative_time",
            "enable_gain_scheduler",
            "set_steer_limit",
            "lock_steer_speed",
            "enable_navigation_mode_error_filter",
            "enable_navigation_mode_position_update",
        ):
            values[name] = getattr(conf, name)
        values["switch_speed"] = conf.lon_controller_conf.switch_speed
        values["switch_speed_window"] = conf.lon_controller_conf.switch_speed_window
        return cls(**values, vehicle=vehicle or VehicleParams())


def read_text_message(path: str | Path, message_type: type) -> Any:
    """A ``.pb.txt`` file parsed into ``message_type`` (protobuf's text format)."""
    from google.protobuf import text_format

    message = message_type()
    try:
        text_format.Parse(Path(path).read_text(), message)
    except text_format.ParseError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return message


def control_conf_message(conf: Any) -> Any:
    """A ``ControlConf``: ``conf`` itself, or parsed from the ``.pb.txt`` file it names."""
    if not isinstance(conf, (str, Path)):
        return conf
    from ...io.apollo.proto.modules.control.proto import control_conf_pb2

    return read_text_message(conf, control_conf_pb2.ControlConf)


def vehicle_params(vehicle: Any) -> VehicleParams:
    """:class:`VehicleParams` from itself, a message or a ``vehicle_param.pb.txt`` path."""
    if isinstance(vehicle, VehicleParams):
        return vehicle
    if isinstance(vehicle, (str, Path)):
        from ...io.apollo.proto.modules.common_msgs.config_msgs import vehicle_config_pb2

        vehicle = read_text_message(vehicle, vehicle_config_pb2.VehicleConfig)
    return VehicleParams.from_message(vehicle)

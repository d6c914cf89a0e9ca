"""The car Apollo's LQR runs on, from Apollo's ``vehicle_param.pb.txt`` (the contract's
:class:`~lattune_core.components.VehicleFile`), and what the host reads of it: the
steering latency as the ``delay_lag`` plant's defaults, and the road-wheel angle a
percent of steering stands for.

Apollo's chassis reports the steering in percent of the steering wheel's
single-direction travel, so δ [rad] = percent / 100 · max_steer_angle / steer_ratio;
the actuator's lag τ has the latency's 10–90 % ``rise_time``: τ = rise / ln 9 (the
plant :func:`~.loop.steering_plant` drives behind it by default). The steering cost
channel weighs a percent as that angle: (rad per percent)².
"""

from __future__ import annotations

import math
from pathlib import Path

from ...errors import ConfigError
from .settings import LqrSettings, VehicleParams


class VehicleParamText:
    """A ``VehicleConfig`` in protobuf's text format, with its ``vehicle_param``."""

    suffixes = (".pb.txt",)
    description = "Apollo's vehicle (vehicle_param.pb.txt)"

    def read(self, path: Path, settings: LqrSettings) -> LqrSettings:
        from google.protobuf import text_format

        from ...io.apollo.proto.modules.common_msgs.config_msgs import vehicle_config_pb2

        message = vehicle_config_pb2.VehicleConfig()
        try:
            text_format.Parse(Path(path).read_text(), message)
        except (text_format.ParseError, UnicodeDecodeError) as exc:
            raise ConfigError(
                f"{path}: not Apollo's vehicle file (a VehicleConfig with its vehicle_param): {exc}"
            ) from None
        if not message.HasField("vehicle_param"):
            raise ConfigError(
                f"{path}: not an Apollo vehicle file: it has no vehicle_param "
                "(give the vehicle_param.pb.txt of the car)"
            )
        try:
            vehicle = VehicleParams.from_message(message)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
        return settings.with_vehicle(vehicle)


FORMAT = VehicleParamText()


def plant_defaults(settings: LqrSettings) -> dict[str, float]:
    """The ``delay_lag`` plant's dead time and lag: the car's steering latency."""
    vehicle = settings.vehicle
    return {
        "delay_s": vehicle.steering_dead_time,
        "tau_s": vehicle.steering_rise_time / math.log(9.0),
    }


def steer_scale(settings: LqrSettings) -> float:
    """Road-wheel radians per percent of steering."""
    vehicle = settings.vehicle
    return vehicle.max_steer_angle / vehicle.steer_ratio / 100.0


def channel_weights(settings: LqrSettings) -> dict[str, float]:
    """The steering channel's Q_J: a percent counts as the car's road-wheel angle."""
    return {"steer": steer_scale(settings) ** 2}

"""The Stanley controller's settings (the vehicle and its steering) and its gains.

Gains p = [k, k_soft, k_yaw]: the cross-track gain k (1/s) and the softening speed k_soft
(m/s) of atan(k e / (k_soft + v)), and the yaw-rate damping k_yaw (s). At one speed only
k / (k_soft + v) matters, so k_soft is held by default and k and k_yaw are tuned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lattune_core.errors import ConfigError

GAIN_NAMES: tuple[str, ...] = ("k", "k_soft", "k_yaw")
P0 = np.array([1.0, 1.0, 0.1])
P_MIN = np.array([0.05, 0.1, 1e-3])
P_MAX = np.array([20.0, 20.0, 2.0])
HELD_DEFAULT: tuple[str, ...] = ("k_soft",)
UNITS = {"k": "1/s", "k_soft": "m/s", "k_yaw": "s"}


@dataclass(frozen=True)
class StanleySettings:
    """The vehicle the controller steers: wheelbase L, steering limit, the steering
    actuator's lag τ and dead time (the ideal plant's; a delay_lag plant gives its own)."""

    wheelbase: float = field(default=2.79, metadata={"help": "L: front to rear axle (m)"})
    max_steer: float = field(default=0.61, metadata={"help": "the largest |δ| (rad)"})
    steer_tau: float = field(default=0.2, metadata={"help": "τ: the steering's lag (s)"})
    steer_delay: float = field(default=0.0, metadata={"help": "the steering's dead time (s)"})

    def __post_init__(self) -> None:
        if not (math.isfinite(self.wheelbase) and self.wheelbase > 0):
            raise ConfigError(f"stanley: wheelbase must be positive, got {self.wheelbase:g}")
        if not 0 < self.max_steer < math.pi / 2:
            raise ConfigError(f"stanley: max_steer must be in (0, π/2) rad, not {self.max_steer:g}")
        for name in ("steer_tau", "steer_delay"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"stanley: {name} must be a number ≥ 0 s, got {value:g}")

"""Apollo's lateral LQR controller (``LatController``, forward gear), ported from its C++.

:func:`control_step` is one step of a freshly reset controller, as Apollo's golden tests
run it: give it a control conf, a vehicle and one frame of a record (localization,
chassis, planning) and compare its ``simple_lat_debug`` fields with the car's.

:data:`COMPONENT` is its record, registered by entry point (group ``lattune.components``)
like any plugin. Its parameters are :mod:`.tuned`'s: ``matrix_q_0`` …
``matrix_q_3`` (dimensionless weights on e [m], ė [m/s], θe [rad], θ̇e [rad/s] against
R = 1 on the wheel angle [rad]) and the schedulers' ratios at the conf's knot speeds
(dimensionless); its cost channels d [m], θ [rad], κ [1/m] and the steering in percent
of the steering wheel's single-direction travel (Apollo's chassis
``steering_percentage``, left positive), weighted by (wheel rad per percent)² of the
vehicle (the declared weight: the default one's), so that a percent counts as the wheel
angle it stands for, as Autoware's δ channel counts radians. Its vehicle comes from
``vehicle_param.pb.txt`` (:mod:`.vehicle`: ``--vehicle``, a config's ``vehicle``), whose
steering latency is the ``delay_lag`` plant's default and whose steer ratio and steering
limit turn the percent into road-wheel radians for the KPIs and the cost.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import Component, CostChannel
from .settings import LqrSettings
from .tuned import BOUNDS, HELD_DEFAULT, NAMES, values_of
from .vehicle import steer_scale

_RAD_PER_PERCENT = steer_scale(LqrSettings())
_DEFAULTS = values_of(LqrSettings())
_HERE = "lattune_core.components.apollo_lqr"

COMPONENT = Component(
    name="apollo_lqr",
    summary="Apollo's lateral LQR (LatController: dynamic bicycle error model, gain schedulers)",
    weight_names=NAMES,
    p0=np.array([_DEFAULTS[n] for n in NAMES]),
    p_min=np.array([BOUNDS[n][0] for n in NAMES]),
    p_max=np.array([BOUNDS[n][1] for n in NAMES]),
    held_default=HELD_DEFAULT,
    log=tuple(BOUNDS[n][2] for n in NAMES),
    channels=(
        CostChannel("d", 1.0, "d", "d", "m"),
        CostChannel("theta", 1.0, "theta", "θ", "rad"),
        CostChannel("kappa", 1.0, "kappa", "κ", "1/m"),
        CostChannel("steer", _RAD_PER_PERCENT**2, "steer", "steering", "%", optional=True),
    ),
    series={"d": 0, "theta": 1, "kappa": 2, "steer": 3},
    backends={"fast": f"{_HERE}.backend:FAST", "reference": f"{_HERE}.backend:REFERENCE"},
    default_backend="fast",
    settings=LqrSettings,
    checks=f"{_HERE}.backend:checks",
    schedules=False,
    settings_section="apollo_lqr",
    parameter_file=f"{_HERE}.param_file:FORMAT",
    warmup=f"{_HERE}.backend:warmup",
    units={name: ("N/rad" if name in ("cf", "cr") else "") for name in NAMES},
    vehicle_file=f"{_HERE}.vehicle:FORMAT",
    actuator=f"{_HERE}.vehicle:plant_defaults",
    steer_unit="%",
    steer_scale=f"{_HERE}.vehicle:steer_scale",
    channel_weights=f"{_HERE}.vehicle:channel_weights",
    matches=f"{_HERE}.matching:matches",
    rate_limited=False,  # the dynamic bicycle's actuator has no rate limit
    gain_schedules=f"{_HERE}.tuned:gain_schedules",
    backend_help={
        "fast": "the compiled kernel (numba): LQR gains per speed, exact sensitivities",
        "reference": "the NumPy port of lat_controller.cc, about 3 ms a step",
    },
)


def __getattr__(name: str) -> Any:
    """``control_step`` from the NumPy reference, imported when asked for (it loads SciPy),
    so that finding the component, as every listing of them does, stays light."""
    if name == "control_step":
        from .reference import control_step

        return control_step
    raise AttributeError(name)


__all__ = ["COMPONENT", "control_step"]

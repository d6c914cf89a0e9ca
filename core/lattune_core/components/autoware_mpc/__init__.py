"""Autoware's lateral MPC as a component: the NumPy port of ``mpc.cpp`` (:mod:`.port`),
its compiled kernels (:mod:`.kernels`, :mod:`.backend`), its ``.param.yaml``
(:mod:`.params`, :mod:`.param_file`) and its checks (:mod:`.checks`)."""

from __future__ import annotations

import numpy as np

from ...plants import Plant
from ..api import Component, CostChannel
from .port import (
    DEAD_TIME,
    DEFAULT_FREE,
    PARAMETER_NAMES,
    PARAMETERS,
    STEER_RATE_LIM,
    STEER_TAU,
    WHEELBASE,
    MpcSettings,
)


def _default_settings() -> MpcSettings:
    # Autoware's defaults, solver osqp as lateral_controller_defaults.param.yaml has it
    return MpcSettings()


_BY_NAME = {p.name: p for p in PARAMETERS}
_HERE = "lattune_core.components.autoware_mpc"

COMPONENT = Component(
    name="autoware_mpc",
    summary="Autoware's lateral MPC (autoware_mpc_lateral_controller, kinematics model)",
    weight_names=PARAMETER_NAMES,
    p0=np.array([p.default for p in PARAMETERS]),
    p_min=np.array([p.lower for p in PARAMETERS]),
    p_max=np.array([p.upper for p in PARAMETERS]),
    held_default=tuple(n for n in PARAMETER_NAMES if n not in DEFAULT_FREE),
    log=tuple(_BY_NAME[n].lower > 0 for n in PARAMETER_NAMES),
    channels=(
        CostChannel("d", 1.0, "d", "d", "m"),
        CostChannel("theta", 1.0, "theta", "θ", "rad"),
        CostChannel("kappa", 1.0, "kappa", "κ", "1/m"),
        CostChannel("steer", 1.0, "steer", "δ", "rad", optional=True),
    ),
    series={"d": 0, "theta": 1, "kappa": 2, "steer": 3},
    backends={"fast": f"{_HERE}.backend:FAST", "reference": f"{_HERE}.backend:REFERENCE"},
    default_backend="fast",
    settings=_default_settings,
    checks=f"{_HERE}.checks:checks",
    matches=f"{_HERE}.matching:matches",
    steer_rate=f"{_HERE}.backend:steer_rate",
    schedules=False,
    # Autoware's sample vehicle (its planning simulator's actuator), not the MPC's own model:
    # the rate limit as |κ̇| = steer_rate_lim / L, which the backend turns back into rad/s
    default_plant=Plant("delay_lag", DEAD_TIME, STEER_TAU, STEER_RATE_LIM / WHEELBASE),
    settings_section="autoware_mpc",
    parameter_file=f"{_HERE}.param_file:FORMAT",
    warmup=f"{_HERE}.backend:warmup",
    backend_help={
        "fast": (
            "the compiled Riccati kernel (numba), both solvers (osqp by an active-set "
            "method), exact sensitivities"
        ),
        "reference": "the NumPy port of mpc.cpp, both solvers (osqp too), about 6 ms a step",
    },
)

__all__ = ["COMPONENT"]

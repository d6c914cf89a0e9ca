"""The Stanley lateral controller as a lattune component, written outside lattune.

Everything lattune needs is the :data:`COMPONENT` record below and one entry point in
this package's ``pyproject.toml``. The law and its closed loop are :mod:`.controller`
(plain NumPy, no sensitivities: lattune's gradient tuners take finite differences), the
settings and gains :mod:`.settings`, the divergence check :mod:`.checks`, the
``.stanley.yaml`` parameter file :mod:`.param_file`, and a drive driven by planted gains
to tune back :mod:`.planted`. ``docs/components.md`` of lattune walks through it.
"""

from __future__ import annotations

from lattune_core.components import Component, CostChannel

from .settings import GAIN_NAMES, HELD_DEFAULT, P0, P_MAX, P_MIN, UNITS, StanleySettings

__version__ = "0.1.0"

COMPONENT = Component(
    name="stanley",
    summary="the Stanley lateral controller (example plugin: plain NumPy, no sensitivities)",
    weight_names=GAIN_NAMES,
    p0=P0,
    p_min=P_MIN,
    p_max=P_MAX,
    held_default=HELD_DEFAULT,
    # J compares the trace's columns [d, θ, κ, δ] with the recording's; a drive without a
    # steering report weighs δ 0
    channels=(
        CostChannel("d", 1.0, "d", "d", "m"),
        CostChannel("theta", 1.0, "theta", "θ", "rad"),
        CostChannel("kappa", 1.0, "kappa", "κ", "1/m"),
        CostChannel("steer", 1.0, "steer", "δ", "rad", optional=True),
    ),
    series={"d": 0, "theta": 1, "kappa": 2, "steer": 3},
    backends={"numpy": "lattune_stanley.controller:BACKEND"},
    default_backend="numpy",
    settings=StanleySettings,
    checks="lattune_stanley.checks:checks",
    schedules=False,
    settings_section="stanley",
    parameter_file="lattune_stanley.param_file:FORMAT",
    backend_help={"numpy": "plain NumPy, a sample a step; gradients by finite differences"},
    units=UNITS,
    setting_labels={
        "wheelbase": "L [m]",
        "max_steer": "|δ| max [rad]",
        "steer_tau": "τ steering [s]",
        "steer_delay": "dead time [s]",
    },
)

__all__ = ["COMPONENT", "StanleySettings"]

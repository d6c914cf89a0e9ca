"""The paper's lateral planner as a component: the linear time-varying MPC of
:mod:`.planner` (CasADi reference) and :mod:`.fast` (compiled), state [d, θ, κ, κ̇],
input κ̈, five weights p = [w_d, w_θ, w_κ, w_κ̇, w_u]; its settings (:mod:`.settings`),
its closed-loop step (:mod:`.loop`), its checks (:mod:`.checks`) and the envelope its
fast kernel is exact in (:mod:`.envelope`)."""

from __future__ import annotations

import numpy as np

from ..api import Component, CostChannel
from .settings import HELD_DEFAULT, P0, P_MAX, P_MIN, WEIGHT_NAMES, PlannerSettings

# The paper's Q_J = diag(1, 1, 1, 1e-8) on [d, θ, κ, κ̇] against [d, θ, κ, 0] recorded.
CHANNELS: tuple[CostChannel, ...] = (
    CostChannel("d", 1.0, "d", "d", "m"),
    CostChannel("theta", 1.0, "theta", "θ", "rad"),
    CostChannel("kappa", 1.0, "kappa", "κ", "1/m"),
    CostChannel("kappa_dot", 1e-8, None, "κ̇", "1/(m·s)"),
)
Q_J = np.array([c.weight for c in CHANNELS])

COMPONENT = Component(
    name="paper_mpc",
    summary="the paper's lateral MPC planner (states d, θ, κ, κ̇; input κ̈)",
    weight_names=WEIGHT_NAMES,
    p0=P0,
    p_min=P_MIN,
    p_max=P_MAX,
    held_default=HELD_DEFAULT,
    channels=CHANNELS,
    backends={
        "casadi": "lattune_core.components.paper_mpc.planner",
        "fast": "lattune_core.components.paper_mpc.fast",
    },
    default_backend="fast",
    settings=PlannerSettings,
    checks="lattune_core.components.paper_mpc.checks:checks",
    matches="lattune_core.components.paper_mpc.matching:matches",
    series={"d": 0, "theta": 1, "kappa": 2, "kappa_dot": 3},
    settings_section="planner",
    warmup="lattune_core.components.paper_mpc.warm:warmup",
    step_model="lattune_core.components.paper_mpc.filter:MODEL",
    envelope="lattune_core.components.paper_mpc.envelope:envelope_warnings",
    setting_labels={
        "horizon": "N (horizon)",
        "ts": "Ts [s]",
        "x_min": "x_min d,θ,κ,κ̇",
        "x_max": "x_max d,θ,κ,κ̇",
        "u_min": "u_min",
        "u_max": "u_max",
        "soft_penalty": "soft penalty",
    },
    backend_help={
        "fast": "the compiled kernel (numba), exact sensitivities",
        "casadi": "the reference (CasADi QP per step), slow",
    },
)

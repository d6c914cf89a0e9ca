"""The paper's lateral planner as a component: the linear time-varying MPC of
:mod:`lattune_core.planner` (CasADi reference) and :mod:`lattune_core.fast` (compiled),
state [d, θ, κ, κ̇], input κ̈, five weights p = [w_d, w_θ, w_κ, w_κ̇, w_u]."""

from __future__ import annotations

from ..settings import HELD_DEFAULT, P0, P_MAX, P_MIN, WEIGHT_NAMES
from . import Component

COMPONENT = Component(
    name="paper_mpc",
    summary="the paper's lateral MPC planner (states d, θ, κ, κ̇; input κ̈)",
    weight_names=WEIGHT_NAMES,
    p0=P0,
    p_min=P_MIN,
    p_max=P_MAX,
    held_default=HELD_DEFAULT,
)

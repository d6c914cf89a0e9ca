"""The vehicle's lateral model in path coordinates.

State x = [d, θ, κ, κ̇], input u = κ̈, disturbance z = θ_r (reference heading at
the base point). Continuous time: ḋ = v(θ − θ_r), θ̇ = vκ, κ̇ = κ̇, κ̈ = u. Over a
step T with v and z held, the exact discretisation is x⁺ = A x + B u + E z.
"""

from __future__ import annotations

import numpy as np

N_STATES = 4


def continuous(v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A_c, B_c, E_c of ẋ = A_c x + B_c u + E_c z at speed v."""
    a = np.array(
        [[0.0, v, 0.0, 0.0], [0.0, 0.0, v, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]]
    )
    b = np.array([0.0, 0.0, 0.0, 1.0])
    e = np.array([-v, 0.0, 0.0, 0.0])
    return a, b, e


def discretize(v: float, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, B, E of the exact zero-order-hold discretisation over T (closed form)."""
    v2 = v * v
    a = np.array(
        [
            [1.0, v * T, v2 * T**2 / 2, v2 * T**3 / 6],
            [0.0, 1.0, v * T, v * T**2 / 2],
            [0.0, 0.0, 1.0, T],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    b = np.array([v2 * T**4 / 24, v * T**3 / 6, T**2 / 2, T])
    e = np.array([-v * T, 0.0, 0.0, 0.0])
    return a, b, e

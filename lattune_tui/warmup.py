"""Compile (or load from numba's cache) the fast planner before the first run needs it.

The first run after installation would otherwise wait about 30 s for numba;
started when the app starts, that happens while the user looks at the drive
summary and the set-up. Every compiled entry point a tuner uses is called once,
on a tiny straight drive made here, so no tuner compiles anything later.
"""

from __future__ import annotations

import numpy as np

from lattune_core import P0, PlannerSettings, ReferencePath
from lattune_core.io import drive_from_arrays


def compile_fast_planner() -> None:
    """Call each compiled function of the fast backend once (seconds on a cold cache)."""
    from lattune_core import fast  # numba loads here, off the UI thread

    t = np.arange(0.0, 2.0, 0.1)
    v = np.full_like(t, 10.0)
    straight = ReferencePath(np.array([0.0, 200.0]), np.zeros(2), np.zeros(2))
    drive = drive_from_arrays(
        t, v * t, v, 0.2 - 0.01 * t, np.zeros_like(t), np.zeros_like(t), straight
    )
    settings = PlannerSettings()
    fast.run_with_sensitivities(drive, settings, P0)
    fast.run_many(drive, settings, np.stack([P0, 2 * P0]), threads=1)
    fast.step(drive, settings, 0, np.zeros((2, 4)), np.stack([P0, P0]))

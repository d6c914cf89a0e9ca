"""Compile (or load from numba's cache) the fast planner's kernels before a run needs them.

The first run after installation would otherwise wait about 30 s for numba. Every
compiled entry point a tuner uses is called once on a tiny straight drive made here,
so no tuner compiles anything later (the app calls it off the UI thread, Dask workers
when they start).
"""

from __future__ import annotations

import numpy as np

from ...drive import straight_drive
from .settings import P0, PlannerSettings


def warmup() -> None:
    """Call each compiled function of the fast backend once (seconds on a cold cache)."""
    from . import fast  # numba loads here

    drive, settings = straight_drive(20), PlannerSettings()
    fast.run_with_sensitivities(drive, settings, P0)
    fast.run_many(drive, settings, np.stack([P0, 2 * P0]), threads=1)
    fast.step(drive, settings, 0, np.zeros((2, 4)), np.stack([P0, P0]))

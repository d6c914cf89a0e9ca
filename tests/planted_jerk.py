"""The planted drive of the limit and objective tests: a driver whose imitation-optimal
weights jerk above 1.85 m/s³, and its one-weight tuning problem."""

from __future__ import annotations

import dataclasses

import numpy as np

from lattune_bench.samples import SensorNoise, clothoid_road, planted_drive
from lattune_core.components.paper_mpc.settings import weight_bounds
from lattune_core.drive import DriveLog
from lattune_core.limits import Limit
from lattune_core.problem import TuningProblem

from conftest import fastest_backend

PLANTED = np.array([0.5, 0.5, 0.005, 0.05, 5e-4])  # the driver's weights
HELD = ("w_theta", "w_kappa", "w_kappa_dot", "w_u")  # w_d alone is tuned
JERK = 1.85  # m/s³: the imitation optimum's lateral jerk is 2.0


def jerky_drive(offset: float = 0.2) -> DriveLog:
    """The planner with :data:`PLANTED` weights taking 0.2 m of offset (``offset``) out at
    15 m/s on a straight road, recorded with sensor noise: the weights that imitate it best
    jerk at about 2 m/s³, above :data:`JERK`."""
    t = np.arange(300) * 0.1
    drive, _ = planted_drive(
        clothoid_road([(1000.0, 0.0)]), t, (15.0, []), offset, PLANTED,
        SensorNoise(white=(0.005, 0.0005, 3e-5)), np.random.default_rng(3),
        backend=fastest_backend(),
    )  # fmt: skip
    return drive


def problem_on(drive: DriveLog, *limits: Limit) -> TuningProblem:
    """w_d alone tuned, from 0.2 (the others at the planted values), within ``limits``."""
    start = PLANTED.copy()
    start[0] = 0.2
    bounds = dataclasses.replace(weight_bounds(), p0=start)
    return TuningProblem(drive, backend=fastest_backend(), bounds=bounds, held=HELD, limits=limits)

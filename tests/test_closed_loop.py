"""The closed loop says once where the horizon runs past the end of the reference."""

import numpy as np

from lattune_core import ReferencePath, closed_loop
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.io import drive_from_arrays


def test_horizon_past_the_reference_end_is_noted_once() -> None:
    n = 100
    t = np.arange(n) * 0.1
    v = np.full(n, 10.0)
    s = 5.0 + v * t  # the drive ends at s = 104 m, the reference at 110 m
    ref = ReferencePath(np.array([0.0, 110.0]), np.zeros(2), np.zeros(2))
    drive = drive_from_arrays(t, s, v, np.zeros(n), np.zeros(n), np.zeros(n), ref)
    run = closed_loop(drive, PlannerSettings(), P0, backend="casadi")
    notes = [note for note in run.notes if "past the end of the reference" in note]
    # the horizon reaches 10 m/s · 20 · 0.3 s = 60 m ahead: past 110 m from s > 50 m, sample 46
    assert notes == [
        "the planner's horizon runs past the end of the reference from sample 46 (t = 4.60 s); "
        "the reference is extended straight there"
    ]
    assert run.ok and np.all(np.abs(run.states[:, 0]) < 1e-9)

"""What the node's trajectory preparation reads from the parameter file (its
TrajectoryFilteringParam and velocity filter), apart from the compiled preparation itself
(:mod:`.trajectory`), so that reading settings never loads numba."""

from __future__ import annotations

from dataclasses import dataclass

MIN_SPEED = 0.1  # m/s, calcMPCTrajectoryTime's speed floor


@dataclass(frozen=True)
class TrajectoryFilteringParam:
    """The node's TrajectoryFilteringParam and velocity filter (the param file's keys)."""

    traj_resample_dist: float = 0.1
    enable_path_smoothing: bool = False
    path_filter_moving_ave_num: int = 25
    curvature_smoothing_num_traj: int = 15
    curvature_smoothing_num_ref_steer: int = 15
    acceleration_limit: float = 2.0  # mpc_acceleration_limit
    velocity_time_constant: float = 0.3  # mpc_velocity_time_constant

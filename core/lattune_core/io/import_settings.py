"""How a ROS 2 bag becomes a drive: the import's settings and the message types of each role,
apart from the importer.

A module of its own so that a config (and the app's set-up and bag screens) can hold and
check them without loading rosbags, SciPy and the MCAP reader that :mod:`.ros2` needs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COVARIANCE = "geometry_msgs/msg/PoseWithCovarianceStamped"
PATH = "nav_msgs/msg/Path"
TRAJECTORY = "autoware_planning_msgs/msg/Trajectory"
TRAJECTORY_AUTO = "autoware_auto_planning_msgs/msg/Trajectory"
STEERING = "autoware_vehicle_msgs/msg/SteeringReport"
STEERING_AUTO = "autoware_auto_vehicle_msgs/msg/SteeringReport"
# Autoware's command to the vehicle: with a steering report, it identifies the actuator
CONTROL = "autoware_control_msgs/msg/Control"
# Per role, the accepted types by rank: a lower rank is preferred, equal ranks are ambiguous.
ROLE_TYPES: dict[str, dict[str, int]] = {
    "pose": {ODOMETRY: 0, POSE_STAMPED: 1, POSE_COVARIANCE: 1},
    "reference": {PATH: 0, TRAJECTORY: 0, TRAJECTORY_AUTO: 0},
    "steering": {STEERING: 0, STEERING_AUTO: 0},
}


@dataclass(frozen=True)
class ImportSettings:
    """How a ROS 2 bag becomes a drive; empty strings mean "detect by message type"."""

    pose_topic: str = field(
        default="", metadata={"help": "topic of the ego pose (Odometry or PoseStamped); '' detects"}
    )
    reference_topic: str = field(
        default="", metadata={"help": "topic of the reference (Path or Trajectory); '' detects"}
    )
    reference_csv: str = field(
        default="", metadata={"help": "CSV file of the reference's map points (x,y columns)"}
    )
    steering_topic: str = field(
        default="", metadata={"help": "topic of the SteeringReport; '' detects"}
    )
    curvature: Literal["yaw_rate", "steering"] = field(
        default="yaw_rate",
        metadata={"help": "curvature from yaw rate / speed, or tan(steering angle) / wheelbase"},
    )
    wheelbase: float = field(
        default=0.0, metadata={"help": "wheelbase in m, for curvature from steering"}
    )
    rate_hz: float = field(
        default=10.0, metadata={"help": "planner cycle in Hz the poses are resampled to (never up)"}
    )
    min_speed: float = field(
        default=0.5, metadata={"help": "m/s below which yaw rate / speed is no curvature"}
    )
    max_distance: float = field(
        default=20.0, metadata={"help": "m: poses farther from the reference are refused"}
    )
    smoothing: float = field(
        default=0.0,
        metadata={
            "help": "m: wavelength the reference's smoothing spline halves; 0 chooses from the data"
        },
    )
    # the loader's memory caps (LoadLimits), for every log read from an MCAP file
    max_record_mb: int = field(
        default=64, metadata={"help": "MiB one record of a log may hold (its chunks too)"}
    )
    max_decompressed_mb: int = field(
        default=1024, metadata={"help": "MiB a log's compressed chunks may decompress to"}
    )

    def __post_init__(self) -> None:
        for name in ("rate_hz", "min_speed", "max_distance", "smoothing", "wheelbase"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
                raise ValueError(f"ImportSettings.{name} must be a number ≥ 0, not {value!r}")
        for name in ("max_record_mb", "max_decompressed_mb"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"ImportSettings.{name} must be a whole number > 0, not {value!r}")
        if self.rate_hz <= 0:
            raise ValueError(f"ImportSettings.rate_hz must be positive, not {self.rate_hz!r}")
        if self.curvature not in ("yaw_rate", "steering"):
            raise ValueError(
                f"ImportSettings.curvature must be 'yaw_rate' or 'steering', not {self.curvature!r}"
            )

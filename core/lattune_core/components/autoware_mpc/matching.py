"""Which recordings are Autoware's: a ROS 2 bag with a steering report and a control command.

The importer keeps the recorded steering angle where the bag has a steering report
(``DriveLog.steer``) and, where it also holds the commanded steering, the actuator it
identified from command to report (``import_actuator_fit``): both present, the bag was
recorded on a car that Autoware's lateral controller steered.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...drive import DriveLog
from ...io.actuator import METADATA_KEY

ROS2_IMPORTER = "lattune_core.io.ros2"


def matches(drives: Sequence[DriveLog]) -> str | None:
    """The reason when every drive is such a bag, else None."""
    for d in drives:
        if d.metadata.get("importer") != ROS2_IMPORTER or d.steer is None:
            return None
        if METADATA_KEY not in d.metadata:
            return None
    return "the bag has a steering report and a control command"

"""Which recordings are the paper planner's kind: drives in lattune's own layout, and ROS 2
bags of a planner's path and the poses that followed it.

A drive written in lattune's layout (:mod:`lattune_core.io.lattune_layout`) is the planner's
own record, d, θ and κ along the reference, with no importer's metadata. A bag whose
reference is a ``nav_msgs/msg/Path`` (Nav2's ``/plan``) and which has no steering report
and no control command records a path planned and the car that followed it, the planner's
task; a bag with both is an Autoware car's, an Apollo record Apollo's.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...drive import DriveLog
from ...io.actuator import METADATA_KEY
from ...io.import_settings import PATH

ROS2_IMPORTER = "lattune_core.io.ros2"
OWN_LAYOUT = "the drive is in lattune's own layout"
PLANNED_PATH = (
    "the bag has a planner's path and the poses that followed it, "
    "no steering report or control command"
)


def _planned_path(drive: DriveLog) -> bool:
    """Whether ``drive`` was imported from a bag whose reference is a planner's Path topic
    (the import says ``/plan (nav_msgs/msg/Path, 1 message)``), with no steering report and
    no actuator fitted from a control command."""
    meta = drive.metadata
    if meta.get("importer") != ROS2_IMPORTER or drive.steer is not None or METADATA_KEY in meta:
        return False
    _, _, kind = meta.get("import_reference", "").partition(" (")
    return kind.startswith(f"{PATH},")


def _kind(drive: DriveLog) -> str | None:
    if "importer" not in drive.metadata:
        return OWN_LAYOUT
    return PLANNED_PATH if _planned_path(drive) else None


def matches(drives: Sequence[DriveLog]) -> str | None:
    """The reason when every drive is of the planner's kind (each reason once), else None."""
    reasons = [_kind(d) for d in drives]
    if None in reasons:
        return None
    return "; ".join(dict.fromkeys(r for r in reasons if r is not None))

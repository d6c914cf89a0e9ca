"""Import a drive from a ROS 2 bag, by role: which topics (:mod:`.roles`), their messages
decoded (:mod:`.decode`), the reference snapshots stitched (:mod:`.stitch`), the motion
from the poses (:mod:`.kinematics`), and the drive assembled (:mod:`.importer`)."""

from .decode import _Decoder
from .importer import (
    REFERENCE_STEP_M,
    REVERSING_SPEED,
    _Poses,
    drive_reference,
    import_bag,
    import_drive,
    read_reference_csv,
)
from .kinematics import SG_MIN_HALF, SG_ORDER, PoseKinematics, pose_kinematics, resample
from .roles import ROLE_OPTION, Roles, Topic, bag_topics, detect_roles
from .stitch import Stitcher

__all__ = [
    "REFERENCE_STEP_M",
    "REVERSING_SPEED",
    "ROLE_OPTION",
    "SG_MIN_HALF",
    "SG_ORDER",
    "PoseKinematics",
    "Roles",
    "Stitcher",
    "Topic",
    "_Decoder",
    "_Poses",
    "bag_topics",
    "detect_roles",
    "drive_reference",
    "import_bag",
    "import_drive",
    "pose_kinematics",
    "read_reference_csv",
    "resample",
]

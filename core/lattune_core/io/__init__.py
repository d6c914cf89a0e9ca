"""Reading and writing drives: one ``load`` for every kind of log.

- :mod:`.mcap_container`: MCAP records, chunks, limits and damage;
- :mod:`.lattune_layout`: lattune's own layout (Frenet samples, JSON);
- :mod:`.ros2`: a ROS 2 bag (poses and a reference path), projected into a drive;
- :mod:`.projection`: the geometry of that projection, on arrays;
- :mod:`.validate`: the rules every drive satisfies, and its validated constructor;
- :mod:`.write`: writing a drive in the lattune layout;
- :mod:`.load`: sniffing a file and choosing the reader.
"""

from .lattune_layout import load_drive_log, load_drive_segments
from .load import LogInfo, inspect, load
from .mcap_container import LoadLimits, file_sha256
from .ros2 import ImportSettings
from .validate import build_drive, drive_from_arrays
from .write import write_drive_log

__all__ = [
    "ImportSettings",
    "LoadLimits",
    "LogInfo",
    "build_drive",
    "drive_from_arrays",
    "file_sha256",
    "inspect",
    "load",
    "load_drive_log",
    "load_drive_segments",
    "write_drive_log",
]

"""Write the Autoware MPC example bag: ``python scripts/make_autoware_sample.py [--out DIR]``.

A rosbag2 directory (metadata.yaml and one MCAP file) written by rosbags' rosbag2 writer:
Autoware's lateral MPC (lattune's NumPy reference of mpc.cpp) with planted weights driving
a town road through the delay_lag plant of Autoware's sample vehicle, recorded with sensor
noise as /localization/kinematic_state, trajectory snapshots,
/vehicle/status/steering_status and /control/command/control_cmd; see
``lattune_bench.samples_autoware``. The same inputs give the same bytes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lattune_bench.samples_autoware import write_autoware_sample
from lattune_core.io import file_sha256


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("ros2_bags"))
    parser.add_argument("--duration", type=float, default=40.0, help="seconds of driving")
    args = parser.parse_args()
    path = write_autoware_sample(args.out, args.duration)
    print(f"{path}  {path.stat().st_size} bytes  sha256 {file_sha256(path)}")


if __name__ == "__main__":
    main()

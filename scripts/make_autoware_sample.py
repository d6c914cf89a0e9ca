"""Write the Autoware MPC example bag: ``python scripts/make_autoware_sample.py [--out DIR]``.

``--sample`` writes the small bag shipped in ``sample_logs/autoware_mpc`` instead (15 s,
about 0.5 MB); ``tests/test_sample_bags.py`` checks that it is what this makes.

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

from lattune_bench.samples_autoware import SHIPPED_S, write_autoware_sample
from lattune_core.io import file_sha256

SAMPLE_LOGS = Path(__file__).resolve().parents[1] / "sample_logs"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("ros2_bags"))
    parser.add_argument("--duration", type=float, default=40.0, help="seconds of driving")
    parser.add_argument(
        "--sample",
        action="store_true",
        help=f"the shipped bag: {SHIPPED_S:g} s into {SAMPLE_LOGS} (--out and --duration unused)",
    )
    args = parser.parse_args()
    if args.sample:
        args.out, args.duration = SAMPLE_LOGS, SHIPPED_S
    path = write_autoware_sample(args.out, args.duration)
    print(f"{path}  {path.stat().st_size} bytes  sha256 {file_sha256(path)}")


if __name__ == "__main__":
    main()

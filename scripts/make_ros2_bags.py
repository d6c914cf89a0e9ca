"""Write the example ROS 2 bags: ``python scripts/make_ros2_bags.py [--out DIR] [--tracks DIR]``.

Each bag is a rosbag2 directory (metadata.yaml and one MCAP file) written by
rosbags' rosbag2 writer from a drive simulated along a real circuit; see
``lattune_bench.samples_ros2``. The same inputs give the same bytes. ``--sample`` writes
only the Nav2 bag shipped in ``sample_logs/nav2_twin`` (and the circuits' licence beside
it); ``tests/test_sample_bags.py`` checks that it is what this makes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lattune_bench.samples_ros2 import write_nav2_sample, write_sample_bags
from lattune_core.io import file_sha256

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("ros2_bags"))
    parser.add_argument(
        "--tracks", type=Path, default=ROOT.parent / "shared" / "data" / "racetracks" / "tracks"
    )
    parser.add_argument(
        "--sample",
        action="store_true",
        help=f"only the shipped Nav2 bag, into {ROOT / 'sample_logs'} (--out unused)",
    )
    args = parser.parse_args()
    if args.sample:
        paths = [write_nav2_sample(ROOT / "sample_logs", args.tracks)]
    else:
        paths = write_sample_bags(args.out, args.tracks)
    for path in paths:
        print(f"{path}  {path.stat().st_size} bytes  sha256 {file_sha256(path)}")


if __name__ == "__main__":
    main()

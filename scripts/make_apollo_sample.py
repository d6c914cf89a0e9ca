"""Write the Apollo LQR example record: ``python scripts/make_apollo_sample.py [--out DIR]``.

A cyber record written by cyber_record's writer: Apollo's lateral LQR (lattune's NumPy
reference of lat_controller.cc) with planted ``matrix_q`` and gain-scheduler ratios driving
a weaving road from 4 to 25 m/s on the dynamic bicycle behind the MKZ's steering latency,
recorded with sensor noise as /apollo/localization/pose, /apollo/canbus/chassis and
/apollo/planning; see ``lattune_core.components.apollo_lqr.sample_record``. The same
inputs give the same bytes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lattune_core.components.apollo_lqr.sample_record import DURATION_S, write_apollo_sample
from lattune_core.io import file_sha256


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("sample_logs"))
    parser.add_argument("--duration", type=float, default=DURATION_S, help="seconds of driving")
    args = parser.parse_args()
    path = write_apollo_sample(args.out, args.duration)
    print(f"{path}  {path.stat().st_size} bytes  sha256 {file_sha256(path)}")


if __name__ == "__main__":
    main()

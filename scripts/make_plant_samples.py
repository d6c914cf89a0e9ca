"""Write the speed-schedule campaign and the delay-plant drive:
``python scripts/make_plant_samples.py [--out DIR]``.

``DIR/scheduled/``: three drives of the planner whose weights change with speed
(knots 5, 15, 27 m/s), 3–12, 10–20 and 15–30 m/s, with a manifest; ``DIR/delay_drive.mcap``:
the planner behind a 0.08 s dead time and a 0.1 s lag (see the README).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lattune_bench.samples_plants import write_plant_samples


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("plant_samples"), help="output directory")
    args = parser.parse_args(argv)
    for path in write_plant_samples(args.out):
        print(path)


if __name__ == "__main__":
    main()

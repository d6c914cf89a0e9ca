"""Write the example campaign: ``python scripts/make_campaign.py [--out DIR]``.

Six drives of the planner with one weight set (sensor noise added) on random
roads, two per day, and a ``manifest.toml`` naming each drive's day as its group
and the third day's drives as validation (see the README's campaign example).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lattune_bench.samples import write_planted_campaign


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("campaign"), help="output directory")
    args = parser.parse_args(argv)
    print(write_planted_campaign(args.out))


if __name__ == "__main__":
    main()

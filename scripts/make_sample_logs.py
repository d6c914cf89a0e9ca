"""Regenerate the sample drive logs: ``python scripts/make_sample_logs.py [--out DIR]``.

The logs are pure functions of fixed seeds (see :mod:`lattune_bench.samples`), so
running this again gives the same bytes; ``tests/test_sample_logs.py`` checks that.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lattune_bench.samples import write_sample_logs
from lattune_core.io import file_sha256

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "sample_logs"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})"
    )
    args = parser.parse_args(argv)
    for path in write_sample_logs(args.out):
        print(f"{path}  {path.stat().st_size} bytes  sha256 {file_sha256(path)}")


if __name__ == "__main__":
    main()

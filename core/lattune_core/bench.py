"""``python -m lattune_core.bench``: the old name of the benchmark suite, kept working.

The suite is a tool beside the engine, in ``lattune_bench`` (``python -m lattune_bench``),
installed with the repository's root package; an engine installed alone has no benchmark.
"""

from __future__ import annotations

import sys


def main() -> None:
    try:
        from lattune_bench.suite import main as suite
    except ImportError:
        sys.exit("the benchmark is lattune_bench, installed with the repository: pip install -e .")
    suite()


if __name__ == "__main__":
    main()

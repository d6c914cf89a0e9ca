"""``python -m lattune_bench``: the benchmark suite (see :mod:`lattune_bench.suite`)."""

from lattune_bench.suite import main

main()

"""lattune's benchmarks and sample-drive generators: tools around the engine, not part of it.

``python -m lattune_bench`` runs the benchmark (:mod:`.suite`); the ``samples*`` modules
make the sample logs that ``scripts/`` writes and the tests and benchmarks drive.
"""

import lattune_tui  # noqa: F401  (first: one BLAS thread per process, as the app runs)

"""lattune's terminal app: tune a lateral MPC planner's weights from a drive log, keyboard only."""

import os

# One BLAS thread per process, unless the user chose otherwise. lattune runs its closed
# loops in parallel itself (threads, Dask workers); OpenBLAS's pool on top of that only
# spins: on two cores it doubled the CPU time of NumPy-heavy runs for the same result.
# Read once, when NumPy first loads, so before anything imports it; a local Dask
# cluster's worker processes inherit it.
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")
if not any(os.environ.get(name) for name in BLAS_THREADS):
    os.environ["OPENBLAS_NUM_THREADS"] = "1"

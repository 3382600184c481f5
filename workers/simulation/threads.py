"""One BLAS/OpenMP thread per process, fixed before numpy loads.

Reductions then always run in the same order (so results are bit-identical wherever a job runs),
and processes on N cores do not oversubscribe them: an idle OpenBLAS thread pool spins, and in the
coordinator it would take CPU from the workers.
"""

import os


def pin_single_thread() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"

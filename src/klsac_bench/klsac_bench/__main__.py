"""``python -m klsac_bench`` (see :mod:`klsac_bench.cli`)."""

from __future__ import annotations

if __name__ == "__main__":
    import os
    import sys

    # One BLAS thread per process (workers inherit it): on 2 cores a multi-threaded
    # OpenBLAS made the LS2BR solves 10-50x slower. Must be set before numpy loads.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    from klsac_bench.cli import main

    sys.exit(main())

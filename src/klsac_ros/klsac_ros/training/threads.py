"""Thread limits of the numeric libraries inside a node.

numpy's bundled OpenBLAS starts one thread per core. On this 2-core machine, shared with
other processes, a multi-threaded 256 x 256 ``numpy.linalg.solve`` (the dual LS²BR solve)
took ~55 ms against ~4 ms single-threaded: the critic update of the trainer was >10x
slower. ``OPENBLAS_NUM_THREADS`` only works before numpy is imported, so the limit is set
at run time through OpenBLAS's own ``*_set_num_threads`` (what ``threadpoolctl`` does).
"""

from __future__ import annotations

import ctypes
from pathlib import Path

__all__ = ["limit_blas_threads", "limit_threads"]

_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)


def _loaded_blas_libraries() -> list[str]:
    try:
        lines = Path("/proc/self/maps").read_text().splitlines()
    except OSError:
        return []
    paths = {line.split()[-1] for line in lines if "openblas" in line.lower() and line.split()[-1].startswith("/")}
    return sorted(paths)


def limit_blas_threads(n: int) -> int:
    """Set the thread count of every loaded OpenBLAS to ``n``; returns how many were set.

    Import numpy first (the library must be loaded). Unknown BLAS builds are left alone.
    """
    import numpy  # noqa: F401 - loads the bundled OpenBLAS

    done = 0
    for path in _loaded_blas_libraries():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _SETTERS:
            fn = getattr(lib, name, None)
            if fn is not None:
                fn(int(n))
                done += 1
                break
    return done


def limit_threads(torch_threads: int, blas_threads: int) -> None:
    """``torch.set_num_threads`` and :func:`limit_blas_threads` in one call."""
    import torch

    torch.set_num_threads(int(torch_threads))
    limit_blas_threads(int(blas_threads))

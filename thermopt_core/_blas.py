"""Keep BLAS single-threaded: thermopt's matrices are small (tens of rows), and a threaded BLAS
on a busy machine makes each small product wait for its threads (benchmarks/profiles.py measured
a 30-knot spline solve at ~520 ms with the default threads against ~53 ms with one)."""

from __future__ import annotations

import functools
from contextlib import AbstractContextManager

from threadpoolctl import ThreadpoolController

__all__ = ["single_threaded_blas"]


@functools.cache
def _controller() -> ThreadpoolController:
    """The thread pools loaded at the first call, found once (a scan of the process's libraries
    costs ~0.5 ms; NumPy and SciPy load their BLAS on import, before any solve)."""
    return ThreadpoolController()


def single_threaded_blas() -> AbstractContextManager:
    """A context in which BLAS libraries (OpenBLAS, MKL) use one thread."""
    return _controller().limit(limits=1, user_api="blas")

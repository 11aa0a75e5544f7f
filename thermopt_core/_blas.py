"""Keep BLAS single-threaded: thermopt's matrices are small (tens of rows), and a threaded BLAS
on a busy machine makes each small product wait for its threads (benchmarks/profiles.py measured
a 30-knot spline solve at ~520 ms with the default threads against ~53 ms with one)."""

from __future__ import annotations

from contextlib import AbstractContextManager

from threadpoolctl import threadpool_limits

__all__ = ["single_threaded_blas"]


def single_threaded_blas() -> AbstractContextManager:
    """A context in which BLAS libraries (OpenBLAS, MKL) use one thread."""
    return threadpool_limits(limits=1, user_api="blas")

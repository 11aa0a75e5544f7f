"""Where the expensive, independent pieces of a computation run: in-process, local processes, or a cluster.

An :class:`Executor` maps a module-level function over picklable items and returns the results in the
items' order. Every implementation calls the function under :func:`~thermopt_core._blas.single_threaded_blas`
on the worker side (thermopt's matrices are small; a threaded BLAS only makes them wait for their threads).

* :class:`LocalExecutor` — serial in this process (``max_workers`` None or 1), or a
  :class:`concurrent.futures.ProcessPoolExecutor` of *spawned* processes (no fork: the workers start clean,
  whatever threads the parent runs; scripts that use it must guard their entry point with
  ``if __name__ == "__main__":``).
* :class:`DaskExecutor` — a ``dask.distributed`` client, on a scheduler at ``address`` or on a
  ``LocalCluster`` it owns.
* :class:`RayExecutor` — ``ray.init(address)``; ``None`` starts a local Ray.

Workers of a cluster need the same thermopt version (and numpy, scipy, pinocchio) installed as the caller:
the items are pickled references to thermopt's classes, not code. dask and ray are optional
(``pip install "thermopt[cluster]"``) and imported only by their executors.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from types import TracebackType
from typing import Any, Literal, Protocol, Self, TypeVar, runtime_checkable

from ._blas import single_threaded_blas
from .errors import InvalidInput

__all__ = [
    "DaskExecutor",
    "Executor",
    "ExecutorKind",
    "LocalExecutor",
    "RayExecutor",
    "Submitted",
    "make_executor",
]

T = TypeVar("T")
R = TypeVar("R")
ExecutorKind = Literal["local", "dask", "ray"]
EXECUTOR_KINDS: tuple[str, ...] = ("local", "dask", "ray")


@runtime_checkable
class Executor(Protocol):
    """Maps ``fn`` over ``items``, results in their order; ``fn`` is module-level, it, the items and the
    results are picklable. Use as a context manager, or call :meth:`close`."""

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> list[R]: ...

    def close(self) -> None: ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None: ...


def call_single_threaded(fn: Callable[[T], R], item: T) -> R:
    """``fn(item)`` with single-threaded BLAS: what every executor runs on its workers."""
    with single_threaded_blas():
        return fn(item)


def call_single_threaded_args(fn: Callable[..., R], args: tuple) -> R:
    """``fn(*args)`` with single-threaded BLAS (what :meth:`submit` runs on a worker)."""
    with single_threaded_blas():
        return fn(*args)


@dataclass(frozen=True)
class Submitted:
    """A task submitted to a cluster: ``done()`` without blocking, ``result()`` (raises its error)."""

    done: Callable[[], bool]
    result: Callable[[], Any]


class _SingleThreaded:
    """A picklable ``fn`` wrapped by :func:`call_single_threaded` (``ProcessPoolExecutor.map`` and dask take
    a one-argument callable)."""

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn

    def __call__(self, item: Any) -> Any:
        return call_single_threaded(self.fn, item)


class _ContextManager:
    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


def _check_workers(max_workers: int | None) -> int | None:
    if max_workers is not None and not (isinstance(max_workers, int) and max_workers >= 1):
        raise InvalidInput(f"max_workers: must be an integer >= 1 or None, got {max_workers!r}")
    return max_workers


class LocalExecutor(_ContextManager):
    """Serial in-process (``max_workers`` None or 1) or a pool of ``max_workers`` spawned processes.

    The pool starts on the first :meth:`map` and lives until :meth:`close`.
    """

    def __init__(self, max_workers: int | None = None) -> None:
        self.max_workers = _check_workers(max_workers)
        self._pool: ProcessPoolExecutor | None = None
        self._closed = False

    @property
    def parallel(self) -> bool:
        return self.max_workers is not None and self.max_workers > 1

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> list[R]:
        if self._closed:
            raise RuntimeError("executor: closed")
        items = list(items)
        if not self.parallel or len(items) <= 1:
            return [call_single_threaded(fn, item) for item in items]
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.max_workers, mp_context=get_context("spawn"))
        return list(self._pool.map(_SingleThreaded(fn), items))

    def close(self) -> None:
        self._closed = True
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __repr__(self) -> str:
        return f"LocalExecutor(max_workers={self.max_workers})"


def _missing(package: str, exc: ImportError) -> ImportError:
    pip = {"dask": 'pip install "dask[distributed]"', "ray": "pip install ray"}[package]
    return ImportError(
        f"executor: the {package} executor needs the optional package {package!r}, which is not installed "
        f'({exc}); install it with `{pip}` or `pip install "thermopt[cluster]"`'
    )


class DaskExecutor(_ContextManager):
    """A ``dask.distributed`` client on the scheduler at ``address`` (``tcp://host:8786``).

    ``address`` None starts a ``LocalCluster`` (processes, no dashboard; ``max_workers`` workers of one
    thread each, default: the CPU count) that this executor owns and closes with itself.
    """

    def __init__(self, address: str | None = None, max_workers: int | None = None) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:
            raise _missing("dask", exc) from exc
        self.address = address
        self._cluster = None
        if address is None:
            n = _check_workers(max_workers) or os.cpu_count() or 1
            self._cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
            )
            self.client = Client(self._cluster)
        else:
            self.client = Client(address)

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> list[R]:
        items = list(items)
        if not items:
            return []
        # pure=False: no hashing of the (array-laden) items to build task keys; every call is its own task.
        futures = self.client.map(call_single_threaded, [fn] * len(items), items, pure=False)
        return list(self.client.gather(futures))

    def submit(self, fn: Callable[..., R], *args: Any) -> Submitted:
        """Run ``fn(*args)`` as one task on the cluster (a long one: a whole job)."""
        future = self.client.submit(call_single_threaded_args, fn, args, pure=False)
        return Submitted(done=future.done, result=lambda: future.result())

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __repr__(self) -> str:
        return f"DaskExecutor(address={self.address!r})"


class RayExecutor(_ContextManager):
    """Tasks on Ray: ``ray.init(address)`` (``"ray://head:10001"`` through Ray Client, which needs
    ``ray[client]``; ``"head:6379"`` or ``"auto"`` from a node of the cluster); ``address`` None starts a new
    local Ray (``max_workers`` CPUs, default all) that :meth:`close` shuts down. A Ray already initialised in
    this process is used as it is and left running on close."""

    def __init__(self, address: str | None = None, max_workers: int | None = None) -> None:
        try:
            import ray
        except ImportError as exc:
            raise _missing("ray", exc) from exc
        self.address = address
        self._ray = ray
        self._owned = not ray.is_initialized()
        if self._owned:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None and _check_workers(max_workers) is not None:
                kwargs["num_cpus"] = max_workers
            # "local": a new Ray of our own, even if a cluster runs on this machine (ray.init(None) would
            # join it, through RAY_ADDRESS or /tmp/ray/ray_current_cluster).
            ray.init(address="local" if address is None else address, **kwargs)
        self._remote = ray.remote(num_cpus=1)(call_single_threaded)
        self._remote_args = ray.remote(num_cpus=1)(call_single_threaded_args)

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> list[R]:
        items = list(items)
        if not items:
            return []
        fn_ref = self._ray.put(fn)
        return list(self._ray.get([self._remote.remote(fn_ref, item) for item in items]))

    def submit(self, fn: Callable[..., R], *args: Any) -> Submitted:
        """Run ``fn(*args)`` as one task on the cluster (a long one: a whole job)."""
        ref = self._remote_args.remote(fn, args)

        def done() -> bool:
            ready, _ = self._ray.wait([ref], timeout=0)
            return bool(ready)

        return Submitted(done=done, result=lambda: self._ray.get(ref))

    def close(self) -> None:
        if self._owned and self._ray.is_initialized():
            self._ray.shutdown()
        self._owned = False

    def __repr__(self) -> str:
        return f"RayExecutor(address={self.address!r})"


def make_executor(kind: ExecutorKind, address: str | None = None, max_workers: int | None = None) -> Executor:
    """The executor named by ``kind``: ``"local"`` (``max_workers`` processes; no ``address``), ``"dask"`` or
    ``"ray"`` (on the cluster at ``address``, or a local one of ``max_workers`` workers). An empty or blank
    ``address`` (an environment variable set to nothing) means None."""
    if address is not None and not address.strip():
        address = None
    if kind == "local":
        if address is not None:
            raise InvalidInput(f"address: the local executor takes no address, got {address!r}")
        return LocalExecutor(max_workers)
    if kind == "dask":
        return DaskExecutor(address, max_workers)
    if kind == "ray":
        return RayExecutor(address, max_workers)
    raise InvalidInput(f"kind: unknown executor {kind!r}, expected one of {', '.join(EXECUTOR_KINDS)}")

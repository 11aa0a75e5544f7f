"""The ask/tell bridge between a callback-driven solver and a cycle loop, with checkpoint replay.

NLopt's solvers call ``evaluate(x)`` and wait for the answer; the cell, though, is driven one
cycle at a time by its caller (a CLI loop, a service worker that may be cancelled or killed).
:class:`SolverBridge` runs :func:`~.driver.penalty_method` in a helper thread that blocks on
every evaluation: :meth:`ask` returns the next point the solver wants, :meth:`tell` gives it
the answer. On a resume, the answers of the log are replayed first; NLopt's algorithms are
deterministic, so the solver must ask for the same points bit for bit, or the run is not the
same one (:class:`ReplayMismatch`).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ThermoptError
from .driver import InnerSolverSettings, StopOptimisation, penalty_method
from .penalties import ConstraintStrategy

__all__ = ["SolverBridge", "ReplayMismatch", "SolverFinished"]


class ReplayMismatch(ThermoptError, RuntimeError):
    """A resumed solver asked for a different point than the log says: the run is not the same."""


class SolverFinished(Exception):
    """The solver has stopped asking; :attr:`SolverBridge.stop_reason` says why."""


_DONE = object()


class SolverBridge:
    """A penalty method on ``strategy`` in a helper thread, stepped by :meth:`ask` / :meth:`tell`.

    ``replay``: answers ``{"x": [...], "f": float, "c": [...]}`` already given to an earlier run
    of the same solver from the same start, fed back without reaching the caller.
    """

    def __init__(
        self,
        start: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        strategy: ConstraintStrategy,
        inner: InnerSolverSettings,
        replay: Sequence[dict[str, Any]] = (),
    ) -> None:
        self._args = (np.asarray(start, dtype=float).copy(), lower, upper, strategy, inner)
        self._replay = [dict(e) for e in replay]
        self._requests: queue.Queue = queue.Queue()
        self._answers: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self.stop_reason = ""
        self.error: BaseException | None = None

    @property
    def started(self) -> bool:
        return self._thread is not None

    def _evaluate(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        if self._replay:
            entry = self._replay.pop(0)
            if not np.array_equal(np.asarray(entry["x"]), x):
                raise ReplayMismatch(f"resume: the solver asked for {x.tolist()}, the log has {entry['x']}")
            return entry["f"], np.asarray(entry["c"], dtype=float)
        self._requests.put(x.copy())
        answer = self._answers.get()
        if answer is _DONE:
            raise StopOptimisation("cancelled")
        return answer

    def _main(self) -> None:
        start, lower, upper, strategy, inner = self._args
        try:
            res = penalty_method(self._evaluate, start, lower, upper, strategy, inner, max_evaluations=10**9)
            self.stop_reason = res.stop_reason
        except StopOptimisation as stop:
            self.stop_reason = str(stop)
        except BaseException as exc:  # surfaced to the caller by ask()
            self.error = exc
        finally:
            self._requests.put(_DONE)

    def ask(self) -> np.ndarray:
        """The next point the solver wants evaluated; :class:`SolverFinished` once it stopped
        (the solver's own exception, e.g. :class:`ReplayMismatch`, is raised instead)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._main, daemon=True)
            self._thread.start()
        x = self._requests.get()
        if x is _DONE:
            if self.error is not None:
                raise self.error
            raise SolverFinished(self.stop_reason or "solver finished")
        if not np.all(np.isfinite(x)):
            # (a solver fed an absurd measured value can step to NaN: the run must end with its
            # best point and a reason, not fail building a command from it)
            self.stop_reason = f"the solver asked for a point that is not finite ({np.asarray(x).tolist()})"
            raise SolverFinished(self.stop_reason)
        return x

    def tell(self, f: float, c: np.ndarray, feasible: bool = False, screened: bool = False) -> None:
        """The answer for the point :meth:`ask` returned last (``feasible``, ``screened``: unused,
        the penalty method judges by ``c`` itself)."""
        self._answers.put((float(f), np.asarray(c, dtype=float)))

    def close(self) -> None:
        """Stop the helper thread (the solver sees a cancellation at its pending evaluation)."""
        if self._thread is not None and self._thread.is_alive():
            self._answers.put(_DONE)
            self._thread.join(timeout=10)

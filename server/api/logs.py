"""Rate-limited logging: a fault that repeats (a full disk, a frozen store) is logged once per period."""

from __future__ import annotations

import logging
import threading
import time

__all__ = ["RateLimitedLog"]


class RateLimitedLog:
    """``error(key, msg, *args)`` logs the first time ``key`` is seen in each ``period_s``; the next
    line for that key says how many were suppressed in between. Thread-safe."""

    def __init__(self, logger: logging.Logger, period_s: float = 60.0, clock=time.monotonic) -> None:
        self.logger, self.period_s, self.clock = logger, period_s, clock
        self._last: dict[str, tuple[float, int]] = {}
        self._lock = threading.Lock()

    def _admit(self, key: str) -> int | None:
        """None to stay quiet, else how many lines of ``key`` were suppressed before this one."""
        now = self.clock()
        with self._lock:
            last, suppressed = self._last.get(key, (-float("inf"), 0))
            if now - last < self.period_s:
                self._last[key] = (last, suppressed + 1)
                return None
            self._last[key] = (now, 0)
            if len(self._last) > 1000:  # keys are causes, not requests; keep the table bounded
                self._last = {k: v for k, v in self._last.items() if now - v[0] < self.period_s}
            return suppressed

    def log(self, level: int, key: str, msg: str, *args, exc_info: bool = False) -> bool:
        suppressed = self._admit(key)
        if suppressed is None:
            return False
        if suppressed:
            msg += f" (and {suppressed} more like it in the last {self.period_s:g} s)"
        self.logger.log(level, msg, *args, exc_info=exc_info)
        return True

    def error(self, key: str, msg: str, *args, exc_info: bool = False) -> bool:
        return self.log(logging.ERROR, key, msg, *args, exc_info=exc_info)

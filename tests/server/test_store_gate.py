"""The store gate: calls queue under ordinary load, a stuck store answers StoreUnavailable in bounded time."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from server.api.deps import ConnectionPool, StoreGate
from server.store.database import open_database
from server.store.errors import StoreUnavailable


@pytest.fixture
def pool(tmp_path):
    open_database(tmp_path / "g.db", create=True).close()
    p = ConnectionPool(tmp_path / "g.db")
    yield p
    p.close()


def test_calls_queue_under_load(pool):
    gate = StoreGate(pool, threads=2, timeout_s=5.0)

    def work(db, k):
        time.sleep(0.01)
        return db.execute("SELECT ?", [k]).fetchone()[0]

    async def main():
        return await asyncio.gather(*(gate.run(work, k) for k in range(40)))

    try:
        assert asyncio.run(main()) == list(range(40))
    finally:
        gate.close()


def test_a_stuck_store_is_unavailable_in_bounded_time(pool):
    gate = StoreGate(pool, threads=2, timeout_s=0.2)
    release = threading.Event()

    def stuck(db):
        release.wait(10)

    async def main():
        t0 = time.monotonic()
        for _ in range(2):  # both threads stuck: each caller gets its 503 after the timeout
            with pytest.raises(StoreUnavailable):
                await gate.run(stuck)
        assert time.monotonic() - t0 < 1.0
        await asyncio.sleep(0.25)
        t1 = time.monotonic()
        with pytest.raises(StoreUnavailable, match="store threads"):
            await gate.run(lambda db: 1)  # refused at once, not queued behind them
        assert time.monotonic() - t1 < 0.15  # not the 0.2 s a queued call would wait

    try:
        asyncio.run(main())
    finally:
        release.set()
        gate.close()

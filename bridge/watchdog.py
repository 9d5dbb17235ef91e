"""Deadlines for blocking client calls: the Niryo clients' sockets block without a timeout once connected, so
every call runs in a worker thread and the caller waits at most ``timeout_s``. A call that overruns is
abandoned (its thread is left to die with the closed connection) and a fresh worker serves the next call."""
from __future__ import annotations

import concurrent.futures as cf


class Overrun(Exception):
    """The call did not finish within its deadline."""


class Watchdog:
    def __init__(self, name: str):
        self.name = name
        self._pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)

    def call(self, fn, *args, timeout_s: float):
        future = self._pool.submit(fn, *args)
        try:
            return future.result(timeout=timeout_s)
        except cf.TimeoutError:
            self.reset()
            raise Overrun(f"no answer within {timeout_s:.1f} s") from None

    def reset(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix=self.name)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

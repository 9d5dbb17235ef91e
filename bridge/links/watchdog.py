"""Deadlines for blocking client calls: the Niryo clients' sockets block without a timeout once connected, so
every call runs in a worker thread and the caller waits at most ``timeout_s``. A call that overruns is
abandoned: its thread is a daemon, left to die with the closed connection, so it never holds the process open
at exit (a ``concurrent.futures`` worker would: the interpreter joins those before it ends)."""
from __future__ import annotations

import threading


class Overrun(Exception):
    """The call did not finish within its deadline."""


class Watchdog:
    def __init__(self, name: str):
        self.name = name
        self._calls = 0

    def call(self, fn, *args, timeout_s: float):
        """``fn(*args)`` within ``timeout_s``: its result, its exception, or Overrun."""
        outcome: dict = {}

        def work():
            try:
                outcome["value"] = fn(*args)
            except BaseException as err:  # noqa: BLE001 - handed to the caller as it is
                outcome["error"] = err

        self._calls += 1
        worker = threading.Thread(target=work, daemon=True, name=f"{self.name}-{self._calls}")
        worker.start()
        worker.join(timeout_s)
        if worker.is_alive():
            raise Overrun(f"no answer within {timeout_s:.1f} s")
        if "error" in outcome:
            raise outcome["error"]
        return outcome["value"]

"""magtwin's own commands as separate processes, for the tests that run them as a lab does.

Ports come from the system (bind to port 0) and are released before the process binds them, so another test
running beside this one (pytest-xdist) can take one in between: ``start_with_ports`` starts again on fresh ports
when the command says it cannot listen, and a command that ends before its ready line fails the test with
everything it printed, not only its last line.
"""
from __future__ import annotations

import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence

MAGTWIN = [sys.executable, "-m", "magtwin"]
START_S = 90.0  # a cold start under load (two cores, a hog per core) imports MuJoCo and pyniryo in ~10 s
TRIES = 3


def free_ports(n: int) -> list[int]:
    """``n`` distinct ports free on loopback at the time of the call."""
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


class DidNotStart(AssertionError):
    def __init__(self, args: Sequence[str], printed: list[str]):
        self.printed = printed
        super().__init__(f"magtwin {' '.join(args)} did not start; it printed:\n{''.join(printed) or '(nothing)'}")


def start_magtwin(args: Sequence[str], ready: str, env: dict | None = None) -> subprocess.Popen:
    """Start ``magtwin ARGS`` and return once it prints a line holding ``ready`` (its pipe kept drained)."""
    proc = subprocess.Popen([*MAGTWIN, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env)
    printed: list[str] = []
    timer = threading.Timer(START_S, proc.kill)  # readline blocks: the timer ends a process that never speaks
    timer.start()
    try:
        while not printed or ready not in printed[-1]:
            line = proc.stdout.readline()
            if not line:
                proc.kill()
                proc.wait(10)
                raise DidNotStart(args, printed)
            printed.append(line)
    finally:
        timer.cancel()
    threading.Thread(target=proc.stdout.read, daemon=True).start()
    proc.printed = printed  # what it said up to its ready line
    return proc


def start_with_ports(make_args: Callable[[list[int]], Sequence[str]], n_ports: int, ready: str,
                     env: dict | None = None) -> tuple[subprocess.Popen, list[int]]:
    """Start a command listening on ``n_ports`` fresh ports (``make_args(ports)`` gives its arguments), on
    other fresh ports when a neighbour took one in between; the process and the ports it listens on."""
    for attempt in range(TRIES):
        ports = free_ports(n_ports)
        try:
            return start_magtwin(make_args(ports), ready, env), ports
        except DidNotStart as err:
            if attempt == TRIES - 1 or not any("cannot listen" in line for line in err.printed):
                raise
    raise AssertionError("unreachable")


def stop(procs: Sequence[subprocess.Popen]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)

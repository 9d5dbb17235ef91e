"""``magtwin console``: the browser console (``magtwin.console``) served until Ctrl-C."""
from __future__ import annotations

import sys

from twin.core.errors import ConfigError

DEFAULT_BIND = "127.0.0.1:8500"


def parse_bind(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6; port 0 picks a free one) as (host, port), or ConfigError."""
    head, sep, tail = str(text).rpartition(":")
    host = head.strip("[]")
    if not sep or not host or not tail.isdigit() or not 0 <= int(tail) <= 65535:
        raise ConfigError(f"--bind {text!r}: give HOST:PORT, e.g. 127.0.0.1:8500 (a port 0..65535; 0 picks a free "
                          f"one)")
    return host, int(tail)


def console(setup, *, robot: str = "sim", client: str = "pyniryo", hall: str | None = "sim", calibration=None,
            bind: str = DEFAULT_BIND, speed: float = 0.3, nv_axis=None, out=sys.stdout) -> int:
    """Connect the arm, print the page's address (with its token) on ``out`` and serve it until Ctrl-C; the arm is
    stopped and the links closed when the server ends."""
    from magtwin.console.controller import Console
    from magtwin.console.security import Guard, is_loopback, new_token
    from magtwin.console.server import listen, serve

    host, port = parse_bind(bind)
    sock = listen(host, port)  # refused in one line before the arm is connected
    try:
        guard = Guard(host, sock.getsockname()[1], new_token())
        instrument = Console(setup, robot, client, None if hall in (None, "none") else hall,
                             calibration=calibration, speed=speed, nv_axis=nv_axis)
    except BaseException:
        sock.close()
        raise
    try:
        reach = "this machine only" if is_loopback(host) else "the network: keep the token to yourself"
        print(f"magtwin console: {guard.url()} (serving {reach}; Ctrl-C ends it and stops the arm)", file=out,
              flush=True)
        serve(instrument, guard, sock)
    finally:
        instrument.close()
    return 0

"""A live recording served to browsers: rerun's own gRPC message proxy and its bundled web viewer.

``--rerun web`` (loopback, port 9090), ``web=PORT`` or ``web=HOST:PORT``. The servers run as a child process,
rerun's own ``rerun --serve-web --bind HOST``, for two reasons (docs/inspection.md section 3):

- rerun-sdk's in-process ``serve_grpc`` and ``serve_web_viewer`` take no address and listen on every interface;
  the rerun command line binds the address asked for, loopback unless another is given;
- the child keeps the recording after magtwin's recording stream has closed, so the finished run stays on the
  page until Ctrl-C (``serve_until_interrupted``) and a viewer that connects late still gets all of it.

What is served: the viewer's files over HTTP and the recording over gRPC. Neither reaches the arm: nothing in
magtwin reads from rerun, so a browser can watch a run but never command one.
"""
from __future__ import annotations

import atexit
import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from urllib.parse import quote

from twin.core.errors import ConfigError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 9090  # rerun's own default web viewer port
START_TIMEOUT_S = 30.0
SERVER_MEMORY_LIMIT = "1GiB"  # what rerun's proxy buffers for viewers that connect late

_live: list["WebViewer"] = []
_announce = {"stream": None}  # None: standard output; the CLI sends it to stderr when stdout carries JSON


@dataclass(frozen=True)
class WebAddress:
    """Where the viewer page is served: ``http://host:port/``."""

    host: str
    port: int

    @property
    def url_host(self) -> str:
        return f"[{self.host}]" if ":" in self.host else self.host


def is_web_target(target) -> bool:
    return str(target) == "web" or str(target).startswith("web=")


def parse_web_target(target: str) -> WebAddress:
    """``web``, ``web=PORT`` or ``web=HOST:PORT`` (``web=[::1]:PORT`` for IPv6) as an address, or ConfigError."""
    text = str(target).removeprefix("web").removeprefix("=")
    host, port_text = DEFAULT_HOST, str(DEFAULT_PORT)
    if text:
        head, sep, tail = text.rpartition(":")
        host, port_text = (head.strip("[]") or DEFAULT_HOST, tail) if sep else (DEFAULT_HOST, text)
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise ConfigError(f"--rerun {target}: the port must be a whole number from 1 to 65535 "
                          "(web, web=PORT or web=HOST:PORT)")
    try:
        socket.getaddrinfo(host, None)
    except (socket.gaierror, UnicodeError):
        raise ConfigError(f"--rerun {target}: {host!r} is not an address of this machine's network "
                          "(web, web=PORT or web=HOST:PORT)") from None
    return WebAddress(host, int(port_text))


def check_free(address: WebAddress, target: str) -> None:
    """ConfigError in one line when nothing can listen on ``address`` (taken, or not an address of this host)."""
    try:
        with _bound(address.host, address.port):
            pass
    except OSError as err:
        raise ConfigError(f"--rerun {target}: cannot listen on {address.url_host}:{address.port} "
                          f"({err.strerror or err}); choose another port") from None


@contextlib.contextmanager
def _bound(host: str, port: int):
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
        yield s.getsockname()[1]


def _rerun_command() -> list[str]:
    """The rerun executable that rerun-sdk ships (``rerun_cli``), run directly so that the process magtwin stops
    is the server itself; ``python -m rerun`` (a wrapper that starts it) where the layout is not the known one."""
    from pathlib import Path

    import rerun_cli

    folder = Path(rerun_cli.__file__).parent
    for candidate in (folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun", folder / "rerun", folder / "rerun.exe"):
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return [str(candidate)]
    return [sys.executable, "-m", "rerun"]


NO_ANALYTICS = {"CI": "1"}  # rerun's viewer sends no usage data on CI, and then writes no analytics files either


def no_analytics_env() -> dict:
    """The environment for the rerun processes magtwin starts: a lab instrument sends nothing anywhere, so rerun's
    analytics (on by default in its viewer, which otherwise writes ~/.config/rerun/analytics.json and reports
    usage) are off for them, without touching the user's own rerun settings (``docs/conventions.md``, Where magtwin writes)."""
    return {**os.environ, **NO_ANALYTICS}


@contextlib.contextmanager
def analytics_off():
    """This process's environment with rerun's analytics off while a viewer is spawned from it (``rr.spawn``
    starts the viewer with the environment it finds)."""
    saved = {k: os.environ.get(k) for k in NO_ANALYTICS}
    os.environ.update(NO_ANALYTICS)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """The servers end when magtwin does, even if it is killed: Linux's parent-death signal."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class WebViewer:
    """rerun's gRPC proxy and web viewer on ``address``; ``grpc_url`` is where a recording stream connects."""

    def __init__(self, address: WebAddress, target: str = "web"):
        check_free(address, target)
        self.address = address
        with _bound(address.host, 0) as grpc_port:  # a free port on the same address, for the recording
            self.grpc_port = grpc_port
        origin = f"http://{address.url_host}:{address.port}"
        command = [*_rerun_command(), "--serve-web", "--bind", address.host,
                   "--port", str(self.grpc_port), "--web-viewer-port", str(address.port),
                   "--server-memory-limit", SERVER_MEMORY_LIMIT, "--cors-allow-origin", origin]
        self.process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, env=no_analytics_env(),
                                        start_new_session=True,  # a Ctrl-C in the terminal stops the job, not this
                                        preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
        _live.append(self)
        self._wait_listening(target)

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{self.address.url_host}:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """The page to open: the viewer, told where the recording is."""
        return f"http://{self.address.url_host}:{self.address.port}/?url={quote(self.grpc_url, safe='')}"

    def _wait_listening(self, target: str) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                self.stop()
                raise ConfigError(f"--rerun {target}: rerun's viewer server ended at start (exit "
                                  f"{self.process.returncode}); is the port {self.address.port} free?")
            if all(_answers(self.address.host, p) for p in (self.address.port, self.grpc_port)):
                return
            time.sleep(0.1)
        self.stop()
        raise ConfigError(f"--rerun {target}: rerun's viewer server did not listen within {START_TIMEOUT_S:g} s")

    def announce(self) -> None:
        stream = _announce["stream"] or sys.stdout
        print(f"rerun web viewer: {self.url} (read-only: it shows the run, it cannot move the arm)", file=stream,
              flush=True)

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self) -> None:
        if self.process.poll() is None:
            _signal_group(self.process, signal.SIGTERM)
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                _signal_group(self.process, signal.SIGKILL)
                self.process.wait()
        if self in _live:
            _live.remove(self)


def _signal_group(process: subprocess.Popen, sig: int) -> None:
    """The server and anything it started (its own session: ``start_new_session``)."""
    try:
        os.killpg(process.pid, sig)
    except (ProcessLookupError, PermissionError, AttributeError):
        process.send_signal(sig)


def _answers(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return True
    except OSError:
        return False


def send_announcements_to(stream) -> None:
    """Where the viewer's URL is printed (standard output unless set; the CLI picks stderr under ``--json``)."""
    _announce["stream"] = stream


def serve_until_interrupted() -> None:
    """Keep every live web viewer serving its finished recording until Ctrl-C or SIGTERM, saying so once."""
    if not _live:
        return
    stream = _announce["stream"] or sys.stdout
    stopping = {"now": False}  # the handlers first: a Ctrl-C sent on reading the line below is not lost
    previous = {sig: signal.signal(sig, lambda *_: stopping.update(now=True)) for sig in (signal.SIGINT, signal.SIGTERM)}
    for viewer in _live:
        print(f"rerun web viewer: the finished recording is still served at {viewer.url} until Ctrl-C",
              file=stream, flush=True)
    try:
        while not stopping["now"] and any(v.alive() for v in _live):
            time.sleep(0.2)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        stop_all()


def stop_all() -> None:
    for viewer in list(_live):
        viewer.stop()


atexit.register(stop_all)

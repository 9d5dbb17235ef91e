"""Who may talk to the console, decided per request (the threat model is ``docs/console.md``).

The console moves a robot, so a request is refused (403, one line) unless:

- its ``Host`` header names the console as it was bound (``127.0.0.1:PORT``, ``localhost:PORT`` or ``[::1]:PORT``
  on loopback; the bound address otherwise): a page on another site that re-points its DNS name at this machine
  (DNS rebinding) sends its own name and is refused;
- its ``Origin`` header, when there is one, is this console's own ``http://HOST:PORT``: no other page open in the
  same browser can reach it, not even with a simple form POST or a WebSocket, which browsers send cross-site;
- it carries the token when it changes anything (every ``POST``, in the ``X-Magtwin-Token`` header), and on any
  bind other than loopback for every request beside the page's static assets (``?token=`` for the page and the
  WebSocket, which cannot send headers from a browser).

A request without an ``Origin`` (a script, ``curl``) is accepted with the token: only browsers send ``Origin``, and
a browser always sends it on the requests that could move the arm.
"""
from __future__ import annotations

import hmac
import ipaddress
import secrets
from dataclasses import dataclass, field

TOKEN_HEADER = "x-magtwin-token"
PAGE_HEADER = "x-magtwin-page"
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")


def new_token() -> str:
    """A fresh token: 24 random bytes, URL-safe (192 bits: not guessable over a network)."""
    return secrets.token_urlsafe(24)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class Guard:
    """The checks of one console bound to ``host:port`` with ``token``.

    Examples
    --------
    >>> guard = Guard("127.0.0.1", 8500, "secret")
    >>> guard.refusal("POST", {"host": "127.0.0.1:8500", "x-magtwin-token": "secret"}, {}) is None
    True
    >>> guard.refusal("POST", {"host": "evil.example:8500", "x-magtwin-token": "secret"}, {})
    "Host 'evil.example:8500' is not this console's (127.0.0.1:8500, localhost:8500, [::1]:8500)"
    """

    host: str
    port: int
    token: str
    hosts: tuple[str, ...] = field(init=False)

    def __post_init__(self):
        names = LOOPBACK_NAMES if is_loopback(self.host) else (f"[{self.host}]" if ":" in self.host else self.host,)
        object.__setattr__(self, "hosts", tuple(f"{name}:{self.port}" for name in names))

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)

    @property
    def origins(self) -> tuple[str, ...]:
        return tuple(f"http://{h}" for h in self.hosts)

    def url(self, path: str = "/") -> str:
        """The page's address with the token, as the console prints it."""
        return f"http://{self.hosts[0]}{path}?token={self.token}"

    def token_ok(self, given: str | None) -> bool:
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    def refusal(self, method: str, headers, query, *, asset: bool = False) -> str | None:
        """None when the request may go on, else the one line it is refused with. ``headers`` and ``query`` map
        lower-case names to values; ``asset`` marks the page's static files (code, not data: served without the
        token, but never to a foreign Host or Origin)."""
        host = headers.get("host", "")
        if host not in self.hosts:
            return f"Host {host!r} is not this console's ({', '.join(self.hosts)})"
        origin = headers.get("origin")
        if origin is not None and origin not in self.origins:
            return f"Origin {origin!r} is not this console's page ({', '.join(self.origins)})"
        changes = method not in ("GET", "HEAD")
        if changes and not self.token_ok(headers.get(TOKEN_HEADER)):
            return f"a {method} needs the console's token in the X-Magtwin-Token header (printed in its URL)"
        if not changes and not asset and not self.loopback and not self.token_ok(query.get("token")):
            return "this console is bound beyond loopback: every request needs ?token=... from its printed URL"
        return None

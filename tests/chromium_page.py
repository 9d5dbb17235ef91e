"""Headless Chromium driven through its DevTools protocol, for tests that must see a page as a browser draws it.

Debian's ``chromium`` with the software rasterizer (SwiftShader) for WebGL; every file it writes (profile, cache,
crash reports) under the test's own folder; the DevTools port read from the profile (``--remote-debugging-port=0``),
so two tests never race for one. Chromium puts its singleton socket in ``TMPDIR`` and aborts when that path is longer
than a Unix socket allows (108 bytes): a test's folder under xdist is near that, so the scratch folder is a short one
pytest makes (``tmp_path_factory.mktemp("cr")``). What chromium printed is kept and quoted if it ends at start.
"""
from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--window-size=1280,800", "--remote-debugging-port=0"]


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class HeadlessChromium:
    """``with HeadlessChromium(folder) as browser: browser.open(url); browser.screenshot(path)``."""

    def __init__(self, folder: Path, scratch: Path | None = None):
        self.folder = Path(folder)
        self.scratch = Path(scratch) if scratch is not None else self.folder
        if len(str(self.scratch)) + len("/org.chromium.Chromium.XXXXXX/SingletonSocket") >= 108:
            raise ValueError(f"chromium's scratch folder {self.scratch} is too long for its socket: pass a shorter one")
        self.process = None
        self._ws = None
        self._id = 0
        self._events: list[str] = []

    def __enter__(self):
        from websockets.sync.client import connect

        profile = self.folder / "chromium-profile"
        profile.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, "HOME": str(self.folder), "TMPDIR": str(self.scratch), "XDG_CONFIG_HOME": str(profile),
               "XDG_CACHE_HOME": str(profile)}
        self._stderr_path = self.folder / "chromium-stderr.txt"
        with open(self._stderr_path, "wb") as stderr:
            self.process = subprocess.Popen([chromium_path(), *FLAGS, f"--user-data-dir={profile}", "about:blank"],
                                            stdout=subprocess.DEVNULL, stderr=stderr, env=env)
        port = self._devtools_port(profile)
        tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=10))
        page = next(t for t in tabs if t["type"] == "page")
        self._connection = connect(page["webSocketDebuggerUrl"], max_size=100_000_000, open_timeout=20)
        self._ws = self._connection.__enter__()
        self.call("Page.enable")
        return self

    def _devtools_port(self, profile: Path, timeout_s: float = 60.0) -> int:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            active = profile / "DevToolsActivePort"
            if active.is_file() and active.read_text().strip():
                return int(active.read_text().split()[0])
            if self.process.poll() is not None:
                said = [line for line in self._stderr_path.read_text(errors="replace").splitlines() if line.strip()]
                fatal = [line for line in said if "FATAL" in line] or said[-3:]
                raise RuntimeError(f"chromium ended at start (exit {self.process.returncode}): {' | '.join(fatal)}")
            time.sleep(0.1)
        raise TimeoutError("chromium did not open its DevTools port")

    def call(self, method: str, **params) -> dict:
        self._id += 1
        self._ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            message = json.loads(self._ws.recv(timeout=60))
            if message.get("id") == self._id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self._events.append(message.get("method"))

    def open(self, url: str, timeout_s: float = 60.0) -> None:
        """Navigate to ``url`` and wait for its load event."""
        self._events = []
        self.call("Page.navigate", url=url)
        deadline = time.monotonic() + timeout_s
        while "Page.loadEventFired" not in self._events:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url} did not load within {timeout_s:g} s")
            self._events.append(json.loads(self._ws.recv(timeout=timeout_s)).get("method"))

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (awaited when it is a promise)."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression[:80]}: {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    def click(self, selector: str) -> None:
        """A real mouse click (pressed and released) at the centre of the element ``selector`` selects."""
        box = self.evaluate(f"(() => {{ const r = document.querySelector({json.dumps(selector)})"
                            f".getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; }})()")
        for kind in ("mousePressed", "mouseReleased"):
            self.call("Input.dispatchMouseEvent", type=kind, x=box[0], y=box[1], button="left", clickCount=1)

    def screenshot(self, path: Path) -> Path:
        data = self.call("Page.captureScreenshot", format="png")["data"]
        Path(path).write_bytes(base64.b64decode(data))
        return Path(path)

    def __exit__(self, *exc):
        if self._ws is not None:
            self._connection.__exit__(None, None, None)
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return False

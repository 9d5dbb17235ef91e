"""Optional native parts: C sources compiled on first use into ``$MAGTWIN_HOME/cache/<kind>/<key>/``.

The key hashes the source, the platform, the compiler and whatever else the caller names (the MuJoCo version for
the field plugin), so a library built from another source is never loaded. Building never raises: a missing
compiler or a failed compile is a one-line reason, and the caller keeps its Python path (an optional native part
must never make the install or a command fail).

``CC`` names the compiler (default ``cc``, then ``gcc``, ``clang``).
"""
from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path


def compiler() -> str | None:
    """The C compiler to use, or None."""
    name = os.environ.get("CC")
    if name:
        return shutil.which(name)
    return next((p for p in map(shutil.which, ("cc", "gcc", "clang")) if p), None)


def cache_dir(kind: str, source: Path, cc: str, *extra: str) -> Path:
    """Where the library built from ``source`` by ``cc`` lives (``extra``: more strings the build depends on)."""
    from twin.core.assets import magtwin_home

    parts = [source.read_bytes(), platform.platform().encode(), cc.encode(), *(e.encode() for e in extra)]
    key = hashlib.sha256(b"\0".join(parts)).hexdigest()[:16]
    return magtwin_home() / "cache" / kind / "-".join([key, *extra])


def build_library(cc: str, source: Path, target: Path, flags: list[str], libraries: list[str]) -> str | None:
    """Compile ``source`` into the shared library ``target`` (a temporary file moved into place: another process may
    be building the same one); None when built, else why not, in one line."""
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
            out = Path(tmp) / target.name
            cmd = [cc, "-O2", "-shared", "-fPIC", "-std=c99", *flags, str(source), *libraries, "-lm", "-o", str(out)]
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
            if done.returncode != 0:
                return f"{source.name} did not compile: {(done.stderr or done.stdout).strip().splitlines()[:1]}"
            os.replace(out, target)
    except (OSError, subprocess.SubprocessError) as err:
        return f"{source.name} could not be built: {err}"
    return None


class LoadedOnce:
    """A native part built and loaded at most once per process, thread-safe: ``get()`` is what ``build_and_load``
    returned (the loaded part, or None), ``reason()`` why it is None; ``forget()`` makes the next ``get()`` build
    and load again (tests that switch engines)."""

    def __init__(self, build_and_load):
        self._build_and_load = build_and_load
        self._lock = threading.Lock()
        self._result: tuple | None = None

    def get(self):
        with self._lock:
            if self._result is None:
                self._result = self._build_and_load()
            return self._result[0]

    def reason(self) -> str | None:
        self.get()
        return self._result[1]

    def forget(self) -> None:
        with self._lock:
            self._result = None

"""A virtual 2GO kit on a pseudo-terminal: streams the twin's field for the (emulated) arm's pose.

Lines are magtwin's firmware format, ``t_ms,bx,by,bz,T`` (mT with 4 decimals, deg C), at ``rate_hz``, with the
sensor model's noise and LSB. ``device`` is the pty's path (pyserial opens it like the kit's USB port).
For fault tests: ``inject(lines)`` writes raw lines (garbage), ``hang_up()`` closes the device.
"""
from __future__ import annotations

import os
import threading
import time
import tty
from pathlib import Path

import numpy as np

from twin.bench.hall_model import HallModel
from twin.core.errors import ConfigError


def check_link_path(link: str | Path) -> None:
    """``--link PATH`` may replace only a symbolic link (a previous emulator's): never a file or folder."""
    path = Path(link)
    if path.is_symlink():
        return
    if path.exists():
        raise ConfigError(f"--link {path} exists and is not a symbolic link: not replacing it (choose another path)")
    if not path.parent.is_dir():
        raise ConfigError(f"--link {path}: folder {path.parent} does not exist")


class HallEmulator:
    def __init__(self, twin, joints_source, rate_hz: float = 200.0, model: HallModel = HallModel(),
                 seed: int = 0, link: str | None = None, field_of=None):
        self.twin, self.joints_source, self.rate_hz, self.model = twin, joints_source, rate_hz, model
        # B at the sensor (T, sensor frame) for what ``joints_source`` gives: one arm's twin, or every arm's sum
        self.field_of = field_of or (lambda q: twin.state(q).B_sensor)
        self.rng = np.random.default_rng(seed)
        self.link = link
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.samples = 0

    def start(self) -> "HallEmulator":
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF translation: bytes as the kit sends them
        self.device = os.ttyname(self._slave)
        if self.link:
            check_link_path(self.link)
            if os.path.islink(self.link):
                os.unlink(self.link)
            os.symlink(self.device, self.link)
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._stream, daemon=True, name="hall-emulator")
        self._thread.start()
        return self

    def _stream(self) -> None:
        period = 1 / self.rate_hz
        B, last_q = None, None
        while not self._stop.is_set():
            try:
                q = np.asarray(self.joints_source(), float)
            except Exception:  # noqa: BLE001 - the arm (emulator) is not there yet, or gone for a moment
                time.sleep(0.1)
                continue
            if last_q is None or np.any(q != last_q):
                B, last_q = self.field_of(q), q
            sample = self.model.samples(B, 1, self.rng)[0]
            t_ms = int((time.monotonic() - self._t0) * 1e3)
            try:
                self._write(f"{t_ms},{sample[0] * 1e3:.4f},{sample[1] * 1e3:.4f},{sample[2] * 1e3:.4f},25.0\r\n")
            except OSError:  # the device was closed
                return
            self.samples += 1
            time.sleep(period)

    def _write(self, text: str) -> None:
        with self._lock:
            os.write(self._master, text.encode())

    def inject(self, lines) -> None:
        for line in lines:
            self._write(line if line.endswith("\n") else line + "\r\n")

    def hang_up(self) -> None:
        """The device goes away (USB unplugged)."""
        self._stop.set()
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def stop(self) -> None:
        self.hang_up()
        if self.link and os.path.islink(self.link):
            os.unlink(self.link)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

"""Progress bars on stderr for the long stages of a command (one line per stage when stderr is not a terminal)."""
from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, stage: str, total: int = 1, stream=None):
        self.stage, self.total, self.t0 = stage, max(total, 1), time.perf_counter()
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self(0, total)

    def __call__(self, done: int, total: int | None = None) -> None:
        total = total or self.total
        if self.tty:
            filled = int(30 * done / max(total, 1))
            self.stream.write(f"\r{self.stage:<28} [{'#' * filled}{'.' * (30 - filled)}] {done}/{total}")
            self.stream.flush()

    def done(self, note: str = "") -> None:
        self.stream.write(f"{chr(10) if self.tty else ''}{self.stage:<28} done in {time.perf_counter() - self.t0:.1f} s"
                          f"{(': ' + note) if note else ''}\n")
        self.stream.flush()

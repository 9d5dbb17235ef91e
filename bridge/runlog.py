"""Run logs: JSON Lines, append-only, one record per line, flushed and fsynced per record.

A crash (even kill -9) can leave at most one incomplete last line, which readers ignore; every complete line
is a complete record. Records: ``{"type": "start" | "waypoint" | "stop" | "resume" | "done", ...}``.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path


class RunLog:
    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._repair()
        self._fh = open(self.path, "a", encoding="utf-8")

    def _repair(self) -> None:
        """Cut an incomplete last line left by a crash, so appends start on a fresh line."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            keep = data.rfind(b"\n") + 1
            with open(self.path, "r+b") as fh:
                fh.truncate(keep)

    def append(self, record: dict) -> None:
        record = {"t_unix": time.time(), **record}
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_records(path: Path | str) -> list[dict]:
    """Every complete record; a torn last line is skipped."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines(keepends=True):
        if not line.endswith("\n"):
            break
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return out


def completed_waypoints(records: list[dict]) -> list[int]:
    return [r["index"] for r in records if r.get("type") == "waypoint"]

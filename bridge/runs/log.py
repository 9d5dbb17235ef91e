"""Run logs (docs/bridge.md section 5): JSON Lines, append-only, one record per line, fsynced per record.

A crash (even kill -9) can leave at most one incomplete last line, which readers ignore; every complete line
is a complete record. Records, each with ``type`` and ``t_unix``:

* ``start`` / ``resume``: the plan's ``plan_sha256`` (its content digest), the setup, the robot;
* ``waypoint``: a waypoint reached **and** passed every check (tracking, collision flag, saturation, field);
  only these count as done for ``--resume``;
* ``waypoint_failed``: reached but a check failed (the measurement is kept for diagnosis; not done);
* ``returned`` (a gated move to where the run restarts), ``stop`` (why it stopped), ``done``.

A log is resumable only with the plan it was made for: ``check_resumable`` compares the digests.
"""
from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

from twin.core.errors import MagtwinError

LOG_NAME = "run.jsonl"


class RunLogError(MagtwinError):
    """A run log cannot be used as asked (another plan's, not a run log, ...)."""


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
        self._fh.write(json.dumps(_finite(record), separators=(",", ":"), allow_nan=False) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _finite(value):
    """The record with non-finite numbers as null: a log line is always valid JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def read_records(path: Path | str) -> list[dict]:
    """Every complete record. A torn last line (a crash mid-write) ends the list; a line that is not a record
    with more after it is corruption, not a crash, and raises ``RunLogError`` naming it: skipping it would hide
    what the run did."""
    path = Path(path)
    if not path.is_file():
        return []
    out = []
    with path.open("rb") as fh:
        lines = fh.readlines()
    for number, raw in enumerate(lines, 1):
        record = _record(raw)
        if record is None:
            if number < len(lines):
                raise RunLogError(f"{path}: line {number} of {len(lines)} is not a run-log record ({raw[:40]!r}): "
                                  f"the log was changed after it was written; not resuming or reporting from it")
            break
        out.append(record)
    return out


def _record(raw: bytes) -> dict | None:
    """One line's record, or None when it is torn (no newline) or not a JSON object."""
    if not raw.endswith(b"\n"):
        return None
    try:
        record = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None
    return record if isinstance(record, dict) else None


def completed_waypoints(records: list[dict]) -> list[int]:
    """Waypoints that passed every check (``waypoint`` records)."""
    return [r["index"] for r in records if r.get("type") == "waypoint" and isinstance(r.get("index"), int)]


def check_new_log(path: Path) -> None:
    """A fresh run may only start where no log is."""
    if path.exists() and path.stat().st_size > 0:
        raise RunLogError(f"{path} already holds a run: use --resume to continue it, or another folder")


def check_resumable(path: Path, plan_sha256: str) -> list[dict]:
    """The records of a log that this plan may resume, or RunLogError saying why not."""
    records = read_records(path)
    if not path.exists() or not records:
        raise RunLogError(f"nothing to resume: {path} holds no run log (run without --resume first)")
    first = records[0]
    if first.get("type") != "start" or "plan_sha256" not in first:
        raise RunLogError(f"{path} is not a run log this magtwin can resume (no start record with a plan digest)")
    if first["plan_sha256"] != plan_sha256:
        raise RunLogError(f"{path} was made for another plan (digest {str(first['plan_sha256'])[:12]}, this plan "
                          f"{plan_sha256[:12]}): resume it with the plan it was made for, or start a new run folder")
    return records


HALL_CSV_HEADER = [*(f"q{i}" for i in range(1, 7)), "bx_mT", "by_mT", "bz_mT"]


def waypoint_records(run_dir: Path | str) -> list[dict]:
    """The completed waypoints of the run log in ``run_dir``."""
    path = Path(run_dir) / LOG_NAME
    if not Path(run_dir).is_dir():
        raise RunLogError(f"{run_dir} is not a run folder (magtwin run --out RUN_DIR)")
    if not path.is_file():
        raise RunLogError(f"{path} does not exist: {run_dir} holds no run log")
    records = read_records(path)
    if not records or records[0].get("type") != "start":
        raise RunLogError(f"{path} is not a magtwin run log")
    waypoints = [(n, r) for n, r in enumerate(records, 1) if r.get("type") == "waypoint"]
    for n, r in waypoints:
        problem = _malformed(r)
        if problem:
            raise RunLogError(f"{path}: record {n} (a waypoint) {problem}: not a record magtwin wrote")
    return [r for _, r in waypoints if "B_meas_mT" in r]  # a run without a Hall sensor has no reading


def _malformed(r: dict) -> str | None:
    """Why a waypoint record is not one ``bridge.runs.run.stop_record`` wrote, or None."""
    def numbers(key, n):
        v = r.get(key)
        return isinstance(v, list) and len(v) == n and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)

    if not isinstance(r.get("index"), int) or isinstance(r.get("index"), bool):
        return "has no whole-number index"
    for key, n in (("q_meas", 6), ("B_pred_mT", 3)):
        if not numbers(key, n):
            return f"has {key} {str(r.get(key))[:40]}, not {n} numbers"
    if "B_meas_mT" in r and not numbers("B_meas_mT", 3):
        return f"has B_meas_mT {str(r.get('B_meas_mT'))[:40]}, not 3 numbers"
    return None


def is_hall_csv(path: Path | str) -> bool:
    """Whether ``path`` is a Hall data CSV of ours (its header), the only kind of file a new one may replace."""
    with open(path, encoding="utf-8") as fh:
        return fh.readline().strip() == ",".join(HALL_CSV_HEADER)


def run_summary(recs: list[dict]) -> dict:
    """Measured vs predicted field over waypoint records (mT, deg)."""
    import numpy as np

    from twin.core.rotations import angle_between

    if not recs:
        return {"n_waypoints": 0}
    meas = np.array([r["B_meas_mT"] for r in recs], float)
    pred = np.array([r["B_pred_mT"] for r in recs], float)
    diff = np.linalg.norm(meas - pred, axis=1)
    ang = np.degrees(angle_between(meas, pred))
    return {"n_waypoints": len(recs), "field_error_mT": {"mean": float(diff.mean()), "max": float(diff.max())},
            "angle_error_deg": {"mean": float(ang.mean()), "max": float(ang.max())},
            "tracking_error_rad_max": float(max(r.get("tracking_error_rad", 0.0) or 0.0 for r in recs))}


def inputs_digest(inputs: dict) -> str:
    """The digest a resumable log's first record carries: a resume must come with the same inputs."""
    import hashlib

    return hashlib.sha256(json.dumps(inputs, sort_keys=True, default=str).encode()).hexdigest()


def open_resumable_folder(out: Path, log_name: str, kind: str, digest: str, resume: bool) -> list[dict]:
    """The records after the first of the log ``out/log_name`` that a resume goes on with (none for a new
    run). A new run needs a new or empty folder; a resume, a log whose first record is of type ``kind`` with
    the same ``inputs_sha256``. ConfigError or RunLogError in one line otherwise."""
    from twin.core.errors import ConfigError

    out, log = Path(out), Path(out) / log_name
    if not resume:
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise ConfigError(f"{out} is not an empty folder: give a new one, or --resume the {kind} in it")
        out.mkdir(parents=True, exist_ok=True)
        return []
    records = read_records(log) if log.is_file() else []
    if not records or records[0].get("type") != kind:
        raise RunLogError(f"nothing to resume: {log} holds no {kind} log (run without --resume first)")
    if records[0].get("inputs_sha256") != digest:
        raise RunLogError(f"{log} was made with other inputs: resume it with the same ones, or start in a new folder")
    return records[1:]


def next_attempt_dir(root: Path) -> Path:
    """``root/part_<k>`` for the first k not taken: each attempt of a resumed run logs beside the earlier ones."""
    root = Path(root)
    k = len(list(root.glob("part_*"))) if root.is_dir() else 0
    return root / f"part_{k}"

"""Reading the files people give the tool (TOML, CSV, JSON, XML): every way a read can fail becomes one
``MagtwinError`` line naming the file and what is wrong, never a traceback."""
from __future__ import annotations

import io
import math
import tomllib
from pathlib import Path

import numpy as np

from twin.core.errors import ConfigError

DEFAULT_MAX_BYTES = 16 * 2**20  # no input file of ours is anywhere near this


def check_regular_file(path: Path, what: str = "file", error: type[Exception] = ConfigError) -> None:
    """``error`` when ``path`` is a folder, a fifo, a device or a socket: opening a fifo waits for a writer for
    ever, a device may never end. Missing files pass (the open that follows says so)."""
    import stat

    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return
    if stat.S_ISDIR(mode):
        raise error(f"{what} {path} is a folder, not a file")
    if not stat.S_ISREG(mode):
        kind = "a fifo" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode) else "a device"
        raise error(f"{what} {path} is {kind}, not a regular file")


def read_text(path: Path | str, what: str = "file", *, max_bytes: int = DEFAULT_MAX_BYTES,
              error: type[Exception] = ConfigError) -> str:
    """The UTF-8 text of ``path`` (a leading byte-order mark, which spreadsheet programs write, dropped);
    ``error`` (one line) when it is missing, a folder, unreadable, too large, binary or not UTF-8."""
    path = Path(path)
    try:
        check_regular_file(path, what, error)
        with path.open("rb") as fh:
            data = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise error(f"{what} {path}: file not found") from None
    except PermissionError:
        raise error(f"{what} {path}: permission denied") from None
    except OSError as err:
        raise error(f"{what} {path} cannot be read ({err.strerror or err})") from None
    if len(data) > max_bytes:
        raise error(f"{what} {path} is larger than {max_bytes // 2**20} MiB: not a file magtwin writes or reads")
    if b"\x00" in data:
        raise error(f"{what} {path} is a binary file, not text")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise error(f"{what} {path} is not UTF-8 text (byte {err.start}: {data[err.start:err.start + 1]!r})") from None


def read_toml(path: Path | str, what: str = "file", error: type[Exception] = ConfigError) -> dict:
    """A TOML file as a dict, or ``error`` naming the file and the problem."""
    text = read_text(path, what, error=error)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{path}: not valid TOML ({err})") from None


def toml_value(v) -> str:
    """One value as TOML (strings, booleans, whole and real numbers, numpy scalars, lists) for the files magtwin
    writes; reals rounded to 12 significant places, never ``nan`` (the writers check finiteness first)."""
    import json

    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(round(float(v), 12)) + 0.0)
    if isinstance(v, np.integer):
        return str(int(v))
    return str(v)


MAX_CSV_ROWS = 1_000_000


def read_csv_columns(path: Path | str, required: list[str], what: str = "CSV file",
                     error: type[Exception] = ConfigError) -> dict[str, np.ndarray]:
    """The numeric columns of a CSV as float arrays: every ``required`` column present, every value of it a
    finite number; other columns kept when they are all numbers. ``error`` names the file, row and column."""
    import csv

    text = read_text(path, what, error=error)
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = [h.strip() for h in (reader.fieldnames or [])]
        reader.fieldnames = header
        rows = []
        for row in reader:
            if None in row or None in row.values():  # csv's restkey / restval: more or fewer fields than named
                given = len(header) + len(row.get(None) or []) - sum(v is None for v in row.values())
                raise error(f"{path}: line {reader.line_num} has {given} fields, the header names {len(header)}: "
                            f"a value is missing or one too many (a decimal comma?)")
            rows.append(row)
            if len(rows) > MAX_CSV_ROWS:
                raise error(f"{path}: more than {MAX_CSV_ROWS} rows")
    except csv.Error as err:
        raise error(f"{path}: not a readable CSV file ({err})") from None
    repeated = sorted({c for c in header if header.count(c) > 1})
    if repeated:
        raise error(f"{path}: column(s) {', '.join(repeated)} appear more than once: which one is meant?")
    missing = [c for c in required if c not in header]
    if missing:
        raise error(f"{path}: missing column(s) {', '.join(missing)}; has {', '.join(header) or 'none'}")
    if not rows:
        raise error(f"{path}: no data rows")
    out = {}
    for c in header:
        values = [_number(r.get(c)) for r in rows]
        if c in required:
            for i, v in enumerate(values):
                if v is None:
                    raise error(f"{path}: row {i + 2}, column {c}: {rows[i].get(c)!r} is not a finite number")
        if all(v is not None for v in values):
            out[c] = np.array(values, float)
    return out


def _number(text) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None

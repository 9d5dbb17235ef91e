"""Writing results so that a failure never leaves anything half-written, and never touching what the tool did
not write.

* ``atomic_write_text``: one file, written to a temporary file beside it, fsynced and renamed into place; the
  result gets the usual permissions (0666 less the umask), so other lab members can read it.
* ``OutputFolder``: a command's whole output folder as a unit. Everything is written into a hidden temporary
  folder beside DIR, which replaces DIR only when every file is there. DIR must not exist, be empty, or be a
  folder magtwin wrote (its ``.magtwin-output`` manifest lists every file in it with the SHA-256 of what
  magtwin wrote); a folder holding anything else (a file not listed or changed since, a link, a fifo, an empty
  folder of the user's, a manifest without digests) is refused before any work is done, and a failed command
  leaves DIR as it was.
* ``check_replaceable``: a single output file may replace only a file of the same kind that magtwin wrote.
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

from twin.core.errors import ConfigError

MARKER = ".magtwin-output"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()
_DIR_MODE = 0o777 & ~_umask()


def atomic_write_bytes(path: Path | str, data: bytes) -> Path:
    """Write ``data`` to ``path`` whole or not at all (module docstring); ConfigError in one line when its folder
    cannot be made or written (a file in the way, no permission)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except (FileExistsError, NotADirectoryError):
        raise ConfigError(f"cannot write {path}: a file stands where its folder should be") from None
    except PermissionError:
        raise ConfigError(f"cannot write {path}: no permission to write in {path.parent}") from None
    except OSError as err:
        raise ConfigError(f"cannot write {path}: {err.strerror or err}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: Path | str, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def scratch_file(folder: Path | str, prefix: str, suffix: str):
    """A fresh file name in ``folder`` (the file made empty and exclusively, so it can be no one else's), removed
    when the block ends: a trial file beside its final place that never overwrites or deletes a user's file of
    a similar name. ConfigError in one line when the folder cannot take it."""
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=prefix, suffix=suffix)
    except OSError as err:
        raise ConfigError(f"cannot write in {folder}: {err.strerror or err}") from None
    os.close(fd)
    try:
        yield Path(name)
    finally:
        Path(name).unlink(missing_ok=True)


def finite_json(value):
    """``value`` with every non-finite float as None, numpy scalars and arrays as plain JSON types."""
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        value = value.tolist()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    return value


def dumps_json(data, indent: int | None = 2) -> str:
    """JSON text with no NaN or infinity in it (they become null): what every output file and --json print."""
    return json.dumps(finite_json(data), indent=indent, allow_nan=False)


def write_json(path: Path | str, data) -> Path:
    return atomic_write_text(path, dumps_json(data) + "\n")


def write_csv(path: Path | str, header: list[str], rows: list[list]) -> Path:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows([["" if isinstance(v, float) and not math.isfinite(v) else v for v in row] for row in rows])
    return atomic_write_text(path, buf.getvalue())


def check_replaceable(path: Path | str, is_ours, what: str) -> Path:
    """``path`` if it may be written: absent, or a file that ``is_ours(path)`` recognises as magtwin's own."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{path} is a folder: give a file name for the {what}")
    if path.exists():
        try:
            ours = bool(is_ours(path))
        except (OSError, UnicodeDecodeError, ValueError):
            ours = False
        if not ours:
            raise ConfigError(f"{path} exists and is not a {what} magtwin wrote: not overwriting it (choose "
                              f"another name, or move it)")
    return path


def _manifest(folder: Path) -> dict[str, str]:
    """What magtwin wrote into ``folder``: relative path -> SHA-256 of the content it wrote (empty when there is
    no manifest, or one without digests: then nothing in the folder is known to be magtwin's)."""
    marker = folder / MARKER
    try:
        data = json.loads(marker.read_text(encoding="utf-8"))
        return {str(f): str(h) for f, h in data["sha256"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError):
        return {}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _files_in(folder: Path) -> list[str]:
    """Every regular file under ``folder`` (relative paths): what an output folder's manifest lists."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file() and not p.is_symlink())


PARTIAL_MARK = ".magtwin-partial"  # inside every temporary output folder from its first moment: what makes it ours


def _remove_leftovers(parent: Path) -> None:
    """The hidden ``.DIR.<pid>.*.partial`` and ``.DIR.<pid>.old`` folders that a killed magtwin (SIGKILL, a power
    cut) left in ``parent``, for any DIR: removed when the process that made them is gone (a running one may still
    be writing its own) and, for a ``.partial``, only when it holds magtwin's ``PARTIAL_MARK`` (a ``.old`` is
    a finished output folder, holding its manifest)."""
    for leftover in parent.glob(".*.*.*"):
        parts = leftover.name.split(".")
        if not (leftover.is_dir() and not leftover.is_symlink() and parts[-1] in ("partial", "old")):
            continue
        pid = parts[-3] if parts[-1] == "partial" else parts[-2]  # .DIR.<pid>.<random>.partial, .DIR.<pid>.old
        mark = PARTIAL_MARK if parts[-1] == "partial" else MARKER
        if not pid.isdigit() or not (leftover / mark).is_file():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(leftover, ignore_errors=True)
        except (PermissionError, OverflowError, OSError):
            pass  # another user's process, or not a pid at all: not ours to judge


def _strangers(folder: Path) -> list[str]:
    """What in ``folder`` magtwin did not write, or has changed since: any entry the manifest does not list with
    this very content (a file, a link, a fifo, a folder with nothing listed inside)."""
    listed, out = _manifest(folder), []
    for p in sorted(folder.rglob("*")):
        name = str(p.relative_to(folder))
        if name == MARKER:
            continue
        if p.is_dir() and not p.is_symlink():
            if not any(f.startswith(name + os.sep) for f in listed):
                out.append(name + os.sep)
        elif name not in listed or p.is_symlink() or not p.is_file() or _sha256(p) != listed[name]:
            out.append(name)
    return out


def _probe_writable(folder: Path, out: Path) -> None:
    """ConfigError in one line, before any work, when nothing can be made in ``folder`` (no permission, a
    read-only or virtual file system such as /proc): a hidden probe folder made and removed at once."""
    try:
        os.rmdir(tempfile.mkdtemp(dir=folder, prefix=".magtwin-probe."))
    except OSError as err:
        raise ConfigError(f"--out {out}: nothing can be written in {folder} ({err.strerror or err}); give a "
                          f"folder you can write") from None


class OutputFolder:
    """``with OutputFolder(dir, "scan") as tmp: write files into tmp`` -- DIR gets them all, or nothing changes."""

    def __init__(self, path: Path | str, command: str, adopt=None):
        """``adopt(folder) -> bool``, optional: a folder without a manifest that this command's earlier versions
        wrote (its files all known by name), which may be replaced like one of magtwin's own."""
        self.path = Path(path)
        self.command = command
        self.adopt = adopt
        self._check_target()
        self.tmp: Path | None = None

    def _check_target(self) -> None:
        p = self.path
        blocked = next((a for a in p.parents if a.exists() and not a.is_dir()), None)
        if blocked is not None:
            raise ConfigError(f"--out {p}: {blocked} is a file, so the folder cannot be made there")
        if p.is_symlink():
            raise ConfigError(f"--out {p} is a symbolic link: give the folder itself")
        if p.exists() and not p.is_dir():
            raise ConfigError(f"--out {p} is a file, not a folder: give a folder for the {self.command} outputs")
        _probe_writable(next(a for a in p.parents if a.exists()), p)
        if not p.is_dir():
            return
        if self.adopt is not None and not (p / MARKER).exists() and self.adopt(p):
            return
        strangers = _strangers(p)
        if strangers:
            shown = ", ".join(strangers[:3]) + (f" and {len(strangers) - 3} more" if len(strangers) > 3 else "")
            raise ConfigError(f"--out {p} holds files magtwin did not write ({shown}): not touching them; choose "
                              f"another folder, or move them")

    def __enter__(self) -> Path:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.tmp = Path(tempfile.mkdtemp(dir=self.path.parent, prefix=f".{self.path.name}.{os.getpid()}.",
                                             suffix=".partial"))
            (self.tmp / PARTIAL_MARK).write_text(f"{self.command} {os.getpid()}\n")
        except OSError as err:
            raise ConfigError(f"--out {self.path}: the folder cannot be made ({err.strerror or err})") from None
        _remove_leftovers(self.path.parent)
        os.chmod(self.tmp, _DIR_MODE)
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return
        try:
            self._commit()
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise

    def _commit(self) -> None:
        (self.tmp / PARTIAL_MARK).unlink()
        files = _files_in(self.tmp)
        digests = {f: _sha256(self.tmp / f) for f in files}
        atomic_write_text(self.tmp / MARKER, json.dumps({"command": self.command, "files": files, "sha256": digests},
                                                        indent=1) + "\n")
        self._check_target()  # nobody put anything in DIR meanwhile
        old = None
        if self.path.is_dir():
            old = self.path.with_name(f".{self.path.name}.{os.getpid()}.old")
            os.replace(self.path, old)
        os.replace(self.tmp, self.path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

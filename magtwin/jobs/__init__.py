"""What each ``magtwin`` command does, as importable functions: a command parses its arguments, calls one of
these and prints the ``JobResult``. Arguments are SI (m, T, rad); results are in people's units (mm, mT, deg),
the units in the key names, as the command's ``--json`` prints them.

Modules, one per module of ``magtwin.cli`` and named as it (the command ``magtwin X`` is ``cli.<group>.cmd_X``
calling ``jobs.<group>.X``): ``twin`` (info, field, ik, scan, ramp, workspace, collisions, plan, design,
export-model), ``scene`` (scene files: import, build, check, move, add, touch, register), ``place`` (the setup
search), ``sweep`` (the wrist-roll sweep), ``calibration`` (ODMR, NV, the Hall calibration, the error budget),
``bridge`` (emulators, run, teach, run logs) and ``rehearse`` (rehearse, track, session).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class JobResult:
    """A command's result: ``summary`` (JSON-able, people's units) and the one ``line`` printed without --json."""

    summary: dict
    line: str
    written_to: Path | None = None
    exit_code: int = 0
    notes: list[str] = field(default_factory=list)  # warnings, printed on stderr

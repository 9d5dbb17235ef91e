"""The ``magtwin`` command. mT, mm and degrees here; SI inside.

Each command parses its arguments (every number checked by ``magtwin.cli.options``), calls one function of
``magtwin.jobs`` and prints its result. Every user error ends as one line on stderr (``magtwin CMD: error:
...``) and exit status 2; no traceback, whatever the input. Only this package's own modules and the standard
library are imported before a command runs, so ``magtwin --help`` is instant.
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

from magtwin.cli.options import EXIT_USAGE, Parser

EXIT_INTERNAL = 1


def build_parser() -> argparse.ArgumentParser:
    from magtwin.cli import bridge, calibration, console, place, rehearse, sweep, twin
    from twin._version import __version__

    parser = Parser(prog="magtwin", description="Digital twin and hardware bridge for robotic vector-field "
                                                "alignment of spin-based quantum sensors.")
    parser.add_argument("--version", action="version", version=f"magtwin {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for module in (twin, place, sweep, calibration, bridge, rehearse, console):
        module.add_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    import warnings

    warnings.filterwarnings("ignore", category=RuntimeWarning)  # numpy overflow notes: inputs are checked instead
    if not os.environ.get("DISPLAY"):  # pictures (scene build's views) render off-screen without a display
        os.environ.setdefault("MUJOCO_GL", "egl")
    args = build_parser().parse_args(argv)
    from twin.core.progress import Progress

    before = Progress.quiet, Progress.silent  # restored after: a caller in the same process keeps its own
    Progress.quiet = bool(getattr(args, "quiet", False))
    Progress.silent = bool(getattr(args, "json", False))  # nothing beside the JSON but one-line errors
    from twin.model import web_viewer

    web_viewer.send_announcements_to(sys.stderr if getattr(args, "json", False) else None)  # stdout: the JSON
    try:
        status = _run(args)
        if status in (0, 3):  # done, or stopped safely: the page keeps the finished recording until Ctrl-C
            web_viewer.serve_until_interrupted()
        return status
    finally:
        web_viewer.stop_all()
        Progress.quiet, Progress.silent = before


def _run(args) -> int:
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print(f"magtwin {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `magtwin ... | head`: the reader left
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as err:  # noqa: BLE001 - the one place every error becomes one line
        return _report(args.command, err)


def _report(command: str, err: Exception) -> int:
    from twin.core.errors import MagtwinError

    if isinstance(err, MagtwinError):
        print(f"magtwin {command}: error: {_one_line(err)}", file=sys.stderr)
        return EXIT_USAGE
    if os.environ.get("MAGTWIN_DEBUG"):
        raise err
    print(f"magtwin {command}: internal error: {type(err).__name__}: {_one_line(err)} (a bug in magtwin; "
          f"MAGTWIN_DEBUG=1 shows the traceback)", file=sys.stderr)
    return EXIT_INTERNAL


def _one_line(err: Exception) -> str:
    text = " ".join(str(err).split())
    return text[:2000] or type(err).__name__

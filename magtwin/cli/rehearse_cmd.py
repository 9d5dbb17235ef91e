"""magtwin rehearse: the whole experiment on the simulated bench (the main job)."""
from __future__ import annotations

from magtwin.cli.options import add_json
from magtwin.cli.output import emit


def add_commands(sub) -> None:
    p = sub.add_parser("rehearse", help="the whole experiment on the simulated bench (the main job)")
    p.add_argument("--scene", help="override the experiment's scene (default confocal)")
    p.add_argument("--experiment", metavar="FILE.toml", help="experiment file (default assets/experiments/default.toml)")
    p.add_argument("--out", default="rehearsal", metavar="DIR", help="output folder (default ./rehearsal)")
    p.add_argument("--rerun", metavar="TARGET", help="out.rrd, spawn or connect[=ADDR] (default DIR/rehearsal.rrd)")
    add_json(p)
    p.set_defaults(func=cmd_rehearse)


def cmd_rehearse(args) -> int:
    from magtwin.rehearsal import rehearse_job

    return emit(args, rehearse_job(args.experiment, scene=args.scene, out=args.out, rerun=args.rerun))

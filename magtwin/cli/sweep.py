"""``magtwin sweep``: the field turned through a plane at the sensor with the wrist roll (``magtwin.jobs.sweep``)."""
from __future__ import annotations

from magtwin.cli.options import add_json, add_planner, add_setup_options, number, setup_from_args
from magtwin.cli.output import emit


def add_commands(sub) -> None:
    p = sub.add_parser("sweep", help="turn the field through a plane at the sensor with joint 6 (a transverse "
                                     "magnet), against whole-arm motion with a cylinder")
    add_setup_options(p)
    add_json(p)
    p.add_argument("--plane", choices=["xy", "yz", "zx"], default="xy",
                   help="plane of the sensor frame; angles from its first axis to its second (default xy)")
    p.add_argument("--range-deg", nargs=2, type=number(-360, 360), default=(0.0, 270.0), metavar=("A0", "A1"),
                   help="field angles to sweep (default 0 270)")
    p.add_argument("--step-deg", type=number(0.1, 180), default=10.0, help="angle step (default 10)")
    p.add_argument("--field-mT", type=number(0, 1000, open_lo=True), default=5.0, help="|B| (default 5)")
    p.add_argument("--compare-tool", metavar="TOOL.toml", help="the magnet of the whole-arm sweep (default: the "
                                                                 "default cylinder)")
    add_planner(p, "motion planner (default roadmap)")
    p.add_argument("--out", metavar="DIR", help="write sweep.csv, sweep.png, plan.json and summary.json here")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args) -> int:
    from magtwin.jobs.sweep import sweep
    from twin.bench.config import load_tool

    compare = load_tool(args.compare_tool) if args.compare_tool else None
    return emit(args, sweep(setup_from_args(args), field_T=args.field_mT * 1e-3, plane=args.plane,
                            range_deg=args.range_deg, step_deg=args.step_deg, compare_tool=compare,
                            planner=args.planner, out=args.out))

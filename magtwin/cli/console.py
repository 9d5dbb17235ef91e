"""``magtwin console``: one browser page to set, watch and stop the field."""
from __future__ import annotations

from magtwin.cli.options import FINITE, add_robot_options, add_setup_options, number, setup_from_args


def add_commands(sub) -> None:
    from magtwin.jobs.console import DEFAULT_BIND

    p = sub.add_parser("console", help="a browser page to set, watch and stop the field (docs/console.md)")
    add_setup_options(p)
    add_robot_options(p, hall=True)
    p.add_argument("--bind", default=DEFAULT_BIND, metavar="HOST:PORT",
                   help="where the page is served (loopback by default; any other address needs the printed token "
                        "for every request)")
    p.add_argument("--speed", type=number(0, 0.5, open_lo=True), default=0.3,
                   help="fraction of the maximum joint velocity (<= 0.5)")
    p.add_argument("--nv-axis", nargs=3, type=FINITE, metavar=("X", "Y", "Z"),
                   help="the NV axis in the sensor frame, for fields in the nv frame")
    p.set_defaults(func=cmd_console)


def cmd_console(args) -> int:
    from magtwin.jobs.console import console

    return console(setup_from_args(args), robot=args.robot, client=args.client, hall=args.hall,
                   calibration=args.calibration or args.base, bind=args.bind, speed=args.speed, nv_axis=args.nv_axis)

"""``magtwin place``: where to bolt the robot and which magnet to buy (``magtwin.jobs.place``)."""
from __future__ import annotations

from magtwin.cli.options import SEED, add_json, add_setup_options, add_workers, number, setup_from_args
from magtwin.cli.output import emit

COORD_MM = number(-2000, 2000)
YAW_DEG = number(-180, 180)


def add_commands(sub) -> None:
    p = sub.add_parser("place", help="search robot base poses and magnets for the best designed field coverage")
    add_setup_options(p)
    add_json(p)
    p.add_argument("--region", nargs=4, type=COORD_MM, metavar=("X0", "X1", "Y0", "Y1"),
                   help="where the base may stand, mm in the world frame (default: the table within reach)")
    p.add_argument("--yaw-deg", nargs=2, type=YAW_DEG, metavar=("A0", "A1"),
                   help="base yaw range to search (default: the base faces the sensor)")
    p.add_argument("--yaw-step-deg", type=number(1, 180), default=45.0, help="yaw step in the range (default 45)")
    p.add_argument("--magnets", metavar="CATALOGUE.toml", help="magnets to choose from (default: the built-in 4)")
    p.add_argument("--fields-mT", "--field-mT", dest="fields_mT", nargs="+", type=number(0, 1000, open_lo=True),
                   default=[5.0], help="|B| at the sensor, one or more (default 5; --field-mT is the same)")
    p.add_argument("--sphere", choices=["octant", "full"], default="octant", help="directions to cover")
    p.add_argument("--step-deg", type=number(1, 90), default=15.0, help="direction grid step (default 15)")
    p.add_argument("--grid-mm", type=number(10, 1000), default=150.0, help="base lattice step (default 150 mm)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the refinement (default 0)")
    p.add_argument("--screen", choices=["quick", "full"], default="quick",
                   help="design methods of the screen: quick, axis and field-ik (default); full, the whole auto "
                        "(the final stage always designs with the whole auto)")
    p.add_argument("--dask", metavar="tcp://HOST:PORT", help="evaluate setups on this Dask scheduler")
    add_workers(p)
    p.add_argument("--out", metavar="DIR", help="write summary.json, ranking.csv, the maps, best_setup.toml here")
    p.set_defaults(func=cmd_place)


def cmd_place(args) -> int:
    from magtwin.jobs.place import place

    return emit(args, place(setup_from_args(args), fields_T=tuple(b * 1e-3 for b in args.fields_mT),
                            sphere=args.sphere, step_deg=args.step_deg, magnets_file=args.magnets,
                            region_mm=args.region, yaw_deg=args.yaw_deg, yaw_step_deg=args.yaw_step_deg,
                            grid_mm=args.grid_mm, seed=args.seed, out=args.out, workers=args.workers,
                            dask=args.dask, progress=not args.json, screen=args.screen))

"""magtwin rehearse: the whole experiment on the simulated bench (the main job); magtwin track: a tumbling NV
followed on the simulated bench; magtwin session: many sites, each with an unknown NV axis."""
from __future__ import annotations

from magtwin.cli.options import SEED, add_json, add_rerun, add_robot_options, number, rerun_target
from magtwin.cli.output import emit


def add_commands(sub) -> None:
    p = sub.add_parser("rehearse", help="the whole experiment on the simulated bench (the main job)")
    p.add_argument("--scene", help="override the experiment's scene (default confocal)")
    p.add_argument("--experiment", metavar="FILE.toml", help="experiment file (default assets/experiments/default.toml)")
    p.add_argument("--bench", choices=["real", "ideal"], default=None,
                   help="real: every documented error source drawn (default, the bench a lab has); ideal: an exact "
                        "arm and magnet with only the experiment's sensor errors")
    p.add_argument("--out", default="rehearsal", metavar="DIR", help="output folder (default ./rehearsal)")
    p.add_argument("--rerun", metavar="TARGET", type=rerun_target,
                   help="out.rrd, spawn, connect[=ADDR] or web[=[HOST:]PORT] (default DIR/rehearsal.rrd)")
    add_json(p)
    p.set_defaults(func=cmd_rehearse)
    _track_command(sub)
    p = sub.add_parser("session", help="many sites, each with an unknown NV axis: find each, align the field there")
    p.add_argument("session", metavar="SESSION.toml", help="[session] scene, field_mT, seed; [[site]] name, sensor_mm")
    _logged_output(p, "session.jsonl (one record per site), session.json", "session")
    p.set_defaults(func=cmd_session)


def _logged_output(p, writes: str, what: str) -> None:
    """--out (required), --resume, --rerun and --json of a command that logs as it goes and can go on."""
    p.add_argument("--out", required=True, metavar="DIR", help=writes)
    p.add_argument("--resume", action="store_true", help=f"go on with the interrupted {what} logged in DIR")
    add_rerun(p)
    add_json(p)


def _track_command(sub) -> None:
    p = sub.add_parser("track", help="follow a tumbling NV with the field (simulated bench), against hold and re-fit")
    p.add_argument("--scene", help="scene (default confocal, or the setup file's)")
    p.add_argument("--setup", metavar="SETUP.toml", help="a setup file (base pose, magnet), e.g. magtwin place's "
                                                         "best_setup.toml")
    p.add_argument("--diffusion-deg2-per-s", type=number(0, 100), required=True,
                   help="rotational diffusion of the NV axis (<theta^2> = 4 D t)")
    p.add_argument("--duration-s", type=number(1, 86_400), required=True, help="simulated time")
    p.add_argument("--odmr-s", type=number(0.01, 600), default=2.0, help="time per ODMR measurement (default 2)")
    p.add_argument("--odmr-noise-MHz", type=number(0.001, 100), default=0.2, help="noise per line (default 0.2)")
    p.add_argument("--field-range-mT", "--field-mT", dest="field_range_mT", nargs=2, type=number(0.5, 100),
                   default=(5.0, 20.0), metavar=("LO", "HI"),
                   help="range of field magnitudes the tracker may choose (default 5 20; --field-mT is the same)")
    p.add_argument("--axis-deg", nargs=2, type=number(-180, 180), default=(50.0, 40.0), metavar=("AY", "AZ"),
                   help="the hidden NV's axis at the start, alpha_y alpha_z (default 50 40)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the NV's path and the noise (default 0)")
    add_robot_options(p)
    p.add_argument("--calibration", metavar="CAL.toml", help="a calibration (magtwin calibrate fit) for the twin")
    _logged_output(p, "track.json, track.png, track.jsonl, track.rrd", "track")
    p.set_defaults(func=cmd_track)


def cmd_rehearse(args) -> int:
    from magtwin.jobs import rehearse as jobs

    return emit(args, jobs.rehearse(args.experiment, scene=args.scene, out=args.out, rerun=args.rerun, bench=args.bench))


def cmd_track(args) -> int:
    import math

    from magtwin.jobs import rehearse as jobs

    bench = jobs.track_bench(args.scene, args.setup, D_rad2_per_s=math.radians(math.radians(args.diffusion_deg2_per_s)),
                             duration_s=args.duration_s, odmr_s=args.odmr_s, noise_Hz=args.odmr_noise_MHz * 1e6,
                             field_range_T=tuple(f * 1e-3 for f in args.field_range_mT), seed=args.seed,
                             axis_deg=tuple(args.axis_deg), robot=args.robot, client=args.client,
                             calibration=args.calibration or "")
    return emit(args, jobs.track(bench, args.out, args.rerun, args.resume, progress=not args.json))


def cmd_session(args) -> int:
    from magtwin.jobs import rehearse as jobs

    return emit(args, jobs.session(args.session, args.out, args.resume, progress=not args.json, rerun=args.rerun))

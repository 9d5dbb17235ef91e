"""The twin's commands: info, field, ik, scan, ramp, workspace, collisions, plan, design, export-model, scene import."""
from __future__ import annotations

import math

from magtwin.cli.options import (
    FINITE,
    SEED,
    Parser,
    add_field_or_distance,
    add_json,
    add_planner,
    add_rerun,
    add_sample_options,
    add_setup_options,
    add_workers,
    field_and_distance,
    number,
    per_arm,
    sample_size_m,
    setup_from_args,
)
from magtwin.cli.output import emit
from twin.design.methods import AUTO, METHODS
from twin.design.two_arms import OBJECTIVES

ALPHA_Y = number(-90, 90)
ALPHA_Z = number(-180, 180)
STEP = number(0.1, 90)


def add_commands(sub) -> None:
    _pose_commands(sub)
    _grid_commands(sub)
    _motion_commands(sub)
    _scene_commands(sub)


def _pose_commands(sub) -> None:
    p = _command(sub, "info", cmd_info, "joints and ranges, tool mass, magnet moment, sensor pose")
    p = _command(sub, "field", cmd_field, "B at the sensor for one joint configuration")
    p.add_argument("--joints", nargs="+", action=per_arm(6), type=FINITE, required=True, metavar="Q",
                   help="joint_1..joint_6 in degrees (radians with --rad); 6 per arm, in the setup's order")
    p.add_argument("--rad", action="store_true", help="--joints are in radians")
    p.add_argument("--model", choices=["exact", "dipole"], default="exact", help="field model (default exact)")
    p.add_argument("--gradient", action="store_true",
                   help="report the gradient tensor at the sensor, dB_i/dx_j in mT/mm, sensor frame")
    add_sample_options(p)

    p = _command(sub, "ik", cmd_ik, "every IK branch of magnet targets (centre and axis), with why each is usable")
    p.add_argument("--targets", required=True, metavar="TARGETS.csv",
                   help="CSV x_mm,y_mm,z_mm,ax,ay,az: magnet centre (mm) and magnet axis, world frame")


def _grid_commands(sub) -> None:
    p = _command(sub, "scan", cmd_scan, "octant scan of field directions (seed paper Fig. 2B)", rerun=True)
    add_field_or_distance(p)
    p.add_argument("--step-deg", type=STEP, default=10.0, help="grid step in alpha_y and alpha_z (default 10)")
    p.add_argument("--alpha-y-deg", nargs=2, type=ALPHA_Y, default=(0.0, 90.0), metavar=("LO", "HI"),
                   help="alpha_y range (default 0 90)")
    p.add_argument("--alpha-z-deg", nargs=2, type=ALPHA_Z, default=(0.0, 90.0), metavar=("LO", "HI"),
                   help="alpha_z range (default 0 90)")
    p.add_argument("--perturb", action="store_true",
                   help="apply the error model: 0.5 mm / 0.1 deg repeatability, 2 %% polarization, Hall 0.1 mT noise, "
                        "0.13 mT LSB")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the error model")
    add_workers(p)
    p.add_argument("--out", metavar="DIR", help="write scan.csv, scan.png and summary.json here")

    p = _command(sub, "ramp", cmd_ramp, "linear |B| ramp along one direction (seed paper Fig. 2C)")
    p.add_argument("--alpha-y-deg", type=ALPHA_Y, default=0.0, help="field direction (default 0)")
    p.add_argument("--alpha-z-deg", type=ALPHA_Z, default=0.0, help="field direction (default 0)")
    p.add_argument("--b-min-mT", type=number(0, 1000), default=0.0, help="ramp start (default 0; 0 itself is not makeable)")
    p.add_argument("--b-max-mT", type=number(0, 1000, open_lo=True), default=10.0, help="ramp end (default 10)")
    p.add_argument("--steps", type=number(1, 10_000, integer=True), default=20, help="number of steps (default 20)")
    p.add_argument("--lattice-mm", type=number(0.001, 10), default=0.5, help="robot position resolution (default 0.5)")
    p.add_argument("--out", metavar="DIR", help="write ramp.csv, ramp.png and summary.json here")

    p = _command(sub, "workspace", cmd_workspace, "reachable TCP volume and dexterity (paper Supp. Fig. 2)")
    add_field_or_distance(p)
    p.add_argument("--voxel-mm", type=number(1, 500), default=50.0, help="voxel side of the volume map (default 50)")
    p.add_argument("--samples", type=number(1, 5_000_000, integer=True), default=100_000,
                   help="random configurations (default 100000)")
    p.add_argument("--slice-z-mm", type=number(-500, 1000), help="height of the dexterity slice (default: the sensor's)")
    p.add_argument("--spacing-mm", type=number(10, 1000), default=150.0, help="dexterity slice spacing (default 150)")
    p.add_argument("--directions", type=number(1, 2000, integer=True), default=26,
                   help="field directions per point (default 26)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the samples (default 0)")
    add_workers(p)
    p.add_argument("--out", metavar="DIR", help="write workspace.png and summary.json here")

    p = _command(sub, "collisions", cmd_collisions, "collision map of the axis-aligned poses (paper Fig. 3A)")
    add_field_or_distance(p)
    _sphere(p)
    p.add_argument("--alpha-y-deg", nargs=2, type=ALPHA_Y, metavar=("LO", "HI"), help="override the alpha_y range")
    p.add_argument("--alpha-z-deg", nargs=2, type=ALPHA_Z, metavar=("LO", "HI"), help="override the alpha_z range")
    p.add_argument("--step-deg", type=STEP, default=10.0, help="grid step in alpha_y and alpha_z (default 10)")
    add_workers(p)
    p.add_argument("--out", metavar="DIR", help="write collisions.csv, collisions.png and summary.json here")


def _motion_commands(sub) -> None:
    p = _command(sub, "plan", cmd_plan, "plan collision-free motion through a sequence of targets", json=False, rerun=True)
    p.add_argument("--targets", default="octant", help="octant, full, or a CSV with alpha_y_deg, alpha_z_deg")
    add_field_or_distance(p)
    p.add_argument("--step-deg", type=STEP, default=10.0, help="grid step for octant/full (default 10)")
    _planner(p)
    p.add_argument("--timeout-s", type=number(0, 60, open_lo=True), default=None,
                   help="a wall-clock cap on each motion's planning (default none: a fixed iteration budget, so the "
                        "same plan on any machine)")
    _order(p)
    p.add_argument("--out", required=True, metavar="PLAN.json", help="the plan file to write")

    p = _command(sub, "design", cmd_design, "collision-free field design over the sphere (Fig. 3B-E and beyond)",
                 rerun=True)
    _sphere(p)
    p.add_argument("--field-mT", type=number(0, 1000, open_lo=True), default=5.0, help="|B| at the sensor (default 5 mT)")
    p.add_argument("--method", choices=METHODS, default=AUTO,
                   help="auto runs every method and takes, per target, the first within tolerance")
    p.add_argument("--step-deg", type=STEP, default=10.0, help="grid step in alpha_y and alpha_z (default 10)")
    _planner(p)
    _order(p)
    add_workers(p)
    p.add_argument("--objective", choices=OBJECTIVES, default="default",
                   help="how each target's design is chosen: default (clearance, joint travel), uniform (the least "
                        "spread over the sample), gradient (two arms: d|B|/ds as asked)")
    add_sample_options(p)
    p.add_argument("--gradient-mT-per-mm", type=number(-100, 100), metavar="G",
                   help="with --objective gradient: d|B|/ds wanted along --gradient-direction")
    p.add_argument("--gradient-direction", nargs=3, type=FINITE, metavar=("X", "Y", "Z"),
                   help="with --objective gradient: the direction s, sensor frame")
    p.add_argument("--out", metavar="DIR", help="write design.csv, design.png, plan.json and summary.json here")


def _scene_commands(sub) -> None:
    p = _command(sub, "export-model", cmd_export_model,
                 "write the assembled model (with the field plugin's sensors) as DIR/model.xml for plain MuJoCo")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for model.xml")

    scene = sub.add_parser("scene", help="manage scenes").add_subparsers(dest="scene_command", required=True,
                                                                        parser_class=Parser)
    p = scene.add_parser("import", help="import your own setup from a mesh (convex decomposition with coacd)")
    p.add_argument("mesh", help="mesh file: .stl, .obj or .ply")
    p.add_argument("--name", required=True, help="scene name for --scene NAME")
    p.add_argument("--units", choices=["mm", "m"], required=True, help="units of the mesh file")
    p.add_argument("--pose", nargs=6, type=number(-1e4, 1e4), default=(0, 0, 0, 0, 0, 0),
                   metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
                   help="mesh placement relative to the world: position in --units, angles in deg")
    p.add_argument("--sample", nargs=3, type=number(-1e4, 1e4), required=True, metavar=("X", "Y", "Z"),
                   help="sensor (sample) position in the world frame, in --units")
    add_json(p)
    p.set_defaults(func=cmd_scene_import)
    from magtwin.cli import scene as scene_cmds

    scene_cmds.add_scene_file_commands(scene)


def _order(p) -> None:
    p.add_argument("--order", choices=["tour", "meander"], default="tour",
                   help="tour: the targets in the least arm time (default); meander: the paper's row-by-row order "
                        "(a targets file: its own order)")


def _command(sub, name, func, help_text, *, json=True, rerun=False):
    p = sub.add_parser(name, help=help_text)
    add_setup_options(p)
    if json:
        add_json(p)
    if rerun:
        add_rerun(p)
    p.set_defaults(func=func)
    return p


def _sphere(p) -> None:
    p.add_argument("--sphere", choices=["octant", "full"], default="octant",
                   help="octant: alpha_y, alpha_z in [0, 90]; full: the whole sphere")


def _planner(p) -> None:
    add_planner(p, "roadmap: the scene's cached multi-query roadmap (RRTConnect where it cannot answer)")


def _jobs():
    from magtwin.jobs import twin as twin_jobs

    return twin_jobs


def cmd_info(args) -> int:
    return emit(args, _jobs().info(setup_from_args(args)))


def cmd_field(args) -> int:
    q = args.joints if args.rad else [math.radians(v) for v in args.joints]
    return emit(args, _jobs().field(setup_from_args(args), q, model=args.model, gradient=args.gradient,
                                    sample_size_m=sample_size_m(args), nv_axis=args.nv_axis))


def cmd_ik(args) -> int:
    return emit(args, _jobs().ik(setup_from_args(args), args.targets))


def cmd_scan(args) -> int:
    field_T, distance = field_and_distance(args)
    return emit(args, _jobs().scan(setup_from_args(args), field_T=field_T, distance_m=distance,
                                   alpha_y_deg=args.alpha_y_deg, alpha_z_deg=args.alpha_z_deg, step_deg=args.step_deg,
                                   perturb=args.perturb, seed=args.seed, out=args.out, rerun=args.rerun,
                                   workers=args.workers, progress=not args.json))


def cmd_ramp(args) -> int:
    return emit(args, _jobs().ramp(setup_from_args(args), alpha_y_deg=args.alpha_y_deg, alpha_z_deg=args.alpha_z_deg,
                                   b_min_T=args.b_min_mT * 1e-3, b_max_T=args.b_max_mT * 1e-3, steps=args.steps,
                                   lattice_m=args.lattice_mm * 1e-3, out=args.out))


def cmd_workspace(args) -> int:
    field_T, distance = field_and_distance(args)
    return emit(args, _jobs().workspace(
        setup_from_args(args), field_T=field_T, distance_m=distance, voxel_m=args.voxel_mm * 1e-3,
        samples=args.samples, slice_z_m=None if args.slice_z_mm is None else args.slice_z_mm * 1e-3,
        spacing_m=args.spacing_mm * 1e-3, directions=args.directions, seed=args.seed, out=args.out,
        workers=args.workers))


def cmd_collisions(args) -> int:
    field_T, distance = field_and_distance(args)
    return emit(args, _jobs().collisions(setup_from_args(args), field_T=field_T, distance_m=distance,
                                         sphere=args.sphere, alpha_y_deg=args.alpha_y_deg,
                                         alpha_z_deg=args.alpha_z_deg, step_deg=args.step_deg, out=args.out,
                                         workers=args.workers))


def cmd_plan(args) -> int:
    field_T, distance = field_and_distance(args)
    return emit(args, _jobs().plan(setup_from_args(args), out=args.out, targets=args.targets, field_T=field_T,
                                   distance_m=distance, step_deg=args.step_deg, planner=args.planner,
                                   timeout_s=args.timeout_s, rerun=args.rerun, order=args.order))


def cmd_design(args) -> int:
    return emit(args, _jobs().design(setup_from_args(args), field_T=args.field_mT * 1e-3, sphere=args.sphere,
                                     method=args.method, step_deg=args.step_deg, planner=args.planner, out=args.out,
                                     rerun=args.rerun, workers=args.workers, progress=not args.json,
                                     order=args.order, objective=args.objective, sample_size_m=sample_size_m(args),
                                     gradient=_gradient_goal(args)))


def _gradient_goal(args):
    """(T/m, direction) of --gradient-mT-per-mm and --gradient-direction (mT/mm = T/m), None when neither is
    given; one without the other is the job's refusal."""
    if args.gradient_mT_per_mm is None and args.gradient_direction is None:
        return None
    if args.gradient_mT_per_mm is None or args.gradient_direction is None:
        from twin.core.errors import ConfigError

        raise ConfigError("--gradient-mT-per-mm and --gradient-direction go together")
    return args.gradient_mT_per_mm, args.gradient_direction


def cmd_export_model(args) -> int:
    return emit(args, _jobs().export_model(setup_from_args(args), out=args.out))


def cmd_scene_import(args) -> int:
    return emit(args, _jobs().scene_import(args.mesh, name=args.name, units=args.units, pose=args.pose,
                                           sample=args.sample))


"""Scene-file commands: ``magtwin scene build``, ``scene add``, ``scene move``, ``scene register``,
``scene accept``."""
from __future__ import annotations

from magtwin.cli.options import SEED, add_json, add_robot_options, number
from magtwin.cli.output import emit

MM = number(-2000, 2000)
DEG = number(-360, 360)
UNIT = number(0, 1)


def add_scene_file_commands(scene) -> None:
    p = scene.add_parser("build", help="build a scene file (parts from STEP and mesh files) into DIR/scene.xml")
    p.add_argument("scene_file", metavar="SCENE.toml", help="the scene file (docs/scene_files.md)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for scene.xml, scene.json, scene.rrd, views/")
    p.add_argument("--no-views", action="store_true", help="skip the PNG views and the rerun recording")
    add_json(p)
    p.set_defaults(func=cmd_scene_build)
    p = scene.add_parser("add", help="add a part (a STEP or mesh file) to a scene file")
    p.add_argument("scene_file", metavar="SCENE.toml", help="the scene file to edit")
    p.add_argument("part_file", metavar="FILE", help="the part: .step/.stp, .stl, .obj, .ply, .glb, .gltf, .3mf")
    _pose(p)
    p.add_argument("--name", help="the part's name (default: the file's stem and its index)")
    p.add_argument("--units", choices=["mm", "m"], help="a mesh file's unit (default mm; STEP keeps its own)")
    p.add_argument("--color", nargs=4, type=UNIT, metavar=("R", "G", "B", "A"), help="colour, 0..1 each")
    _hole(p)
    add_json(p)
    p.set_defaults(func=cmd_scene_add)
    p = scene.add_parser("move", help="give a part of a scene file a new pose")
    p.add_argument("scene_file", metavar="SCENE.toml", help="the scene file to edit")
    p.add_argument("part", help="the part's name")
    _pose(p)
    _hole(p)
    add_json(p)
    p.set_defaults(func=cmd_scene_move)
    _register(scene)
    p = scene.add_parser("accept", help="accept a scene file's registration: its placement uncertainty to 0")
    p.add_argument("scene_file", metavar="SCENE.toml", help="a scene file register --write has written")
    add_json(p)
    p.set_defaults(func=cmd_scene_accept)


def _hole(p) -> None:
    p.add_argument("--hole", nargs=2, type=number(-200, 200, integer=True), metavar=("I", "J"),
                   help="place on this breadboard hole ([breadboard] in the file): --pose-mm-deg is then relative "
                        "to it")


def _pose(p) -> None:
    p.add_argument("--pose-mm-deg", nargs=6, type=number(-2000, 2000), required=True,
                   metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
                   help="the file's origin in the world (mm) and its turn (deg, extrinsic x-y-z)")


def _register(scene) -> None:
    p = scene.add_parser("register", help="touch the scene's features with the tool tip and fit where the "
                                          "apparatus really is")
    p.add_argument("scene_file", metavar="SCENE.toml", help="the scene file, with [[part.feature]] tables")
    add_robot_options(p)
    p.add_argument("--truth-shift-mm", nargs=3, type=number(-50, 50), metavar=("X", "Y", "Z"),
                   help="rehearsal: the simulated apparatus is shifted this far from its file (world axes, mm)")
    p.add_argument("--truth-rpy-deg", nargs=3, type=number(-30, 30), metavar=("R", "P", "Y"),
                   help="rehearsal: ... and turned about the sample point (extrinsic x-y-z, deg)")
    p.add_argument("--write", action="store_true",
                   help="write the fitted pose into the scene file (refused with --truth-*)")
    p.add_argument("--seed", type=SEED, default=0, help="of the simulated repeatability noise (default 0)")
    add_json(p)
    p.set_defaults(func=cmd_scene_register)


def _jobs():
    from magtwin.jobs import scene as scene_jobs

    return scene_jobs


def cmd_scene_build(args) -> int:
    return emit(args, _jobs().scene_build(args.scene_file, out=args.out, views=not args.no_views))


def cmd_scene_add(args) -> int:
    return emit(args, _jobs().scene_add(args.scene_file, file=args.part_file, pose_mm_deg=args.pose_mm_deg,
                                        name=args.name, units=args.units, color=args.color, hole=args.hole))


def cmd_scene_move(args) -> int:
    return emit(args, _jobs().scene_move(args.scene_file, part=args.part, pose_mm_deg=args.pose_mm_deg,
                                         hole=args.hole))


def cmd_scene_accept(args) -> int:
    return emit(args, _jobs().scene_accept(args.scene_file))


def cmd_scene_register(args) -> int:
    from twin.core.progress import Progress

    bar = Progress("touching features")
    result = _jobs().scene_register(args.scene_file, robot=args.robot, client=args.client,
                                    truth_shift_mm=args.truth_shift_mm, truth_rpy_deg=args.truth_rpy_deg,
                                    write=args.write, seed=args.seed, progress=bar)
    bar.done(f"{result.summary['n_points']} points")
    return emit(args, result)

"""The ``magtwin`` command. mT, mm and degrees here; SI inside.

Every user error ends as one line on stderr (``magtwin: error: ...``) and exit status 2; no traceback.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from twin.config import load_tool
from twin.errors import MagtwinError
from twin.setup import SensorPose, Setup

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not usage + message
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _setup_options() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("setup (scene, tool, sensor)")
    g.add_argument("--scene", default="free", help="built-in scene name or path to a scene .xml (default: free)")
    g.add_argument("--tool", metavar="FILE.toml", help="magnet tool description (default: assets/tools/default.toml)")
    g.add_argument("--grade", help="magnet grade, e.g. N42, N52 (overrides the tool file)")
    g.add_argument("--polarization-T", type=float, help="magnet polarization in tesla (instead of a grade)")
    g.add_argument("--magnet-count", type=int, help="number of stacked magnets")
    g.add_argument("--magnet-diameter-mm", type=float)
    g.add_argument("--magnet-length-mm", type=float)
    g.add_argument("--hole", choices=["none", "radial", "axial"])
    g.add_argument("--hole-diameter-mm", type=float)
    g.add_argument("--polarity", choices=["toward", "away"], help="north face toward or away from the sensor")
    g.add_argument("--sensor-mm", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="sensor position in the world frame, mm (default: the scene's; free scene 380 80 100)")
    g.add_argument("--sensor-rpy-deg", nargs=3, type=float, metavar=("ROLL", "PITCH", "YAW"),
                   help="sensor axes relative to the world, deg (default 0 0 0)")
    g.add_argument("--background-mT", nargs=3, type=float, metavar=("BX", "BY", "BZ"),
                   help="constant background field, world frame, mT (default 0 0 0)")
    g.add_argument("--margin-mm", type=float, default=5.0, help="collision safety margin (default 5)")
    g.add_argument("--calibration", metavar="CAL.toml", help="apply a Hall calibration (magtwin calibrate fit)")
    return p


def setup_from_args(args: argparse.Namespace) -> Setup:
    magnet = {"grade": args.grade, "polarization_T": args.polarization_T, "count": args.magnet_count,
              "diameter_mm": args.magnet_diameter_mm, "length_mm": args.magnet_length_mm, "hole": args.hole,
              "hole_diameter_mm": args.hole_diameter_mm, "polarity": args.polarity}
    if args.polarization_T is not None and args.grade is None:
        magnet["grade"] = None
    tool = load_tool(args.tool, overrides={"magnet": magnet})
    sensor = None  # the scene's own sensor site
    if args.sensor_mm or args.sensor_rpy_deg:
        sensor = SensorPose(position_m=tuple(np.array(args.sensor_mm) * 1e-3) if args.sensor_mm else None,
                            rpy_rad=tuple(np.radians(args.sensor_rpy_deg)) if args.sensor_rpy_deg else (0.0, 0.0, 0.0))
    background = tuple(np.array(args.background_mT) * 1e-3) if args.background_mT else (0.0, 0.0, 0.0)
    setup = Setup(scene=args.scene, tool=tool, sensor=sensor, background_T=background, margin_m=args.margin_mm * 1e-3)
    if getattr(args, "calibration", None):
        from calibration.calfile import apply_calibration, load_calibration

        setup = apply_calibration(setup, load_calibration(args.calibration))
    return setup


def emit(args: argparse.Namespace, summary: dict, line: str, written_to=None) -> int:
    """A command's result: the summary as JSON with --json, else one line for people (saying where files went)."""
    if getattr(args, "json", False):
        print(json.dumps(summary, indent=2))
    else:
        print(line + (f"; written to {written_to}" if written_to else ""))
    return 0


def _rounded(x, digits=6):
    return np.round(np.asarray(x, float), digits).tolist()


def cmd_info(args) -> int:
    from twin.twin import Twin

    twin = Twin(setup_from_args(args))
    setup, tool = twin.setup, twin.setup.tool
    info = {
        "scene": str(setup.scene),
        "joints": [{"name": n, "lower_deg": round(float(np.degrees(lo)), 3), "upper_deg": round(float(np.degrees(hi)), 3)}
                   for n, (lo, hi) in zip(twin.joint_names, twin.joint_range)],
        "tool": {
            "mass_kg": round(tool.mass_kg, 6), "magnets_mass_kg": round(tool.magnets_mass_kg, 6),
            "holder_mass_kg": round(tool.holder.mass_kg, 6), "payload_kg": 0.3,
            "magnet_moment_Am2": round(tool.moment_Am2, 6), "magnet_count": tool.count,
            "magnet_diameter_mm": tool.magnet.diameter_m * 1e3, "magnet_length_mm": tool.magnet.length_m * 1e3,
            "grade": tool.magnet.grade, "polarization_T": tool.magnet.polarization_T, "hole": tool.magnet.hole,
            "hole_diameter_mm": tool.magnet.hole_diameter_m * 1e3 if tool.magnet.hole != "none" else None,
            "polarity": tool.polarity, "magnet_offset_mm": round(tool.magnet_offset_m * 1e3, 3),
        },
        "sensor": {"position_m": _rounded(twin.sensor_pos),
                   "rpy_deg": _rounded(np.degrees(Rotation.from_matrix(twin.sensor_rot).as_euler("xyz")), 4)},
        "margin_mm": setup.margin_m * 1e3,
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"scene {info['scene']}; sensor at {info['sensor']['position_m']} m, rpy {info['sensor']['rpy_deg']} deg")
    for j in info["joints"]:
        print(f"  {j['name']}: [{j['lower_deg']:8.2f}, {j['upper_deg']:8.2f}] deg")
    t = info["tool"]
    print(f"tool: {t['magnet_count']} x {tool.magnet.grade or f'{tool.magnet.polarization_T} T'} magnet "
          f"D{t['magnet_diameter_mm']:g} x {t['magnet_length_mm']:g} mm, hole {t['hole']}; "
          f"mass {t['mass_kg'] * 1e3:.1f} g of {t['payload_kg'] * 1e3:.0f} g payload; moment {t['magnet_moment_Am2']:.3f} A m^2")
    return 0


def cmd_field(args) -> int:
    from twin.twin import Twin

    twin = Twin(setup_from_args(args))
    q = np.array(args.joints, float)
    q = q if args.rad else np.radians(q)
    s = twin.state(twin.validate_joints(q), model=args.model)
    out = {
        "joints_deg": _rounded(np.degrees(s.q), 4),
        "B_sensor_mT": _rounded(s.B_sensor * 1e3),
        "B_world_mT": _rounded(s.B_world * 1e3),
        "B_magnitude_mT": round(float(np.linalg.norm(s.B_sensor) * 1e3), 6),
        "magnet_position_m": _rounded(s.magnet_pos),
        "magnet_axis_world": _rounded(s.magnet_axis),
        "distance_m": round(float(s.distance_m), 6),
        "field_model": args.model,
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    bs, bw = out["B_sensor_mT"], out["B_world_mT"]
    print(f"B at the sensor, sensor frame: ({bs[0]:.4f}, {bs[1]:.4f}, {bs[2]:.4f}) mT, |B| = {out['B_magnitude_mT']:.4f} mT")
    print(f"B at the sensor, world frame:  ({bw[0]:.4f}, {bw[1]:.4f}, {bw[2]:.4f}) mT")
    print(f"magnet centre {out['magnet_position_m']} m, axis {out['magnet_axis_world']}, "
          f"{out['distance_m'] * 1e3:.2f} mm from the sensor")
    return 0


def cmd_scan(args) -> int:
    from pathlib import Path

    from twin.figures import scan_figure
    from twin.io import write_csv, write_json
    from twin.scan import ErrorModel, grid, result_table, run_scan
    from twin.twin import Twin

    ay = grid(*args.alpha_y_deg, args.step_deg, "alpha_y")
    az = grid(*args.alpha_z_deg, args.step_deg, "alpha_z")
    twin = Twin(setup_from_args(args))
    errors = ErrorModel(seed=args.seed) if args.perturb else None
    field_T, distance = _field_and_distance(args)
    result = run_scan(twin, field_T=field_T, distance_m=distance, alpha_y=ay, alpha_z=az, errors=errors)
    summary = result.summary()
    summary["distance_mm"] = result.points[0].distance_m * 1e3
    ok = [p for p in result.points if p.reachable]
    _record_poses(args, twin, np.array([p.q for p in ok]), np.array([p.B_achieved for p in ok]) if ok else None,
                  np.array([p.B_design for p in ok]) if ok else None)
    if args.out:
        out = Path(args.out)
        header, rows = result_table(result)
        write_csv(out / "scan.csv", header, rows)
        scan_figure(result, out / "scan.png")
        write_json(out / "summary.json", summary)
    a = summary["angle_error_deg"]
    return emit(args, summary, f"{summary['n_reachable']}/{summary['n_targets']} reachable at "
                f"{summary['distance_mm']:.2f} mm; angular error mean {a['mean']:.3f} / median {a['median']:.3f} / "
                f"max {a['max']:.3f} deg; amplitude error mean {summary['amplitude_error_mT']['mean']:.4f} mT", args.out)


def cmd_ramp(args) -> int:
    from pathlib import Path

    from twin.figures import ramp_figure
    from twin.io import write_csv, write_json
    from twin.ramp import ramp_summary, ramp_table, ramp_targets, run_ramp
    from twin.scan import distance_limits, grid
    from twin.targets import direction
    from twin.twin import Twin

    ay = grid(args.alpha_y_deg, args.alpha_y_deg, 1, "alpha_y")[0]
    az = grid(args.alpha_z_deg, args.alpha_z_deg, 1, "alpha_z")[0]
    if not (args.lattice_mm > 0):
        raise MagtwinError(f"--lattice-mm must be positive, got {args.lattice_mm}")
    twin = Twin(setup_from_args(args))
    floor_T, ceiling_T = distance_limits(twin).field_range_T(twin.field)
    if args.b_max_mT * 1e-3 > ceiling_T:
        raise MagtwinError(f"--b-max-mT {args.b_max_mT:g} is more than the magnet makes with its face "
                           f"clear of the sensor: achievable {floor_T * 1e3:.3f}-{ceiling_T * 1e3:.1f} mT")
    targets = ramp_targets(args.b_min_mT * 1e-3, args.b_max_mT * 1e-3, args.steps, floor_T)
    steps = run_ramp(twin, direction(ay, az), targets, lattice_m=args.lattice_mm * 1e-3)
    summary = ramp_summary(steps)
    if args.out:
        out = Path(args.out)
        write_csv(out / "ramp.csv", *ramp_table(steps))
        ramp_figure(twin, steps, out / "ramp.png")
        write_json(out / "summary.json", summary)
    return emit(args, summary, f"{summary['n_steps']} steps {summary['b_min_mT']:.2f}-{summary['b_max_mT']:.2f} mT: "
                f"max error {summary['distance_only']['max_error_mT']:.4f} mT distance-only "
                f"({summary['distance_only']['max_error_below_5mT_mT']:.4f} below 5 mT), "
                f"{summary['tilt_assisted']['max_error_mT']:.5f} mT tilt-assisted", args.out)


def cmd_workspace(args) -> int:
    from pathlib import Path

    import numpy as np

    from twin.figures import workspace_figure
    from twin.ik import PoseIK
    from twin.io import write_json
    from twin.scan import distance_limits
    from twin.targets import distance_for_field
    from twin.twin import Twin
    from twin.workspace import dexterity_at, dexterity_slice, fibonacci_sphere, reachable_volume

    for name in ("voxel_mm", "spacing_mm", "samples", "directions"):
        if not getattr(args, name) > 0:
            raise MagtwinError(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
    twin = Twin(setup_from_args(args))
    limits = distance_limits(twin)
    if args.distance_mm is not None:
        r = args.distance_mm * 1e-3
        if not (limits.min_m <= r <= limits.max_m):
            raise MagtwinError(f"distance {args.distance_mm:g} mm is outside {limits.min_m * 1e3:.1f}-"
                               f"{limits.max_m * 1e3:.0f} mm")
    else:
        r = distance_for_field(twin.field, args.field_mT * 1e-3, limits)
    volume = reachable_volume(twin, r, voxel_m=args.voxel_mm * 1e-3, n_samples=args.samples, seed=args.seed)
    ik = PoseIK(twin, random_seeds=0, max_iterations=40)
    z = args.slice_z_mm * 1e-3 if args.slice_z_mm is not None else float(twin.sensor_pos[2])
    directions = fibonacci_sphere(args.directions)
    sl = dexterity_slice(twin, r, z, spacing_m=args.spacing_mm * 1e-3, n_directions=args.directions, ik=ik)
    at_sensor = dexterity_at(ik, twin.sensor_pos, r, directions)
    summary = {"volume_m3": volume.volume_m3, "voxel_mm": args.voxel_mm, "n_samples": volume.n_samples,
               "n_free_samples": volume.n_free, "distance_mm": r * 1e3, "n_directions": args.directions,
               "dexterity_at_sensor": at_sensor, "slice_z_mm": z * 1e3,
               "slice_dexterity_mean": float(np.nanmean(sl.dexterity)),
               "slice_dexterity_max": float(np.nanmax(sl.dexterity)),
               "slice_points": int(np.sum(~np.isnan(sl.dexterity)))}
    if args.out:
        out = Path(args.out)
        workspace_figure(volume, sl, twin.sensor_pos, out / "workspace.png")
        write_json(out / "summary.json", {**summary, "slice": {
            "x_m": sl.x.tolist(), "y_m": sl.y.tolist(),
            "dexterity": [[None if np.isnan(d) else d for d in row] for row in sl.dexterity]}})
    return emit(args, summary, f"reachable TCP volume {summary['volume_m3']:.3f} m^3 at r = {r * 1e3:.1f} mm; "
                f"dexterity at the sensor {at_sensor:.2f}, slice z = {z * 1e3:.0f} mm mean "
                f"{summary['slice_dexterity_mean']:.2f}", args.out)


SPHERES = {"octant": ((0.0, 90.0), (0.0, 90.0)), "full": ((-90.0, 90.0), (-180.0, 170.0))}


def cmd_collisions(args) -> int:
    from pathlib import Path

    from twin.figures import collision_figure
    from twin.io import write_csv, write_json
    from twin.scan import collision_summary, grid, result_table, run_scan
    from twin.twin import Twin

    ay_range, az_range = SPHERES[args.sphere]
    ay_range = tuple(args.alpha_y_deg) if args.alpha_y_deg else ay_range
    az_range = tuple(args.alpha_z_deg) if args.alpha_z_deg else az_range
    if args.sphere == "full" and not args.alpha_z_deg:
        az_range = (az_range[0], 180.0 - args.step_deg)  # -180 and 180 are the same direction
    ay, az = grid(*ay_range, args.step_deg, "alpha_y"), grid(*az_range, args.step_deg, "alpha_z")
    twin = Twin(setup_from_args(args))
    field_T, distance = _field_and_distance(args)
    result = run_scan(twin, field_T=field_T, distance_m=distance, alpha_y=ay, alpha_z=az)
    summary = collision_summary(result)
    summary["distance_mm"] = result.points[0].distance_m * 1e3
    summary["scene"] = str(args.scene)
    if args.out:
        out = Path(args.out)
        write_csv(out / "collisions.csv", *result_table(result))
        collision_figure(result, summary, f"{args.scene}: axis-aligned poses at {summary['distance_mm']:.1f} mm",
                         out / "collisions.png")
        write_json(out / "summary.json", summary)
    return emit(args, summary, f"{args.scene}: {summary['n_free']} free, {summary['n_colliding']} colliding, "
                f"{summary['n_unreachable']} unreachable of {summary['n_targets']} "
                f"({100 * summary['free_fraction']:.0f} % free)", args.out)


def _targets_grid(args):
    """(alpha_y, alpha_z) grids from --targets octant|full or a CSV with alpha_y_deg, alpha_z_deg columns."""
    from twin.scan import grid

    if args.targets in SPHERES:
        (ay0, ay1), (az0, az1) = SPHERES[args.targets]
        return grid(ay0, ay1, args.step_deg, "alpha_y"), grid(az0, az1, args.step_deg, "alpha_z"), None
    import csv
    from pathlib import Path

    path = Path(args.targets)
    if not path.is_file():
        raise MagtwinError(f"--targets must be octant, full or a CSV file; {path} is not a file")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    if not rows or not {"alpha_y_deg", "alpha_z_deg"} <= set(rows[0]):
        raise MagtwinError(f"{path}: needs columns alpha_y_deg and alpha_z_deg (one target per row)")
    try:
        pairs = [(float(r["alpha_y_deg"]), float(r["alpha_z_deg"])) for r in rows]
    except ValueError as err:
        raise MagtwinError(f"{path}: {err}") from None
    return None, None, pairs


def cmd_plan(args) -> int:
    from twin.scan import grid, run_scan
    from twin.sequence import plan_sequence
    from twin.twin import Twin

    ay, az, pairs = _targets_grid(args)
    twin = Twin(setup_from_args(args))
    field_T, distance = _field_and_distance(args)
    if pairs is None:
        scan = run_scan(twin, field_T=field_T, distance_m=distance, alpha_y=ay, alpha_z=az)
    else:  # each listed target as a 1 x 1 grid, in file order
        from twin.scan import ScanResult

        scan = ScanResult(np.array([]), np.array([]))
        for k, (y, z) in enumerate(pairs):
            one = run_scan(twin, field_T=field_T, distance_m=distance, alpha_y=grid(y, y, 1, "alpha_y"),
                           alpha_z=grid(z, z, 1, "alpha_z"))
            one.points[0].order = k
            scan.points.append(one.points[0])
    plan = plan_sequence(twin, scan, planner=args.planner, timeout_s=args.timeout_s)
    plan.save(args.out)
    Q = np.vstack([np.array(seg["q_rad"]) for seg in plan.segments]) if plan.segments else np.empty((0, 6))
    _record_poses(args, twin, Q, twin.states(Q).B_sensor if len(Q) else None)
    duration = plan.waypoints[-1]["t_s"]
    print(f"{len(plan.waypoints) - 1} targets planned ({len(plan.skipped)} skipped), {duration:.1f} s of motion; "
          f"written to {args.out}")
    return 0


def cmd_scene_import(args) -> int:
    import warnings

    from twin.scenes import import_scene

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = import_scene(args.mesh, args.name, args.units, args.pose, args.sample)
    for w in caught:
        print(f"magtwin scene import: warning: {w.message}", file=sys.stderr)
    print(f"scene {args.name!r}: {result.n_parts} convex parts"
          f" ({'from the cache' if result.cache_hit else 'decomposed with coacd'}), written to {result.path}; "
          f"use --scene {args.name}")
    return 0


def cmd_design(args) -> int:
    from pathlib import Path

    from twin.design_run import ORDER, run_design
    from twin.figures import design_figure
    from twin.io import write_csv, write_json
    from twin.scan import grid
    from twin.sequence import plan_sequence
    from twin.twin import Twin

    (ay0, ay1), (az0, az1) = SPHERES[args.sphere]
    if args.sphere == "full":
        az1 = 180.0 - args.step_deg
    ay, az = grid(ay0, ay1, args.step_deg, "alpha_y"), grid(az0, az1, args.step_deg, "alpha_z")
    twin = Twin(setup_from_args(args))
    methods = ORDER if args.method == "auto" else (args.method,)
    from twin.design import FieldDesigner

    designer = FieldDesigner(twin)
    designer.validate_target(np.array([args.field_mT * 1e-3, 0, 0]))  # refuse an unmakeable |B| before the grid
    result = run_design(twin, args.field_mT * 1e-3, ay, az, methods, designer)
    summary = result.summary()
    done = [p.auto for p in result.points if p.covered(p.auto)]
    _record_poses(args, twin, np.array([d.q for d in done]), np.array([d.B_achieved for d in done]) if done else None,
                  np.array([d.B_target for d in done]) if done else None)
    summary["scene"] = str(args.scene)
    if args.out:
        out = Path(args.out)
        header = ["alpha_y_deg", "alpha_z_deg", "method", "ok", "similarity", "angle_error_deg", "amplitude_error_mT",
                  "clearance_mm", *[f"q{i}_rad" for i in range(1, 7)], "bx_target_mT", "by_target_mT", "bz_target_mT",
                  "bx_mT", "by_mT", "bz_mT", "reason"]
        rows = []
        for p in result.points:
            d = p.auto
            q = d.q if d.ok else np.full(6, np.nan)
            rows.append([round(np.degrees(p.alpha_y), 6), round(np.degrees(p.alpha_z), 6), d.method, int(d.ok),
                         round(d.similarity, 6), round(np.degrees(d.angle_error_rad), 6),
                         round(d.amplitude_error_T * 1e3, 6), round(d.clearance_m * 1e3, 3), *np.round(q, 8),
                         *np.round(d.B_target * 1e3, 6), *np.round(d.B_achieved * 1e3, 6), d.reason or ""])
        write_csv(out / "design.csv", header, rows)
        design_figure(result, out / "design.png", title=f"{args.scene} at {args.field_mT:g} mT")
        plan = plan_sequence(twin, result.stops(), planner=args.planner)
        plan.save(out / "plan.json")
        summary["plan_waypoints"] = len(plan.waypoints) - 1
        write_json(out / "summary.json", summary)
    cov = ", ".join(f"{m} {100 * v:.0f} %" for m, v in summary["coverage"].items())
    return emit(args, summary, f"{args.scene}: coverage (S >= 0.95, <= 1 deg) {cov}", args.out)


def _rerun_option(p) -> None:
    p.add_argument("--rerun", metavar="TARGET", help="record to rerun: out.rrd, spawn, or connect[=ADDR]")


def _record_poses(args, twin, Q, B_pred=None, B_target=None) -> None:
    if not getattr(args, "rerun", None) or len(Q) == 0:
        return
    from twin.recording import Recorder

    rec = Recorder(args.rerun)
    rec.log_model(twin)
    rec.log_trajectory(twin, Q, B_pred_T=B_pred, B_target_T=B_target)
    rec.close()


def _field_or_distance(p) -> None:
    amount = p.add_mutually_exclusive_group()
    amount.add_argument("--field-mT", type=float, default=5.0, help="|B| on the magnet axis at the sensor (default 5 mT)")
    amount.add_argument("--distance-mm", type=float, help="magnet centre to sensor distance instead of |B|")


def _field_and_distance(args) -> tuple[float | None, float | None]:
    """(field_T, distance_m): exactly one is set."""
    if args.distance_mm is not None:
        return None, args.distance_mm * 1e-3
    return args.field_mT * 1e-3, None


def cmd_rehearse(args) -> int:
    from magtwin.experiment import load_experiment
    from magtwin.rehearse import run_rehearsal

    exp = load_experiment(args.experiment, scene=args.scene)
    s = run_rehearsal(exp, args.out, recorder_target=args.rerun)
    c, sc, nv, f = s["calibration"], s["scan"], s["nv"], s["final"]
    print(f"rehearsal in {s['seconds']:.0f} s -> {args.out}/report.md")
    print(f"  calibration: alpha_y offset {c['rotation_offset_deg'][1]:.2f} deg (true {c['rotation_true_deg'][1]:g}), "
          f"residual {c['residual_rms_before_mT']:.2f} -> {c['residual_rms_after_mT']:.3f} mT")
    print(f"  octant: coverage {100 * sc['coverage']['auto']:.0f} % (axis-aligned {100 * sc['coverage']['axis']:.0f} %), "
          f"measured mean angular error {sc['angle_error_deg_mean']:.2f} deg (paper 2.9)")
    print(f"  NV: adaptive {nv['adaptive']['n_points']} ODMR points, error {nv['adaptive']['error_deg']:.2f} deg")
    if f.get("ok"):
        print(f"  final: field {f['angle_to_nv_axis_deg']:.2f} deg from the NV axis, |B| error {f['magnitude_error_mT']:.3f} mT")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="magtwin", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"magtwin {__import__('magtwin').__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    common = _setup_options()

    p = sub.add_parser("info", parents=[common], help="joints and ranges, tool mass, magnet moment, sensor pose")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("field", parents=[common], help="B at the sensor for one joint configuration")
    p.add_argument("--joints", nargs=6, type=float, required=True, metavar="Q",
                   help="joint_1..joint_6 in degrees (radians with --rad)")
    p.add_argument("--rad", action="store_true", help="--joints are in radians")
    p.add_argument("--model", choices=["exact", "dipole"], default="exact", help="field model (default exact)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_field)

    p = sub.add_parser("scan", parents=[common], help="octant scan of field directions (seed paper Fig. 2B)")
    _field_or_distance(p)
    p.add_argument("--step-deg", type=float, default=10.0, help="grid step in alpha_y and alpha_z (default 10)")
    p.add_argument("--alpha-y-deg", nargs=2, type=float, default=(0.0, 90.0), metavar=("LO", "HI"))
    p.add_argument("--alpha-z-deg", nargs=2, type=float, default=(0.0, 90.0), metavar=("LO", "HI"))
    p.add_argument("--perturb", action="store_true",
                   help="apply the error model: 0.5 mm / 0.1 deg repeatability, 2 %% polarization, Hall 0.1 mT noise, 0.13 mT LSB")
    p.add_argument("--seed", type=int, default=0, help="seed of the error model")
    p.add_argument("--out", metavar="DIR", help="write scan.csv, scan.png and summary.json here")
    p.add_argument("--json", action="store_true")
    _rerun_option(p)
    p.set_defaults(func=cmd_scan)

    p = sub.add_parser("ramp", parents=[common], help="linear |B| ramp along one direction (seed paper Fig. 2C)")
    p.add_argument("--alpha-y-deg", type=float, default=0.0, help="field direction (default 0)")
    p.add_argument("--alpha-z-deg", type=float, default=0.0, help="field direction (default 0)")
    p.add_argument("--b-min-mT", type=float, default=0.0, help="ramp start (default 0; 0 itself is not makeable)")
    p.add_argument("--b-max-mT", type=float, default=10.0, help="ramp end (default 10)")
    p.add_argument("--steps", type=int, default=20, help="number of steps (default 20)")
    p.add_argument("--lattice-mm", type=float, default=0.5, help="robot position resolution (default 0.5)")
    p.add_argument("--out", metavar="DIR", help="write ramp.csv, ramp.png and summary.json here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_ramp)

    p = sub.add_parser("workspace", parents=[common], help="reachable TCP volume and dexterity (paper Supp. Fig. 2)")
    _field_or_distance(p)
    p.add_argument("--voxel-mm", type=float, default=50.0, help="voxel side of the volume map (default 50)")
    p.add_argument("--samples", type=int, default=100_000, help="random configurations (default 100000)")
    p.add_argument("--slice-z-mm", type=float, help="height of the dexterity slice (default: the sensor's)")
    p.add_argument("--spacing-mm", type=float, default=150.0, help="dexterity slice spacing (default 150)")
    p.add_argument("--directions", type=int, default=26, help="field directions per point (default 26)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", metavar="DIR", help="write workspace.png and summary.json here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_workspace)

    p = sub.add_parser("collisions", parents=[common], help="collision map of the axis-aligned poses (paper Fig. 3A)")
    _field_or_distance(p)
    p.add_argument("--sphere", choices=list(SPHERES), default="octant",
                   help="octant: alpha_y, alpha_z in [0, 90]; full: the whole sphere")
    p.add_argument("--alpha-y-deg", nargs=2, type=float, metavar=("LO", "HI"), help="override the alpha_y range")
    p.add_argument("--alpha-z-deg", nargs=2, type=float, metavar=("LO", "HI"), help="override the alpha_z range")
    p.add_argument("--step-deg", type=float, default=10.0)
    p.add_argument("--out", metavar="DIR", help="write collisions.csv, collisions.png and summary.json here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_collisions)

    p = sub.add_parser("plan", parents=[common], help="plan collision-free motion through a sequence of targets")
    p.add_argument("--targets", default="octant", help="octant, full, or a CSV with alpha_y_deg, alpha_z_deg")
    _field_or_distance(p)
    p.add_argument("--step-deg", type=float, default=10.0, help="grid step for octant/full (default 10)")
    p.add_argument("--planner", choices=["RRTConnect", "LBKPIECE1"], default="RRTConnect")
    p.add_argument("--timeout-s", type=float, default=1.0, help="planning time per motion (default 1)")
    p.add_argument("--out", required=True, metavar="PLAN.json")
    _rerun_option(p)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("design", parents=[common], help="collision-free field design over the sphere (Fig. 3B-E and beyond)")
    p.add_argument("--sphere", choices=list(SPHERES), default="octant")
    p.add_argument("--field-mT", type=float, default=5.0, help="|B| at the sensor (default 5 mT)")
    p.add_argument("--method", choices=["axis", "replace", "field-ik", "auto"], default="auto",
                   help="auto runs every method and takes, per target, the first within tolerance")
    p.add_argument("--step-deg", type=float, default=10.0)
    p.add_argument("--planner", choices=["RRTConnect", "LBKPIECE1"], default="RRTConnect")
    p.add_argument("--out", metavar="DIR", help="write design.csv, design.png, plan.json and summary.json here")
    p.add_argument("--json", action="store_true")
    _rerun_option(p)
    p.set_defaults(func=cmd_design)

    p = sub.add_parser("rehearse", help="the whole experiment on the simulated bench (the main job)")
    p.add_argument("--scene", help="override the experiment's scene (default confocal)")
    p.add_argument("--experiment", metavar="FILE.toml", help="experiment file (default assets/experiments/default.toml)")
    p.add_argument("--out", default="rehearsal", metavar="DIR", help="output folder (default ./rehearsal)")
    p.add_argument("--rerun", metavar="TARGET", help="out.rrd, spawn or connect[=ADDR] (default DIR/rehearsal.rrd)")
    p.set_defaults(func=cmd_rehearse)

    from bridge.commands import add_commands as add_bridge_commands
    from calibration.commands import add_commands as add_calibration_commands

    add_calibration_commands(sub, common, _Parser)
    add_bridge_commands(sub, common, _Parser)

    scene = sub.add_parser("scene", help="manage scenes").add_subparsers(dest="scene_command", required=True,
                                                                          parser_class=_Parser)
    p = scene.add_parser("import", help="import your own setup from a mesh (convex decomposition with coacd)")
    p.add_argument("mesh", help="mesh file: .stl, .obj or .ply")
    p.add_argument("--name", required=True, help="scene name for --scene NAME")
    p.add_argument("--units", choices=["mm", "m"], required=True, help="units of the mesh file")
    p.add_argument("--pose", nargs=6, type=float, default=(0, 0, 0, 0, 0, 0),
                   metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"),
                   help="mesh placement relative to the robot base: position in --units, angles in deg")
    p.add_argument("--sample", nargs=3, type=float, required=True, metavar=("X", "Y", "Z"),
                   help="sensor (sample) position in the world frame, in --units")
    p.set_defaults(func=cmd_scene_import)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except MagtwinError as err:
        print(f"magtwin {args.command}: error: {err}", file=sys.stderr)
        return EXIT_USAGE

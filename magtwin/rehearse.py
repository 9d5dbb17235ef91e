"""``magtwin rehearse``: the seed paper's whole experiment on the simulated bench, end to end.

The bench (the 'truth') differs from the nominal twin by the experiment's setup errors (sensor pose, the
paper's 15 deg alpha_y offset, magnet polarization). Stages, every motion through the bridge (safety gate, run
logs) on the configured robot and Hall sensor (``sim`` by default):

1. calibration trajectory (the paper's arc, around the sensor, two distances) -> run -> Hall calibration fit;
2. octant scan with collision-free field design on the calibrated twin -> plan -> run -> measured accuracy;
3. the paper's NV trajectories (alpha_y = 20 deg, alpha_z in 5 and 2 deg steps) with ODMR on a hidden NV ->
   NV orientation fit; and the adaptive choice of poses;
4. the final pose: the field along the fitted NV axis -> plan -> run -> the field the NV really sees.

Outputs in ``out``: plans, run logs, figures, ``report.md``, ``summary.json`` (the same numbers), ``rehearsal.rrd``.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from twin.io import atomic_write_text, write_json

PAPER = {"angle_error_deg_mean": 2.9, "angle_error_deg_mode": 2.3, "similarity": 0.95, "nv_sigma_deg": 0.7,
         "alpha_y_offset_deg": 15.0}


class Progress:
    """A progress bar on stderr for the long stages (a line per stage when stderr is not a terminal)."""

    def __init__(self, stage: str, total: int):
        self.stage, self.total, self.t0 = stage, max(total, 1), time.perf_counter()
        self.tty = sys.stderr.isatty()
        self(0, total)

    def __call__(self, done: int, total: int | None = None) -> None:
        total = total or self.total
        if self.tty:
            filled = int(30 * done / max(total, 1))
            sys.stderr.write(f"\r{self.stage:<28} [{'#' * filled}{'.' * (30 - filled)}] {done}/{total}")
            sys.stderr.flush()

    def done(self, note: str = "") -> None:
        end = "\n" if self.tty else ""
        sys.stderr.write(f"{end if self.tty else ''}{self.stage:<28} done in {time.perf_counter() - self.t0:.1f} s"
                         f"{(': ' + note) if note else ''}\n")
        sys.stderr.flush()


def _bench_setup(nominal_setup, exp, sensor_pos, sensor_rot):
    from scipy.spatial.transform import Rotation

    from twin.setup import SensorPose

    R = Rotation.from_rotvec(np.radians(exp.bench.sensor_rotation_deg)).as_matrix() @ sensor_rot
    sensor = SensorPose(position_m=tuple(sensor_pos + np.array(exp.bench.sensor_offset_mm) * 1e-3),
                        rpy_rad=tuple(Rotation.from_matrix(R).as_euler("xyz")))
    magnet = nominal_setup.tool.magnet
    tool = replace(nominal_setup.tool, magnet=replace(magnet, polarization_T=magnet.polarization_T
                                                      * (1 + exp.bench.polarization_error), grade=None))
    return replace(nominal_setup, sensor=sensor, tool=tool)


REHEARSAL_FILES = ("summary.json", "report.md", "rehearsal.rrd", "cal.toml", "design.png", "calibration.png", "nv.png")


def _clear_previous(out: Path) -> None:
    """A rehearsal replaces the previous rehearsal in the same folder: its own files and run folders only."""
    import shutil

    if not out.is_dir():
        return
    for path in out.iterdir():
        if path.name in REHEARSAL_FILES or (path.name.startswith("plan_") and path.suffix == ".json"):
            path.unlink()
        elif path.is_dir() and path.name.startswith("run_") and (path / "run.jsonl").exists():
            shutil.rmtree(path)


def run_rehearsal(exp, out: Path | str, recorder_target: str | None = None) -> dict:
    from bridge.commands import open_hall, open_robot
    from bridge.hall import SimHall
    from bridge.run import Tolerances, execute_plan
    from bridge.runlog import read_records
    from calibration.calfile import apply_calibration, load_calibration, write_calibration
    from calibration.hall_fit import fit_hall
    from calibration.nv_fit import angular_error
    from calibration.nv_workflow import NVExperiment, run_adaptive
    from calibration.trajectory import calibration_trajectory
    from twin.config import load_tool
    from twin.design import FieldDesigner, similarity
    from twin.design_run import run_design
    from twin.figures import design_figure, rehearsal_figures
    from twin.recording import Recorder
    from twin.rotations import angle_between
    from twin.scan import grid
    from twin.sequence import Stop, plan_sequence
    from twin.setup import Setup
    from twin.targets import direction
    from twin.twin import Twin

    out = Path(out)
    _clear_previous(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    rng = np.random.default_rng(exp.experiment.seed)
    tool = load_tool(exp.tool.file or None)
    nominal = Twin(Setup(scene=exp.experiment.scene, tool=tool))
    truth = Twin(_bench_setup(nominal.setup, exp, nominal.sensor_pos, nominal.sensor_rot))
    robot = open_robot(exp.robot.connection, exp.robot.client, nominal.setup)
    robot.connect()
    noise = dict(noise_T=exp.noise.hall_noise_mT * 1e-3, lsb_T=exp.noise.hall_lsb_mT * 1e-3)
    hall = (SimHall(truth, robot, seed=exp.experiment.seed, **noise) if exp.hall.connection == "sim"
            else open_hall(exp.hall.connection, truth, robot))
    samples = exp.noise.hall_samples
    recorder = Recorder(recorder_target or out / "rehearsal.rrd")
    recorder.log_model(nominal)
    summary: dict = {"experiment": exp.model_dump(), "paper": PAPER}

    def run(plan, name, twin, field_mT=1.0):
        path = out / f"plan_{name}.json"
        plan.save(path)
        result = execute_plan(json.loads(path.read_text()), twin, robot, hall, out / f"run_{name}",
                              tolerances=Tolerances(field_mT=field_mT, hall_samples=samples))
        recs = [r for r in read_records(result.log) if r["type"] == "waypoint"]
        if recs:
            recorder.log_trajectory(twin, [r["q_meas"] for r in recs],
                                    B_pred_T=np.array([r["B_pred_mT"] for r in recs]) * 1e-3,
                                    B_meas_T=np.array([r["B_meas_mT"] for r in recs]) * 1e-3)
        return result, recs

    # 1. calibration -------------------------------------------------------------------------------------
    p = Progress("1/4 calibration run", 1)
    stops = calibration_trajectory(nominal)
    plan = plan_sequence(nominal, stops)
    # the uncalibrated twin is expected to be off: a generous field tolerance for this run only
    result, recs = run(plan, "calibration", nominal, field_mT=20.0)
    Q = np.array([r["q_meas"] for r in recs])
    B = np.array([r["B_meas_mT"] for r in recs]) * 1e-3
    cal = fit_hall(nominal, Q, B)
    cal_path = write_calibration(out / "cal.toml", nominal, cal, source=str(result.log))
    calibrated = Twin(apply_calibration(nominal.setup, load_calibration(cal_path)))
    v, s = cal.values, cal.sigmas
    true_rot = np.radians(exp.bench.sensor_rotation_deg)
    summary["calibration"] = {
        "n_poses": len(Q), "run_stopped": result.stopped,
        "rotation_offset_deg": np.degrees([v["rot_x_rad"], v["rot_y_rad"], v["rot_z_rad"]]).tolist(),
        "rotation_sigma_deg": np.degrees([s["rot_x_rad"], s["rot_y_rad"], s["rot_z_rad"]]).tolist(),
        "rotation_true_deg": exp.bench.sensor_rotation_deg,
        "position_offset_mm": (np.array([v["dx_m"], v["dy_m"], v["dz_m"]]) * 1e3).tolist(),
        "position_true_mm": exp.bench.sensor_offset_mm,
        "polarization_scale": v["polarization_scale"], "polarization_true": 1 + exp.bench.polarization_error,
        "residual_rms_before_mT": cal.residual_rms_before_T * 1e3,
        "residual_rms_after_mT": cal.residual_rms_after_T * 1e3,
        "rotation_error_deg": float(np.degrees(np.linalg.norm(np.array([v["rot_x_rad"], v["rot_y_rad"],
                                                                         v["rot_z_rad"]]) - true_rot))),
        "warnings": cal.warnings,
    }
    p.done(f"alpha_y offset {np.degrees(v['rot_y_rad']):.2f} deg (true {exp.bench.sensor_rotation_deg[1]:g})")

    # 2. octant scan with collision-free design ------------------------------------------------------------
    ay = grid(0, 90, exp.targets.step_deg, "alpha_y")
    az = grid(0, 90, exp.targets.step_deg, "alpha_z")
    p = Progress("2/4 octant design", len(ay) * len(az))
    designer = FieldDesigner(calibrated)
    design = run_design(calibrated, exp.targets.field_mT * 1e-3, ay, az, methods=("axis", "field-ik"),
                        designer=designer, progress=p)
    design_figure(design, out / "design.png", title=f"{exp.experiment.scene} at {exp.targets.field_mT:g} mT")
    recorder.log_image("design", out / "design.png")
    p.done()
    p = Progress("2/4 octant run", 1)
    plan = plan_sequence(calibrated, design.stops())
    result, recs = run(plan, "scan", calibrated)
    ang = [float(np.degrees(angle_between(r["B_meas_mT"], r["target"]["B_target_mT"]))) for r in recs]
    S = [similarity(np.array(r["B_meas_mT"]) * 1e-3, np.array(r["target"]["B_target_mT"]) * 1e-3) for r in recs]
    ds = design.summary()
    summary["scan"] = {"n_targets": ds["n_targets"], "coverage": ds["coverage"], "n_run": len(recs),
                       "run_stopped": result.stopped,
                       "angle_error_deg_mean": float(np.mean(ang)) if ang else None,
                       "angle_error_deg_max": float(np.max(ang)) if ang else None,
                       "similarity_mean": float(np.mean(S)) if S else None,
                       "similarity_min": float(np.min(S)) if S else None}
    p.done(f"{len(recs)} poses, mean angular error {_fmt(summary['scan']['angle_error_deg_mean'])} deg")

    # 3. NV orientation -------------------------------------------------------------------------------------
    p = Progress("3/4 NV trajectories", 1)
    axis_true = np.array(exp.nv.axis, float) if exp.nv.axis else rng.normal(size=3)
    axis_true /= np.linalg.norm(axis_true)
    nv = NVExperiment(truth, truth.sensor_rot.T @ axis_true, D=exp.nv.D_GHz * 1e9, Pi=exp.nv.Pi_MHz * 1e6,
                      hall_noise_T=noise["noise_T"], hall_lsb_T=noise["lsb_T"], hall_samples=samples,
                      seed=exp.experiment.seed)

    def trajectory(step, count):
        stops, q = [], None
        for k in range(count):
            d = designer.auto(5e-3 * direction(np.radians(20), np.radians(20 + step * k)), q)
            if d.ok:
                q = d.q
            stops.append(Stop(f"nv ay=20 az={20 + step * k:g}", d.q if d.ok else None, None, d.B_target, d.reason))
        return stops

    nv_results = {}
    last_q = None
    for name, step, count in (("trajectory_1", 5, 6), ("trajectory_2", 2, 13)):
        stops = trajectory(step, count)
        result, recs = run(plan_sequence(calibrated, stops), f"nv_{name}", calibrated)
        meas = [nv.measure(r["q_meas"]) for r in recs]
        fit = nv.fit(meas) if len(meas) >= 3 else None
        nv_results[name] = {"n_poses": len(meas), "run_stopped": result.stopped}
        if fit is not None:
            nv_results[name].update({
                "alpha_y_deg": float(np.degrees(fit.alpha_y)), "alpha_z_deg": float(np.degrees(fit.alpha_z)),
                "sigma_deg": float(np.degrees(fit.sigma_cone)), "error_deg": float(np.degrees(nv.error(fit))),
                "ambiguous": fit.ambiguous, "polar_angles_deg": np.degrees(fit.polar_angles).round(2).tolist()})
        if recs:
            last_q = np.array(recs[-1]["q_meas"])
    candidates = [p_.auto.q for p_ in design.points if p_.covered(p_.auto)]
    start = [s.q for s in trajectory(5, 3) if s.q is not None]
    meas, fits = run_adaptive(nv, candidates, start) if len(start) >= 3 and candidates else ([], [])
    nv_results["adaptive"] = {"n_points": len(meas),
                              "sigma_deg": float(np.degrees(fits[-1].sigma_cone)) if fits else None,
                              "error_deg": float(np.degrees(nv.error(fits[-1]))) if fits else None,
                              "reached_1deg": bool(fits and fits[-1].sigma_cone <= np.radians(1))}
    fit_used = fits[-1] if fits else None  # the adaptive fit: it stops at 1 deg (or its point budget)
    summary["nv"] = {"true_axis_world": axis_true.tolist(), **nv_results}
    p.done(f"adaptive: {nv_results['adaptive']['n_points']} ODMR points, error "
           f"{_fmt(nv_results['adaptive']['error_deg'])} deg")

    # 4. final pose along the fitted NV axis ----------------------------------------------------------------
    p = Progress("4/4 final pose", 1)
    final = {"ok": False}
    if fit_used is not None:
        axis_fit_world = calibrated.sensor_rot @ fit_used.axis
        target_world = exp.targets.final_field_mT * 1e-3 * axis_fit_world
        d = None
        for sign in (1, -1):  # the NV axis sign is not observable: either direction aligns the field with it
            d = designer.auto(calibrated.sensor_rot.T @ (sign * target_world), last_q)
            if d.within_tolerance:
                break
        if d is not None and d.ok:
            result, recs = run(plan_sequence(calibrated, [Stop("final: along the NV axis", d.q, None, d.B_target)],
                                             q_home=robot.joints()), "final", calibrated)
            if recs:
                B_true = truth.state(recs[-1]["q_meas"]).B_sensor
                B_meas = np.array(recs[-1]["B_meas_mT"])
                nv_axis_sensor = truth.sensor_rot.T @ axis_true
                final = {"ok": True, "method": d.method, "run_stopped": result.stopped,
                         "angle_to_nv_axis_deg": float(np.degrees(angular_error(B_true, nv_axis_sensor))),
                         "magnitude_mT": float(np.linalg.norm(B_true) * 1e3),
                         "magnitude_error_mT": float(abs(np.linalg.norm(B_true) * 1e3 - exp.targets.final_field_mT)),
                         "B_measured_mT": B_meas.tolist(), "holding": robot.holding_torques()
                         if hasattr(robot, "holding_torques") else None}
    summary["final"] = final
    p.done(f"field {_fmt(final.get('angle_to_nv_axis_deg'))} deg from the NV axis")

    robot.close()
    recorder.close()
    summary["seconds"] = time.perf_counter() - t_start
    figures = rehearsal_figures(summary, out)
    summary["figures"] = [f.name for f in figures + [out / "design.png"]]
    write_json(out / "summary.json", summary)
    atomic_write_text(out / "report.md", report_markdown(summary))
    return summary


def _fmt(x, digits=2) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def report_markdown(s: dict) -> str:
    c, sc, nv, f = s["calibration"], s["scan"], s["nv"], s["final"]
    lines = [f"# magtwin rehearsal: {s['experiment']['experiment']['name']}", "",
             f"Scene `{s['experiment']['experiment']['scene']}`, seed {s['experiment']['experiment']['seed']}, "
             f"{s['seconds']:.0f} s. Every number here is also in `summary.json`.", "",
             "## 1. Calibration (paper Fig. 2A)", "",
             "| quantity | fitted | true (bench) | paper |", "|---|---|---|---|",
             f"| alpha_y offset (deg) | {_fmt(c['rotation_offset_deg'][1])} +- {_fmt(c['rotation_sigma_deg'][1])} | "
             f"{_fmt(c['rotation_true_deg'][1])} | {PAPER['alpha_y_offset_deg']:g} |",
             f"| alpha_z offset (deg) | {_fmt(c['rotation_offset_deg'][2])} +- {_fmt(c['rotation_sigma_deg'][2])} | "
             f"{_fmt(c['rotation_true_deg'][2])} | non-zero, varying |",
             f"| polarization scale | {_fmt(c['polarization_scale'], 4)} | {_fmt(c['polarization_true'], 4)} | - |",
             f"| residual RMS (mT) | {_fmt(c['residual_rms_before_mT'], 3)} -> {_fmt(c['residual_rms_after_mT'], 3)} | - | - |",
             "", "![calibration](calibration.png)", "",
             "## 2. Octant scan with collision-free field design (Fig. 2B, 3A-E)", "",
             "| quantity | rehearsal | paper |", "|---|---|---|",
             f"| coverage, axis-aligned poses | {_fmt(100 * sc['coverage']['axis'], 0)} % | limited subset |",
             f"| coverage, auto (axis + field-IK) | {_fmt(100 * sc['coverage']['auto'], 0)} % | - |",
             f"| mean angular error, measured (deg) | {_fmt(sc['angle_error_deg_mean'])} | {PAPER['angle_error_deg_mean']} |",
             f"| mean similarity S | {_fmt(sc['similarity_mean'], 3)} | {PAPER['similarity']} (one example) |",
             "", "![design](design.png)", "",
             "## 3. NV orientation (Fig. 4F-G)", "",
             "| run | ODMR points | error vs truth (deg) | 1-sigma (deg) |", "|---|---|---|---|"]
    for name in ("trajectory_1", "trajectory_2", "adaptive"):
        r = nv[name]
        pts = r.get("n_poses", r.get("n_points"))
        amb = " (ambiguous)" if r.get("ambiguous") else ""
        lines.append(f"| {name.replace('_', ' ')} | {pts} | {_fmt(r.get('error_deg'))}{amb} | {_fmt(r.get('sigma_deg'))} |")
    lines += ["", f"Paper: six poses, alpha_z = 64.1 +- 0.4 deg, alpha_y = 97.6 +- 0.7 deg (no truth to compare).", "",
              "![nv](nv.png)", "",
              "## 4. Final pose: 5 mT along the fitted NV axis", "",
              "| quantity | rehearsal |", "|---|---|",
              f"| angle between the field and the true NV axis (deg) | {_fmt(f.get('angle_to_nv_axis_deg'))} |",
              f"| magnitude error (mT) | {_fmt(f.get('magnitude_error_mT'), 3)} |", ""]
    return "\n".join(lines)

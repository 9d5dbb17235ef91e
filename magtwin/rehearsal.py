"""``magtwin.rehearse``: the seed paper's whole experiment on the simulated bench, end to end, in typed stages.

The bench (the 'truth') differs from the nominal twin by the experiment's setup errors (sensor pose, the
paper's 15 deg alpha_y offset, magnet polarization). Every motion goes through the bridge (safety gate, run
logs) on the configured robot and Hall sensor (``sim`` by default). Stages, each with its own result:

1. ``CalibrationStage``: the calibration trajectory (the paper's arc, around the sensor, two distances) -> run
   -> Hall calibration fit;
2. ``OctantStage``: the octant with collision-free field design on the calibrated twin -> plan -> run ->
   measured accuracy;
3. ``NVStage``: the paper's NV trajectories (alpha_y = 20 deg, alpha_z in 5 and 2 deg steps) with ODMR on a
   hidden NV -> NV orientation fit; and the adaptive choice of poses;
4. ``FinalStage``: the field along the fitted NV axis -> plan -> run -> the field the NV really sees.

The output folder (plans, run logs, figures, ``report.md``, ``summary.json`` with the same numbers,
``rehearsal.rrd``) is written as a unit: a failed rehearsal leaves it as it was.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from magtwin.progress import Progress
from magtwin.report import PAPER, report_markdown


@dataclass
class CalibrationStage:
    n_poses: int
    run_stopped: str | None
    values: dict  # the fit's parameters (SI, as calibration.hall_fit names them)
    sigmas: dict
    residual_rms_before_T: float
    residual_rms_after_T: float
    warnings: list[str]
    calibrated: object  # the calibrated Twin

    def summary(self, bench) -> dict:
        v, s = self.values, self.sigmas
        rot = np.array([v["rot_x_rad"], v["rot_y_rad"], v["rot_z_rad"]])
        return {"n_poses": self.n_poses, "run_stopped": self.run_stopped,
                "rotation_offset_deg": np.degrees(rot).tolist(),
                "rotation_sigma_deg": np.degrees([s["rot_x_rad"], s["rot_y_rad"], s["rot_z_rad"]]).tolist(),
                "rotation_true_deg": list(bench.sensor_rotation_deg),
                "position_offset_mm": (np.array([v["dx_m"], v["dy_m"], v["dz_m"]]) * 1e3).tolist(),
                "position_true_mm": list(bench.sensor_offset_mm),
                "polarization_scale": v["polarization_scale"], "polarization_true": 1 + bench.polarization_error,
                "residual_rms_before_mT": self.residual_rms_before_T * 1e3,
                "residual_rms_after_mT": self.residual_rms_after_T * 1e3,
                "rotation_error_deg": float(np.degrees(np.linalg.norm(rot - np.radians(bench.sensor_rotation_deg)))),
                "warnings": self.warnings}


@dataclass
class OctantStage:
    design: object  # twin.design_run.DesignGrid
    n_run: int
    run_stopped: str | None
    angle_errors_deg: list[float]
    similarities: list[float]
    expected: dict = field(default_factory=dict)  # calibration.budget predictions after calibration

    def summary(self) -> dict:
        ds = self.design.summary()
        a, S = self.angle_errors_deg, self.similarities
        return {"n_targets": ds["n_targets"], "coverage": ds["coverage"], "n_run": self.n_run,
                "run_stopped": self.run_stopped, "expected_accuracy": self.expected,
                "angle_error_deg_mean": float(np.mean(a)) if a else None,
                "angle_error_deg_max": float(np.max(a)) if a else None,
                "similarity_mean": float(np.mean(S)) if S else None, "similarity_min": float(np.min(S)) if S else None}


@dataclass
class NVRun:
    n_points: int
    run_stopped: str | None = None
    fit: object | None = None  # calibration.nv_fit.NVFit
    error_deg: float | None = None

    def summary(self, key: str = "n_poses") -> dict:
        out = {key: self.n_points, "run_stopped": self.run_stopped}
        if self.fit is not None:
            out.update({"alpha_y_deg": float(np.degrees(self.fit.alpha_y)),
                        "alpha_z_deg": float(np.degrees(self.fit.alpha_z)),
                        "sigma_deg": float(np.degrees(self.fit.sigma_cone)), "error_deg": self.error_deg,
                        "ambiguous": self.fit.ambiguous,
                        "polar_angles_deg": np.degrees(self.fit.polar_angles).round(2).tolist()})
        return out


@dataclass
class NVStage:
    true_axis_world: np.ndarray
    trajectory_1: NVRun
    trajectory_2: NVRun
    adaptive: NVRun
    last_q: np.ndarray | None

    def summary(self) -> dict:
        a = self.adaptive.summary("n_points")
        a.setdefault("sigma_deg", None)
        a.setdefault("error_deg", None)
        a["reached_1deg"] = bool(self.adaptive.fit is not None and self.adaptive.fit.sigma_cone <= np.radians(1))
        return {"true_axis_world": self.true_axis_world.tolist(), "trajectory_1": self.trajectory_1.summary(),
                "trajectory_2": self.trajectory_2.summary(), "adaptive": a}


@dataclass
class FinalStage:
    ok: bool
    method: str | None = None
    run_stopped: str | None = None
    angle_to_nv_axis_deg: float | None = None
    magnitude_mT: float | None = None
    magnitude_error_mT: float | None = None
    B_measured_mT: list | None = None
    holding: dict | None = None

    def summary(self) -> dict:
        if not self.ok:
            return {"ok": False}
        return {"ok": True, "method": self.method, "run_stopped": self.run_stopped,
                "angle_to_nv_axis_deg": self.angle_to_nv_axis_deg, "magnitude_mT": self.magnitude_mT,
                "magnitude_error_mT": self.magnitude_error_mT, "B_measured_mT": self.B_measured_mT,
                "holding": self.holding}


@dataclass
class Rehearsal:
    experiment: object  # magtwin.experiment.Experiment
    calibration: CalibrationStage
    octant: OctantStage
    nv: NVStage
    final: FinalStage
    seconds: float
    out: Path
    figures: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        """What ``summary.json`` holds (people's units: mT, mm, deg)."""
        return {"experiment": self.experiment.model_dump(), "paper": PAPER,
                "calibration": self.calibration.summary(self.experiment.bench), "scan": self.octant.summary(),
                "nv": self.nv.summary(), "final": self.final.summary(), "seconds": self.seconds,
                "figures": self.figures}

    def report(self) -> str:
        return report_markdown(self.summary())


def rehearse(experiment=None, out: Path | str = "rehearsal", recorder_target: str | None = None,
             progress: bool = True) -> Rehearsal:
    """Run the rehearsal of ``experiment`` (a ``magtwin.experiment.Experiment``, a path to an experiment file,
    or None for the default) and write its folder ``out`` as a unit.

    Examples
    --------
    >>> r = rehearse(out="rehearsal")                     # doctest: +SKIP
    >>> r.final.angle_to_nv_axis_deg < 3                  # doctest: +SKIP
    True
    """
    from magtwin.experiment import Experiment, load_experiment
    from twin.io import OutputFolder

    exp = experiment if isinstance(experiment, Experiment) else load_experiment(experiment)
    folder = OutputFolder(out, "rehearse")
    with folder as tmp:
        result = _stages(exp, tmp, recorder_target, progress)
        result.out = Path(out)
    return result


def _stages(exp, tmp: Path, recorder_target, progress: bool) -> Rehearsal:
    from twin.figures import rehearsal_figures
    from twin.io import atomic_write_text, write_json

    t0 = time.perf_counter()
    bench = Bench(exp, tmp, recorder_target, progress)
    try:
        cal = calibration_stage(bench)
        octant = octant_stage(bench, cal.calibrated)
        nv = nv_stage(bench, cal.calibrated, octant)
        final = final_stage(bench, cal.calibrated, nv)
    finally:
        bench.close()
    result = Rehearsal(exp, cal, octant, nv, final, time.perf_counter() - t0, tmp)
    result.figures = [f.name for f in rehearsal_figures(result.summary(), tmp)] + ["design.png"]
    write_json(tmp / "summary.json", result.summary())
    atomic_write_text(tmp / "report.md", result.report())
    return result


class Bench:
    """The simulated bench of one rehearsal: the nominal twin, the truth, the robot and Hall sensor, the
    recorder, and the folder the stages write into."""

    def __init__(self, exp, out: Path, recorder_target, progress: bool):
        from bridge.connect import connect_hall, connect_robot
        from bridge.hall import SimHall
        from twin.config import load_tool
        from twin.hall_model import HallModel
        from twin.recording import Recorder
        from twin.setup import Setup
        from twin.twin import Twin

        self.exp, self.out, self.progress = exp, out, progress
        self.rng = np.random.default_rng(exp.experiment.seed)
        self.nominal = Twin(Setup(scene=exp.experiment.scene, tool=load_tool(exp.tool.file or None)))
        self.truth = Twin(bench_setup(self.nominal, exp))
        self.hall_model = HallModel(noise_T=exp.noise.hall_noise_mT * 1e-3, lsb_T=exp.noise.hall_lsb_mT * 1e-3)
        self.robot = connect_robot(exp.robot.connection, exp.robot.client, self.nominal.setup)
        if exp.hall.connection == "sim":
            self.hall = SimHall(self.truth, self.robot, self.hall_model, seed=exp.experiment.seed)
        else:
            self.hall = connect_hall(exp.hall.connection, self.truth, self.robot)
        self.calibration_q = np.zeros((0, 6))  # the calibration trajectory's poses, once planned
        self.recorder = Recorder(recorder_target or out / "rehearsal.rrd")
        self.recorder.log_model(self.nominal)

    def stage(self, name: str, total: int = 1) -> Progress:
        return Progress(name, total) if self.progress else _Silent()

    def run(self, plan, name: str, twin, field_mT: float = 1.0):
        """Save ``plan`` as plan_NAME.json, run it into run_NAME/, record it; (RunResult, waypoint records)."""
        from bridge.run import Tolerances, execute_plan
        from bridge.runlog import read_records
        from twin.plans import Plan

        path = plan.save(self.out / f"plan_{name}.json")
        result = execute_plan(Plan.load(path), twin, self.robot, self.hall, self.out / f"run_{name}",
                              tolerances=Tolerances(field_mT=field_mT, hall_samples=self.exp.noise.hall_samples))
        recs = [r for r in read_records(result.log) if r["type"] == "waypoint"]
        if recs:
            self.recorder.log_trajectory(twin, [r["q_meas"] for r in recs],
                                         B_pred_T=np.array([r["B_pred_mT"] for r in recs]) * 1e-3,
                                         B_meas_T=np.array([r["B_meas_mT"] for r in recs]) * 1e-3)
        return result, recs

    def close(self) -> None:
        self.robot.close()
        self.recorder.close()


class _Silent:
    def __call__(self, *a) -> None:
        pass

    def done(self, note: str = "") -> None:
        pass


def bench_setup(nominal, exp):
    """The truth's setup: the nominal one with the experiment's sensor pose errors and polarization error."""
    from scipy.spatial.transform import Rotation

    from twin.setup import SensorPose

    R = Rotation.from_rotvec(np.radians(exp.bench.sensor_rotation_deg)).as_matrix() @ nominal.sensor_rot
    sensor = SensorPose(position_m=tuple(nominal.sensor_pos + np.array(exp.bench.sensor_offset_mm) * 1e-3),
                        rpy_rad=tuple(Rotation.from_matrix(R).as_euler("xyz")))
    tool = nominal.setup.tool
    magnet = replace(tool.magnet, polarization_T=tool.magnet.polarization_T * (1 + exp.bench.polarization_error),
                     grade=None)
    return replace(nominal.setup, sensor=sensor, tool=replace(tool, magnet=magnet))


def calibration_stage(bench: Bench) -> CalibrationStage:
    from calibration.calfile import apply_calibration, load_calibration, write_calibration
    from calibration.hall_fit import fit_hall
    from calibration.trajectory import calibration_trajectory
    from twin.sequence import plan_sequence
    from twin.twin import Twin

    p = bench.stage("1/4 calibration run")
    stops = calibration_trajectory(bench.nominal)
    bench.calibration_q = np.array([s.q for s in stops if s.q is not None])  # the budget's calibration poses
    plan = plan_sequence(bench.nominal, stops)
    # the uncalibrated twin is expected to be off: a generous field tolerance for this run only
    result, recs = bench.run(plan, "calibration", bench.nominal, field_mT=20.0)
    Q = np.array([r["q_meas"] for r in recs])
    B = np.array([r["B_meas_mT"] for r in recs]) * 1e-3
    cal = fit_hall(bench.nominal, Q, B)
    path = write_calibration(bench.out / "cal.toml", bench.nominal, cal, source="run_calibration/run.jsonl")
    calibrated = Twin(apply_calibration(bench.nominal.setup, load_calibration(path)))
    p.done(f"alpha_y offset {np.degrees(cal.values['rot_y_rad']):.2f} deg (true "
           f"{bench.exp.bench.sensor_rotation_deg[1]:g})")
    return CalibrationStage(len(Q), result.stopped, cal.values, cal.sigmas, cal.residual_rms_before_T,
                            cal.residual_rms_after_T, cal.warnings, calibrated)


def octant_stage(bench: Bench, calibrated) -> OctantStage:
    from twin.design import FieldDesigner, similarity
    from twin.design_run import run_design
    from twin.figures import design_figure
    from twin.rotations import angle_between
    from twin.scan import grid
    from twin.sequence import plan_sequence

    t = bench.exp.targets
    ay, az = grid(0, 90, t.step_deg, "alpha_y"), grid(0, 90, t.step_deg, "alpha_z")
    p = bench.stage("2/4 octant design", len(ay) * len(az))
    bench.designer = FieldDesigner(calibrated)
    design = run_design(calibrated, t.field_mT * 1e-3, ay, az, methods=("axis", "field-ik"), designer=bench.designer,
                        progress=p)
    design_figure(design, bench.out / "design.png", title=f"{bench.exp.experiment.scene} at {t.field_mT:g} mT")
    bench.recorder.log_image("design", bench.out / "design.png")
    p.done()
    p = bench.stage("2/4 octant run")
    result, recs = bench.run(plan_sequence(calibrated, design.stops()), "scan", calibrated)
    ang = [float(np.degrees(angle_between(r["B_meas_mT"], r["target"]["B_target_mT"]))) for r in recs]
    S = [similarity(np.array(r["B_meas_mT"]) * 1e-3, np.array(r["target"]["B_target_mT"]) * 1e-3) for r in recs]
    expected = expected_accuracy(bench, design)
    p.done(f"{len(recs)} poses, mean angular error {np.mean(ang) if ang else float('nan'):.2f} deg (the error budget "
           f"expects {expected['this_bench']['mean_deg'] if expected else float('nan'):.2f})")
    return OctantStage(design, len(recs), result.stopped, ang, S, expected)


EXPECTED_RUNS = 20  # simulated benches behind the expected accuracy


def expected_accuracy(bench: Bench, design) -> dict:
    """The error budget's prediction after the twin's Hall calibration for the octant's own poses: with this
    simulated bench's error sources (what the measured mean should match) and with every documented source of
    a real bench (docs/budget.md), both with the experiment's Hall averaging."""
    from calibration.budget import ScanPoses, monte_carlo
    from calibration.error_sources import SOURCE_NAMES, check_values

    Q = np.array([s.q for s in design.stops() if s.q is not None])
    if len(Q) == 0:
        return {}
    poses = ScanPoses(Q, bench.nominal.states(Q).B_sensor, None, bench.calibration_q)
    b, n = bench.exp.bench, bench.exp.noise
    rotation = np.array(b.sensor_rotation_deg) - [0, 15.0, 0]  # the paper's 15 deg is part of every draw
    this_bench = {k: 0.0 for k in SOURCE_NAMES} | {
        "tcp_by_eye": float(np.sqrt(np.mean(np.square(b.sensor_offset_mm)))),
        "sensor_mount": float(np.sqrt(np.mean(np.square(rotation)))), "polarization": abs(b.polarization_error) * 100,
        "hall_noise": n.hall_noise_mT, "hall_lsb": n.hall_lsb_mT}
    seed = bench.exp.experiment.seed
    out = {}
    for name, values in (("this_bench", this_bench), ("real_bench", check_values({}))):
        stats = monte_carlo(bench.nominal, poses, values, EXPECTED_RUNS, seed, n.hall_samples)["calibrated"]
        out[name] = {k: stats[k] for k in ("mean_deg", "p95_deg", "bench_mean_deg_p05", "bench_mean_deg_p95")}
    return out


def nv_stage(bench: Bench, calibrated, octant: OctantStage) -> NVStage:
    from calibration.nv_workflow import NVExperiment, run_adaptive

    exp = bench.exp
    p = bench.stage("3/4 NV trajectories")
    axis_true = np.array(exp.nv.axis, float) if exp.nv.axis else bench.rng.normal(size=3)
    axis_true /= np.linalg.norm(axis_true)
    nv = NVExperiment(bench.truth, bench.truth.sensor_rot.T @ axis_true, D=exp.nv.D_GHz * 1e9, Pi=exp.nv.Pi_MHz * 1e6,
                      hall=bench.hall_model, hall_samples=exp.noise.hall_samples, seed=exp.experiment.seed)
    runs, last_q = {}, None
    for name, step, count in (("trajectory_1", 5, 6), ("trajectory_2", 2, 13)):
        runs[name], q = _nv_trajectory_run(bench, calibrated, nv, name, step, count)
        last_q = q if q is not None else last_q
    candidates = [pt.auto.q for pt in octant.design.points if pt.covered(pt.auto)]
    start = [s.q for s in _nv_stops(bench, 5, 3) if s.q is not None]
    meas, fits = run_adaptive(nv, candidates, start) if len(start) >= 3 and candidates else ([], [])
    adaptive = NVRun(len(meas), None, fits[-1] if fits else None,
                     float(np.degrees(nv.error(fits[-1]))) if fits else None)
    p.done(f"adaptive: {adaptive.n_points} ODMR points, error "
           f"{adaptive.error_deg if adaptive.error_deg is not None else float('nan'):.2f} deg")
    return NVStage(axis_true, runs["trajectory_1"], runs["trajectory_2"], adaptive, last_q)


def _nv_stops(bench: Bench, step: float, count: int):
    from twin.sequence import Stop
    from twin.targets import direction

    stops, q = [], None
    for k in range(count):
        d = bench.designer.auto(5e-3 * direction(np.radians(20), np.radians(20 + step * k)), q)
        if d.ok:
            q = d.q
        stops.append(Stop(f"nv ay=20 az={20 + step * k:g}", d.q if d.ok else None, None, d.B_target, d.reason))
    return stops


def _nv_trajectory_run(bench: Bench, calibrated, nv, name: str, step: float, count: int):
    from twin.sequence import plan_sequence

    result, recs = bench.run(plan_sequence(calibrated, _nv_stops(bench, step, count)), f"nv_{name}", calibrated)
    meas = [nv.measure(r["q_meas"]) for r in recs]
    fit = nv.fit(meas) if len(meas) >= 3 else None
    run = NVRun(len(meas), result.stopped, fit, float(np.degrees(nv.error(fit))) if fit is not None else None)
    return run, (np.array(recs[-1]["q_meas"]) if recs else None)


def final_stage(bench: Bench, calibrated, nv: NVStage) -> FinalStage:
    from calibration.nv_fit import angular_error
    from twin.sequence import Stop, plan_sequence

    p = bench.stage("4/4 final pose")
    fit = nv.adaptive.fit
    final = FinalStage(False)
    if fit is not None:
        target_world = bench.exp.targets.final_field_mT * 1e-3 * (calibrated.sensor_rot @ fit.axis)
        d = None
        for sign in (1, -1):  # the NV axis sign is not observable: either direction aligns the field with it
            d = bench.designer.auto(calibrated.sensor_rot.T @ (sign * target_world), nv.last_q)
            if d.within_tolerance:
                break
        if d is not None and d.ok:
            plan = plan_sequence(calibrated, [Stop("final: along the NV axis", d.q, None, d.B_target)],
                                 q_home=bench.robot.joints())
            result, recs = bench.run(plan, "final", calibrated)
            if recs:
                final = _final_result(bench, recs[-1], nv.true_axis_world, d.method, result.stopped, angular_error)
    p.done(f"field {final.angle_to_nv_axis_deg if final.ok else float('nan'):.2f} deg from the NV axis")
    return final


def _final_result(bench: Bench, rec: dict, axis_true, method, stopped, angular_error) -> FinalStage:
    B_true = bench.truth.state(rec["q_meas"]).B_sensor
    axis_sensor = bench.truth.sensor_rot.T @ axis_true
    magnitude = float(np.linalg.norm(B_true) * 1e3)
    holding = bench.robot.holding_torques() if hasattr(bench.robot, "holding_torques") else None
    return FinalStage(True, method, stopped, float(np.degrees(angular_error(B_true, axis_sensor))), magnitude,
                      abs(magnitude - bench.exp.targets.final_field_mT), list(rec["B_meas_mT"]), holding)


def rehearse_job(experiment_path=None, *, scene=None, out="rehearsal", rerun=None):
    """The rehearse command: a JobResult with the summary and the lines it prints."""
    from magtwin.experiment import load_experiment
    from magtwin.jobs import JobResult

    exp = load_experiment(experiment_path, scene=scene)
    if exp.experiment.kind != "paper":
        from magtwin.rehearse_beyond import beyond_job

        return beyond_job(exp, out)
    r = rehearse(exp, out, recorder_target=rerun)
    s = r.summary()
    c, sc, a, f = s["calibration"], s["scan"], s["nv"]["adaptive"], s["final"]
    lines = [f"rehearsal in {s['seconds']:.0f} s -> {Path(out) / 'report.md'}",
             f"  calibration: alpha_y offset {c['rotation_offset_deg'][1]:.2f} deg (true {c['rotation_true_deg'][1]:g}), "
             f"residual {c['residual_rms_before_mT']:.2f} -> {c['residual_rms_after_mT']:.3f} mT",
             f"  octant: coverage {100 * sc['coverage']['auto']:.0f} % (axis-aligned {100 * sc['coverage']['axis']:.0f} %), "
             f"measured mean angular error {_fmt(sc['angle_error_deg_mean'])} deg",
             f"  NV: adaptive {a['n_points']} ODMR points, error {_fmt(a['error_deg'])} deg"]
    if f.get("ok"):
        lines.append(f"  final: field {f['angle_to_nv_axis_deg']:.2f} deg from the NV axis, |B| error "
                     f"{f['magnitude_error_mT']:.3f} mT")
    return JobResult(s, "\n".join(lines))


def _fmt(x, digits=2) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"

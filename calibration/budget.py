"""The error budget of the seed paper's octant scan (Fig. 2B): a Monte Carlo over simulated benches, each one
draw of the static errors and a scan with per-move errors, before and after the twin's Hall calibration
(docs/budget.md section 3).

Two situations per bench:

* ``paper``: the paper's own procedure. The calibration arc of Fig. 2A (alpha_y 0 -> 90 deg at alpha_z = 0)
  fixes the frame's alpha_y and alpha_z offsets, then the octant is scanned; no other correction.
* ``calibrated``: the twin's Hall calibration (``calibration.hall_fit.fit_hall`` on the calibration
  trajectory: sensor position and rotation, polarization, Hall offset), then the octant.

The error of a pose is the angle between the Hall reading and the designed field (sensor frame), the amplitude
error the difference of their magnitudes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from calibration.bench_model import BenchKinematics, Belief, SimulatedBench
from calibration.error_sources import SOURCES, BenchDraw, check_values, only
from calibration.hall_fit import fit_frame_offsets, fit_hall
from calibration.trajectory import ARC_ALPHA_Y_DEG, calibration_trajectory
from twin.rotations import angle_between
from twin.scan import distance_limits, run_scan
from twin.targets import PoseTarget, distance_for_field

MODE_BIN_DEG = 0.25
SITUATIONS = ("paper", "calibrated")


@dataclass
class ScanPoses:
    """The nominal poses of one budget: the octant scan (joints, designed fields in the sensor frame), the
    paper's calibration arc (None: the paper's situation is not simulated) and the twin's calibration
    trajectory (joints)."""

    Q_scan: np.ndarray
    design_T: np.ndarray
    Q_arc: np.ndarray | None
    Q_calibration: np.ndarray

    @property
    def situations(self) -> tuple[str, ...]:
        return SITUATIONS if self.Q_arc is not None else ("calibrated",)

    @classmethod
    def octant(cls, twin, field_T: float, alpha_y, alpha_z) -> "ScanPoses":
        scan = run_scan(twin, field_T=field_T, alpha_y=alpha_y, alpha_z=alpha_z, workers=1)
        ok = [p for p in scan.points if p.reachable]
        if not ok:
            raise ValueError("no pose of the octant is reachable in this scene: nothing to budget")
        return cls(np.array([p.q for p in ok]), np.array([p.B_design for p in ok]), paper_arc(twin, field_T),
                   np.array([s.q for s in calibration_trajectory(twin) if s.q is not None]))


def paper_arc(twin, field_T: float) -> np.ndarray:
    """The joints of the seed paper's Fig. 2A arc: alpha_y 0 -> 90 deg at alpha_z = 0, at the scan's distance."""
    from twin.ik import PoseIK

    twin.setup.tool.require_axial("the error budget of the paper's octant scan")

    ik, r = PoseIK(twin), distance_for_field(twin.field, field_T, distance_limits(twin))
    Q, q_prev = [], None
    for ay in ARC_ALPHA_Y_DEG:
        t = PoseTarget(twin.sensor_pos, np.radians(ay), 0.0, r)
        sol = ik.solve(t.magnet_position, t.axis, q_start=q_prev)
        if sol.ok:
            Q.append(sol.q)
            q_prev = sol.q
    if len(Q) < 3:
        raise ValueError(f"only {len(Q)} poses of the calibration arc are reachable: the frame cannot be corrected")
    return np.array(Q)


@dataclass
class BenchErrors:
    """Angular (deg) and amplitude (mT) errors of every scan pose on one bench, per situation."""

    angle_deg: dict[str, np.ndarray]
    amplitude_mT: dict[str, np.ndarray]


def simulate_bench(nominal, kin: BenchKinematics, poses: ScanPoses, values: dict, seed: np.random.SeedSequence,
                   hall_samples: int = 1) -> BenchErrors:
    """One bench: static draw, the paper's frame correction and the twin's calibration, two octant scans."""
    s_static, s_arc, s_cal, s_scan = seed.spawn(4)
    draw = BenchDraw.draw(values, np.random.default_rng(s_static), len(kin.bodies))
    bench = SimulatedBench(kin, draw, poses.Q_scan[0], hall_samples)
    beliefs = {"calibrated": _twin_calibration(nominal, bench, poses.Q_calibration, np.random.default_rng(s_cal))}
    if poses.Q_arc is not None:
        beliefs["paper"] = _paper_frame(nominal, bench, poses.Q_arc, np.random.default_rng(s_arc))
    dT = draw.scan_delta_T_K * np.linspace(0, 1, len(poses.Q_scan))
    angle, amplitude = {}, {}
    for name, belief in beliefs.items():
        b = bench.readings(poses.Q_scan, np.random.default_rng(s_scan), belief, dT)  # same per-move draws
        angle[name] = np.degrees(angle_between(b, poses.design_T))
        amplitude[name] = np.abs(np.linalg.norm(b, axis=1) - np.linalg.norm(poses.design_T, axis=1)) * 1e3
    return BenchErrors(angle, amplitude)


def _paper_frame(nominal, bench: SimulatedBench, Q_arc, rng) -> Belief:
    b = bench.readings(Q_arc, rng)
    _, Bw = nominal.field_at_sensor(*nominal.magnet_poses(Q_arc)[2:])
    return Belief(W=Rotation.from_rotvec(fit_frame_offsets(Bw, b, nominal.sensor_rot)).as_matrix())


def _twin_calibration(nominal, bench: SimulatedBench, Q_cal, rng) -> Belief:
    cal = fit_hall(nominal, Q_cal, bench.readings(Q_cal, rng)).values
    return Belief(dp=np.array([cal["dx_m"], cal["dy_m"], cal["dz_m"]]),
                  W=Rotation.from_rotvec([cal["rot_x_rad"], cal["rot_y_rad"], cal["rot_z_rad"]]).as_matrix(),
                  polarization_scale=cal["polarization_scale"],
                  offset_T=np.array([cal["offset_x_T"], cal["offset_y_T"], cal["offset_z_T"]]))


def monte_carlo(nominal, poses: ScanPoses, values: dict, runs: int, seed: int, hall_samples: int = 1,
                kin: BenchKinematics | None = None) -> dict[str, dict]:
    """``runs`` benches with ``values``; per situation the statistics of ``error_statistics``."""
    kin = kin or BenchKinematics(nominal)
    benches = [simulate_bench(nominal, kin, poses, values, s, hall_samples)
               for s in np.random.SeedSequence(seed).spawn(runs)]
    return {name: error_statistics([b.angle_deg[name] for b in benches], [b.amplitude_mT[name] for b in benches])
            for name in poses.situations}


def error_statistics(angles_deg: list[np.ndarray], amplitudes_mT: list[np.ndarray]) -> dict:
    """Pooled mean, mode (peak of the 0.25 deg histogram: its bin centre), 95th percentile, the 5-95 % band of
    the per-bench means, and the mean amplitude error."""
    pooled = np.concatenate(angles_deg)
    bench_means = np.array([a.mean() for a in angles_deg])
    edges = np.arange(0, pooled.max() + 2 * MODE_BIN_DEG, MODE_BIN_DEG)
    counts, _ = np.histogram(pooled, edges)
    k = int(np.argmax(counts))
    return {"mean_deg": float(pooled.mean()), "mode_deg": float((edges[k] + edges[k + 1]) / 2),
            "p95_deg": float(np.percentile(pooled, 95)),
            "bench_mean_deg_p05": float(np.percentile(bench_means, 5)),
            "bench_mean_deg_p95": float(np.percentile(bench_means, 95)),
            "amplitude_mean_mT": float(np.concatenate(amplitudes_mT).mean()),
            "histogram": {"bin_deg": MODE_BIN_DEG, "counts": counts.tolist()}}


class BudgetState:
    """A process's own nominal twin and bench kinematics (worker processes build theirs from the setup)."""

    def __init__(self, twin):
        self.twin, self.kin = twin, BenchKinematics(twin)

    @classmethod
    def for_setup(cls, setup) -> "BudgetState":
        from twin.twin import Twin

        return cls(Twin(setup))


def _monte_carlo_task(state: BudgetState, task) -> dict:
    poses, values, runs, seed, hall_samples = task
    return monte_carlo(state.twin, poses, values, runs, seed, hall_samples, state.kin)


def error_budget(nominal, poses: ScanPoses, values: dict | None = None, *, runs: int = 30, seed: int = 0,
                 hall_samples: int = 1, alone: bool = True, workers: int | None = 1, progress=None) -> dict:
    """The whole budget: every source together and (``alone``) each source alone, on the same benches (the
    same seed); the configurations on ``workers`` processes (None: all cores), identical for any count."""
    from twin.parallel import map_ordered

    values = check_values(values or {})
    configs = [values] + ([only(values, s.name) for s in SOURCES] if alone else [])
    tasks = [(poses, v, runs, seed, hall_samples) for v in configs]
    results = map_ordered(nominal.setup, BudgetState.for_setup, _monte_carlo_task, tasks, workers,
                          BudgetState(nominal), progress, min_items_per_worker=1)
    return {"values": values, "together": results[0],
            "alone": {s.name: r for s, r in zip(SOURCES, results[1:])}, "runs": runs, "seed": seed,
            "hall_samples": hall_samples, "n_poses": len(poses.Q_scan)}


def match_paper(nominal, poses: ScanPoses, budget: dict, *, sources: int = 5, workers: int | None = 1,
                progress=None) -> list[dict]:
    """What the paper's octant needs: the ``sources`` largest contributors, one at a time, at values across
    their documented range and beyond it (1.5 and 2 times its top), the others at their values; then every
    source at the top of its range together. Each with the predicted statistics and whether it agrees with the
    paper (``calibration.budget_report.agrees``)."""
    from calibration.budget_report import agrees
    from twin.parallel import map_ordered

    by_name = {s.name: s for s in SOURCES}
    alone, values = budget["alone"], budget["values"]
    top = sorted(alone, key=lambda n: -alone[n]["paper"]["mean_deg"])[:sources]
    trials = []  # (source, value, unit, in range, values)
    for name in top:
        lo, hi = by_name[name].range
        for v in (*np.linspace(lo, hi, 3), 1.5 * hi, 2 * hi):
            if v > 0:
                trials.append((name, float(v), by_name[name].unit, bool(lo <= v <= hi), values | {name: float(v)}))
    trials.append(("every source at the top of its range", float("nan"), "", True,
                   {s.name: s.range[1] for s in SOURCES}))
    tasks = [(poses, t[4], budget["runs"], budget["seed"], budget["hall_samples"]) for t in trials]
    results = map_ordered(nominal.setup, BudgetState.for_setup, _monte_carlo_task, tasks, workers,
                          BudgetState(nominal), progress, min_items_per_worker=1)
    keys = ("mean_deg", "mode_deg", "bench_mean_deg_p05", "bench_mean_deg_p95")
    return [{"source": name, "value": None if np.isnan(v) else v, "unit": unit, "in_range": ok,
             **{k: r["paper"][k] for k in keys}, "agrees": agrees(r["paper"])}
            for (name, v, unit, ok, _), r in zip(trials, results)]

"""magtwin benchmarks: each entry is measured side by side with its bare-library baseline in the same run.

    python tools/bench.py [NAME ...]      # all entries by default; one JSON object on stdout, keyed by name

Benchmarks are not tests: nothing here asserts a time. Rates are medians over repeats.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Callable

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _side_by_side(n: int, twin_fn, bare_fn, repeats: int) -> dict:
    t_twin, t_bare = _median_time(twin_fn, repeats), _median_time(bare_fn, repeats)
    return {"n": n, "twin_per_s": n / t_twin, "bare_per_s": n / t_bare, "ratio": t_bare / t_twin,
            "repeats": repeats}


def field_throughput(n: int = 10_000, repeats: int = 7) -> dict:
    """B at the sensor for n magnet poses: the twin's batched field vs a bare magpylib getB of the same magnet
    (Collection of outer cylinder and hole) on a path of the same poses."""
    import magpylib as magpy
    from scipy.spatial.transform import Rotation

    from twin import Twin

    twin = Twin()
    rng = np.random.default_rng(0)
    pos = twin.sensor_pos + rng.normal(size=(n, 3)) * 0.05 + [-0.12, 0, 0]
    rot = Rotation.random(n, random_state=1).as_matrix()

    m, src = twin.setup.tool.magnet, twin.field.sources
    parts = [magpy.magnet.Cylinder(dimension=tuple(d), polarization=tuple(p), position=tuple(x),
                                   orientation=Rotation.from_matrix(r))
             for d, p, x, r in zip(src.dimensions, src.polarizations, src.positions, src.rotations)]
    magnet = magpy.Collection(*parts)
    magnet.position = pos
    magnet.orientation = Rotation.from_matrix(rot)
    sensor = magpy.Sensor(position=twin.sensor_pos)

    def twin_fn():
        return twin.field_at_sensor(pos, rot)

    def bare_fn():
        return magpy.getB(magnet, sensor, sumup=True)

    np.testing.assert_allclose(twin_fn()[1], np.squeeze(bare_fn()), rtol=1e-7, atol=1e-12)  # same work
    out = _side_by_side(n, twin_fn, bare_fn, repeats)
    out.update(_configurations(twin, magnet, sensor, n, repeats, rng))
    out["magnet"] = f"D{m.diameter_m * 1e3:g} x {m.length_m * 1e3:g} mm, hole {m.hole}"
    return out


def _configurations(twin, magnet, sensor, n, repeats, rng) -> dict:
    """Whole configurations (forward kinematics + field at the sensor) per second: through the field plugin's
    batched MuJoCo forward passes (``Twin.states`` with the plugin, all cores), through the Python path, and a
    bare baseline written here: a plain loop of ``mj_kinematics`` and one batched magpylib ``getB``."""
    import mujoco
    from scipy.spatial.transform import Rotation

    from twin.core.parallel import default_workers
    from twin.field.plugin import unavailable_reason

    Q = rng.uniform(*twin.joint_range.T, size=(n, 6))
    model, data, adr, site = twin.model, mujoco.MjData(twin.model), twin.assembly.joint_qpos, twin.assembly.magnet_site

    def bare():
        pos, rot = np.empty((n, 3)), np.empty((n, 3, 3))
        for i, q in enumerate(Q):
            data.qpos[adr] = q
            mujoco.mj_kinematics(model, data)
            pos[i], rot[i] = data.site_xpos[site], data.site_xmat[site].reshape(3, 3)
        magnet.position, magnet.orientation = pos, Rotation.from_matrix(rot)
        return magpy_getB(magnet, sensor)

    engine = twin.engine
    twin.engine = "python"
    out = {"configurations_per_s": n / _median_time(lambda: twin.states(Q), repeats)}
    twin.engine = engine
    bare_rate = n / _median_time(bare, repeats)
    out["bare_configurations_per_s"] = bare_rate
    if engine != "plugin":
        out["plugin"] = f"not available: {unavailable_reason()}"
        return out
    np.testing.assert_allclose(twin.states(Q).B_world, np.squeeze(bare()), rtol=1e-7, atol=1e-12)  # same work
    rate = n / _median_time(lambda: twin.states(Q), repeats)
    out.update({"plugin_configurations_per_s": rate, "plugin_threads": default_workers(),
                "plugin_ratio": rate / bare_rate})
    return out


def magpy_getB(magnet, sensor):
    import magpylib as magpy

    return magpy.getB(magnet, sensor, sumup=True)


def collision_rate(n: int = 10_000, repeats: int = 5, scene: str = "free") -> dict:
    """Configurations per second through the twin's collision check vs a bare mj_kinematics + mj_collision
    loop on the same model and configurations."""
    import mujoco

    from twin import CollisionChecker, Setup, Twin

    twin = Twin(Setup(scene=scene))
    checker = CollisionChecker(twin.assembly)
    model, data = twin.model, mujoco.MjData(twin.model)
    Q = np.random.default_rng(0).uniform(*twin.joint_range.T, size=(n, 6))
    adr = twin.assembly.joint_qpos

    def bare_fn():
        free = 0
        for q in Q:
            data.qpos[adr] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_collision(model, data)
            free += data.ncon == 0
        return free

    out = _side_by_side(n, lambda: checker.free_mask(Q), bare_fn, repeats)
    out["free_fraction"] = float(checker.free_mask(Q).mean())
    out["scene"] = scene
    out["ngeom"] = int(model.ngeom)
    return out


def collision_rate_confocal() -> dict:
    return collision_rate(scene="confocal")


def _free_pairs(checker, joint_range, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(joint_range).T
    configs = []
    while len(configs) < 2 * n:
        q = rng.uniform(lo, hi)
        if checker.is_free(q):
            configs.append(q)
    return list(zip(configs[::2], configs[1::2]))


def _plan_stats(checker, joint_range, pairs, straight, planner, timeout_s) -> dict:
    from twin.planning.paths import first_collision, plan_path

    ms, ok = [], 0
    for a, b in pairs:
        r = plan_path(checker, joint_range, a, b, planner, timeout_s)
        ms.append(r.planning_time_s * 1e3)
        valid = r.ok and first_collision(checker, r.path) is None  # checked again here, outside the timing
        ok += valid and r.planning_time_s <= timeout_s
    ms = np.array(ms)
    hard = ms[~straight]
    return {"planner": planner, "success_rate": ok / len(pairs), "median_ms": float(np.median(ms)),
            "p95_ms": float(np.percentile(ms, 95)),
            "median_ms_when_the_straight_line_collides": float(np.median(hard)) if len(hard) else None,
            "p95_ms_when_the_straight_line_collides": float(np.percentile(hard, 95)) if len(hard) else None,
            "n_when_the_straight_line_collides": int(len(hard)), "max_ms": float(ms.max())}


def plan_time(n: int = 200, timeout_s: float = 1.0) -> dict:
    """200 random pairs of free configurations in the confocal scene, planned by each planner in process, the
    time including dense re-validation. ``default`` is the planner ``magtwin plan`` uses (the scene's roadmap)
    from a cold cache (its build timed apart); ``default_warm`` the same roadmap on 200 new pairs after these
    (what a session that has planned before sees); RRTConnect and LBKPIECE1 on the same pairs are the baseline."""
    import tempfile

    from twin import CollisionChecker, Setup, Twin
    from twin.planning import paths as planning
    from twin.planning.paths import first_collision
    from twin.planning.planners import DEFAULT_PLANNER, SAMPLING_PLANNERS

    twin = Twin(Setup(scene="confocal"))
    checker = CollisionChecker(twin.assembly)
    pairs = _free_pairs(checker, twin.planning_range, n, 7)
    straight = np.array([first_collision(checker, np.stack(p)) is None for p in pairs])
    out = {"n": n, "timeout_s": timeout_s, "straight_line_free": int(straight.sum())}
    with tempfile.TemporaryDirectory() as home:
        old = os.environ.get("MAGTWIN_HOME")
        os.environ["MAGTWIN_HOME"] = home
        planning._ROADMAPS.clear()
        try:
            t0 = time.perf_counter()
            planning.roadmap_for(checker, twin.planning_range)
            out["roadmap_build_s"] = time.perf_counter() - t0
            out["default"] = _plan_stats(checker, twin.planning_range, pairs, straight, DEFAULT_PLANNER, timeout_s)
            more = _free_pairs(checker, twin.planning_range, n, 8)
            more_straight = np.array([first_collision(checker, np.stack(p)) is None for p in more])
            out["default_warm"] = _plan_stats(checker, twin.planning_range, more, more_straight, DEFAULT_PLANNER,
                                              timeout_s)
        finally:
            planning._ROADMAPS.clear()
            if old is None:
                os.environ.pop("MAGTWIN_HOME", None)
            else:
                os.environ["MAGTWIN_HOME"] = old
    for planner in SAMPLING_PLANNERS:
        out[planner] = _plan_stats(checker, twin.planning_range, pairs, straight, planner, timeout_s)
    base, ours = (out[k]["median_ms_when_the_straight_line_collides"] for k in ("RRTConnect", "default"))
    out["default"]["ratio_to_RRTConnect"] = base / ours if base and ours else None
    return out


def _fk_targets(twin, checker, n, seed=0):
    """Targets made by FK of random collision-free configurations inside the planning range (the joint range
    less the safety gate's margin): reachable by construction. Returns (configurations, centres, axes)."""
    rng = np.random.default_rng(seed)
    lo, hi = twin.planning_range.T
    Q = []
    while len(Q) < n:
        q = rng.uniform(lo, hi)
        if checker.is_free(q):
            Q.append(q)
    states = twin.states(np.array(Q))
    return np.array(Q), states.magnet_pos, states.magnet_rot[:, :, 0]


class _MinkPoseIK:
    """Today's path before the closed form, kept here as the baseline: mink descents (position task and
    AxisAlignTask under ConfigurationLimit, full Gauss-Newton steps) from the start, home, seven postures facing
    the target and 16 random seeds, the first converged one (1e-5 m, 1e-5 rad) that is collision-free wins."""

    POSTURES = np.array([[0, 0.0, 0.0, 0, -1.0, 0], [0, -0.6, 0.3, 0, -1.2, 0], [0, 0.3, -0.8, 0, -0.5, 0],
                         [0, -0.3, -0.3, 1.2, -1.0, -1.0], [0, -0.3, -0.3, -1.2, -1.0, 1.0],
                         [0, -0.9, 0.9, 0, -1.5, 0], [0, 0.4, 0.6, 0, 1.2, 0]])

    def __init__(self, twin, checker):
        import mink

        from twin.bench.ned2 import PLANNING_LIMIT_MARGIN_RAD
        from twin.model.assembly import MAGNET_SITE

        self.twin, self.checker, self.mink = twin, checker, mink
        self.cfg = mink.Configuration(twin.model)
        self.pos = mink.FrameTask(MAGNET_SITE, "site", position_cost=1.0, orientation_cost=0.0)
        self.axis = mink.AxisAlignTask(MAGNET_SITE, "site", axis=(1.0, 0.0, 0.0), cost=1.0)
        self.limits = [mink.ConfigurationLimit(twin.model, gain=0.95, min_distance_from_limits=PLANNING_LIMIT_MARGIN_RAD)]
        self.rng = np.random.default_rng(0)

    def solve(self, p, a) -> bool:
        from twin.bench.ned2 import HOME

        self.pos.set_target(self.mink.SE3.from_translation(p))
        self.axis.set_target(a)
        lo, hi = self.twin.planning_range.T
        postures = self.POSTURES.copy()
        postures[:, 0] = np.arctan2(p[1], p[0])
        site, adr = self.twin.assembly.magnet_site, self.twin.assembly.joint_qpos
        for seed in [HOME, *postures, *self.rng.uniform(lo, hi, size=(16, 6))]:
            q = self.cfg.q.copy()
            q[adr] = np.clip(seed, lo, hi)
            self.cfg.update(q)
            for _ in range(60):
                v = self.mink.solve_ik(self.cfg, [self.pos, self.axis], dt=1.0, solver="daqp", damping=1e-6,
                                       limits=self.limits)
                self.cfg.integrate_inplace(v, 1.0)
                d = self.cfg.data
                x = d.site_xmat[site].reshape(3, 3)[:, 0]
                if np.linalg.norm(d.site_xpos[site] - p) < 1e-5 and np.arccos(min(1.0, x @ a)) < 1e-5:
                    if self.checker.is_free(np.clip(self.cfg.q[adr], lo, hi)):
                        return True
                    break
        return False


def _per_target_ms(fn, targets) -> np.ndarray:
    times = []
    for t in targets:
        t0 = time.perf_counter()
        fn(*t)
        times.append(time.perf_counter() - t0)
    return np.array(times) * 1e3


def ik_success(n: int = 1000, n_batch: int = 10_000) -> dict:
    """The closed-form magnet-pose IK on n FK-made targets: every branch with the joint limits applied (success:
    the original configuration is among them), on the compiled kernel where it is built and on the numpy path
    side by side, then with the collision filtering, then the chosen pose; a batch of n_batch targets; and
    today's path before it (multi-seed mink) on the same targets."""
    from twin import CollisionChecker, Twin
    from twin.kinematics.magnet_ik import MagnetIK
    from twin.kinematics.native_ik import ik_engine
    from twin.kinematics.pose_ik import PoseIK

    twin = Twin()
    checker = CollisionChecker(twin.assembly)
    ik = PoseIK(twin, checker)
    Q, centres, axes = _fk_targets(twin, checker, n)
    rng = twin.planning_range

    def branches(p, a, solver=ik.analytic):
        b = solver.solve(p, a)
        return b.q[b.in_range(rng)]

    ms = _per_target_ms(branches, zip(centres, axes))
    numpy_solver = MagnetIK(twin.assembly, engine="python")  # the same search without the compiled kernel
    numpy_ms = _per_target_ms(lambda p, a: branches(p, a, numpy_solver), zip(centres, axes))
    found = 0
    for q, p, a in zip(Q, centres, axes):
        d = np.abs((branches(p, a)[:, :5] - q[:5] + np.pi) % (2 * np.pi) - np.pi)
        found += bool(len(d)) and d.max(axis=1).min() < 1e-6
    filtered = _per_target_ms(lambda p, a: ik.branches(p[None], a[None], reasons=False), zip(centres, axes))
    chosen = _per_target_ms(ik.solve, zip(centres, axes))
    lo, hi = rng.T
    Qb = np.random.default_rng(1).uniform(lo, hi, size=(n_batch, 6))
    pb, ab = ik.analytic.forward(Qb)
    t0 = time.perf_counter()
    ik.analytic.solve(pb, ab).in_range(rng)
    batch_s = time.perf_counter() - t0
    mink_ik = _MinkPoseIK(twin, checker)
    mink_ok, mink_times = 0, []
    for p, a in zip(centres, axes):
        t0 = time.perf_counter()
        mink_ok += mink_ik.solve(p, a)
        mink_times.append(time.perf_counter() - t0)
    mink_ms = np.array(mink_times) * 1e3
    t0 = time.perf_counter()
    numpy_solver.solve(pb, ab).in_range(rng)
    numpy_batch_s = time.perf_counter() - t0
    return {"n": n, "engine": ik_engine(), "success_rate": found / n, "median_ms": float(np.median(ms)),
            "p95_ms": float(np.percentile(ms, 95)), "batch_targets_per_s": n_batch / batch_s, "batch_n": n_batch,
            "numpy_path": {"median_ms": float(np.median(numpy_ms)), "p95_ms": float(np.percentile(numpy_ms, 95)),
                           "batch_targets_per_s": n_batch / numpy_batch_s,
                           "median_ratio": float(np.median(ms) / np.median(numpy_ms))},
            "with_collision_filtering": {"median_ms": float(np.median(filtered)),
                                         "p95_ms": float(np.percentile(filtered, 95))},
            "chosen_pose": {"median_ms": float(np.median(chosen)), "p95_ms": float(np.percentile(chosen, 95))},
            "mink_path": {"success_rate": mink_ok / n, "median_ms": float(np.median(mink_ms)),
                          "p95_ms": float(np.percentile(mink_ms, 95))},
            "ratio": float(np.median(mink_ms) / np.median(chosen))}


def scan_time(step_deg: float = 5.0) -> dict:
    """A 19 x 19 octant scan at 5 mT end to end (targets, IK, collision checks, field) vs the multi-seed mink
    IK of the same poses (today's path before the closed form)."""
    from twin import CollisionChecker, Twin
    from twin.field.targets import PoseTarget
    from twin.studies.scan import grid, run_scan

    twin = Twin()
    ay, az = grid(0, 90, step_deg, "alpha_y"), grid(0, 90, step_deg, "alpha_z")
    t0 = time.perf_counter()
    result = run_scan(twin, field_T=5e-3, alpha_y=ay, alpha_z=az)
    t_twin = time.perf_counter() - t0
    n = len(result.points)
    r = result.points[0].distance_m
    mink_ik = _MinkPoseIK(twin, CollisionChecker(twin.assembly))
    t0 = time.perf_counter()
    for p in result.points:
        target = PoseTarget(twin.sensor_pos, p.alpha_y, p.alpha_z, r)
        mink_ik.solve(target.magnet_position, target.axis)
    t_bare = time.perf_counter() - t0
    return {"n": n, "seconds": t_twin, "twin_poses_per_s": n / t_twin, "mink_poses_per_s": n / t_bare,
            "ratio": t_bare / t_twin, "n_reachable": result.summary()["n_reachable"]}


def _straight_down_sensor(twin) -> np.ndarray:
    """5 mT along world -z, in the sensor frame the designer takes."""
    return twin.sensor_rot.T @ np.array([0.0, 0.0, -5e-3])


def design_time(n: int = 12) -> dict:
    """Seconds per target for each design method on n random octant targets and the field straight down in the
    confocal scene (the axis method, the plain axis-aligned pose IK, is the baseline), and ``full_20mT``: the
    whole confocal sphere at 20 mT on a 30-degree grid, designed end to end, with a reason for every miss."""
    from twin import Setup, Twin
    from twin.design import FieldDesigner
    from twin.design.methods import METHODS
    from twin.field.targets import direction
    from twin.studies.design_grid import run_design
    from twin.studies.scan import grid

    twin = Twin(Setup(scene="confocal"))
    fd = FieldDesigner(twin)
    rng = np.random.default_rng(3)
    targets = [5e-3 * direction(*rng.uniform(0, np.pi / 2, 2)) for _ in range(n)] + [_straight_down_sensor(twin)]
    out = {"n": len(targets), "scene": "confocal"}
    for method in METHODS:
        times, ok = [], 0
        for B in targets:
            t0 = time.perf_counter()
            ok += fd.design(method, B).within_tolerance
            times.append(time.perf_counter() - t0)
        out[method] = {"median_s": float(np.median(times)), "max_s": float(np.max(times)),
                       "straight_down_s": times[-1], "within_tolerance": ok / len(targets)}
    ay, az = grid(-90, 90, 30, "alpha_y"), grid(-180, 150, 30, "alpha_z")
    seconds = {}
    for workers in (None, 1):  # all cores, then one
        t0 = time.perf_counter()
        res = run_design(twin, 20e-3, ay, az, workers=workers)
        seconds[workers] = time.perf_counter() - t0
    misses = [p.chosen.reason for p in res.points if not p.covered(p.chosen)]
    kinds = [_reason_kind(r) for r in misses]
    out["full_20mT"] = {"n": len(res.points), "seconds": seconds[None], "workers": os.cpu_count(),
                        "seconds_1_worker": seconds[1], "coverage": res.summary()["coverage"]["auto"],
                        "misses": len(misses), "misses_without_a_reason": sum(not r for r in misses),
                        "reasons": {k: kinds.count(k) for k in sorted(set(kinds))}}
    return out


def _reason_kind(reason: str | None) -> str:
    """'axis: axis pose: joint_limits; field-ik: no free solution: 660 placements ...; replace: no free displaced
    pose among 43 tried' -> 'axis pose joint_limits; no free solution; no free displaced pose among N tried'."""
    import re

    if not reason:
        return "none"
    parts = [p.split(":", 1)[-1].strip() for p in reason.split("; ") if ":" in p]
    return "; ".join(re.sub(r"\d+", "N", re.sub(r":.*", "", re.sub(r"^axis pose: ", "axis pose ", p))) for p in parts)


def _design_cli_seconds(workers: int, out_dir: str) -> tuple[float, dict]:
    import subprocess

    cmd = [sys.executable, "-m", "magtwin", "design", "--scene", "confocal", "--sphere", "octant", "--step-deg", "10",
           "--workers", str(workers), "--json", "--out", out_dir]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return time.perf_counter() - t0, json.loads(done.stdout)


def design_grid() -> dict:
    """The 10-degree confocal octant designed end to end (targets, design, plan, files) by ``magtwin design`` in
    a fresh process, on every core and on one (the same roadmap cache for both, built by a first run)."""
    import tempfile

    workers = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        cold, _ = _design_cli_seconds(workers, f"{tmp}/cold")
        seconds, summary = _design_cli_seconds(workers, f"{tmp}/many")
        one, summary_one = _design_cli_seconds(1, f"{tmp}/one")
    same = summary["coverage"] == summary_one["coverage"]
    return {"seconds": seconds, "workers": workers, "seconds_1_worker": one, "seconds_first_run": cold,
            "coverage": summary["coverage"]["auto"], "same_result_on_1_worker": same,
            "n_targets": summary.get("n_targets"), "plan_waypoints": summary.get("plan_waypoints")}


def coverage(step_deg: float = 15.0) -> dict:
    """Octant coverage (S >= 0.95, <= 1 deg) per method and for auto, in both lab scenes (the cryostat in its
    free top/back octant and in the +x +y -z one)."""
    from twin import Setup, Twin
    from twin.studies.design_grid import run_design
    from twin.studies.scan import grid

    out = {"step_deg": step_deg, "field_mT": 5.0}
    for scene, az in (("confocal", (0, 90)), ("cryostat", (90, 180)), ("cryostat", (0, 90))):
        twin = Twin(Setup(scene=scene))
        t0 = time.perf_counter()
        res = run_design(twin, 5e-3, grid(0, 90, step_deg, "alpha_y"), grid(*az, step_deg, "alpha_z"))
        s = res.summary()
        s["seconds"] = time.perf_counter() - t0
        out[f"{scene} az {az[0]}-{az[1]}"] = s
    # The acceptance grid of the field-IK alone: the paper's 10 deg octant in the confocal scene.
    twin = Twin(Setup(scene="confocal"))
    t0 = time.perf_counter()
    res = run_design(twin, 5e-3, grid(0, 90, 10, "alpha_y"), grid(0, 90, 10, "alpha_z"), methods=("field-ik",))
    s = res.summary()
    s["within_0.5deg_0.05mT"] = float(np.mean([p.designs["field-ik"].within_tolerance for p in res.points]))
    s["seconds"] = time.perf_counter() - t0
    out["confocal field-ik 10 deg"] = s
    return out


def import_time(repeats: int = 5) -> dict:
    """Seconds for ``import magtwin; magtwin.VectorMagnet`` in a fresh interpreter (median of repeats), beside a
    bare ``import mujoco`` and ``import magpylib`` (what the lazy API spares a ``magtwin --help``)."""
    import subprocess

    def seconds(code: str) -> float:
        runs = []
        for _ in range(repeats):
            out = subprocess.run([sys.executable, "-c", f"import time; t0 = time.perf_counter(); {code}; "
                                  "print(time.perf_counter() - t0)"], capture_output=True, text=True, check=True)
            runs.append(float(out.stdout))
        return statistics.median(runs)

    return {"magtwin_VectorMagnet_s": seconds("import magtwin; magtwin.VectorMagnet"),
            "mujoco_s": seconds("import mujoco"), "magpylib_s": seconds("import magpylib"), "repeats": repeats}


def track(duration_s: float = 600.0) -> dict:
    """``magtwin track`` on the confocal bench (seed 0, ODMR 2 s, 0.2 MHz, 5-20 mT) at D = 0.1 and 0.42 deg^2/s:
    the tracker beside its two baselines, align-once-and-hold and re-fit-from-scratch, against the same NV in
    the same run (ratios to hold), and the same at D = 0.1 in the free scene, where the arm has room at 20 mT."""
    import tempfile

    from magtwin.jobs.rehearse import track as track_job
    from magtwin.workflows.track_bench import TrackBench

    out = {}
    for scene, D in (("confocal", 0.1), ("confocal", 0.42), ("free", 0.1)):
        bench = TrackBench(scene, math.radians(math.radians(D)), duration_s)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            s = track_job(bench, Path(tmp) / "track").summary
        keys = ("mean_angle_deg", "p95_angle_deg", "hold_mean_angle_deg", "refit_mean_angle_deg",
                "cone_coverage_2sigma", "improvement_over_hold", "n_steps", "field_mT_median", "move_s_median")
        out[f"{scene}_D{D:g}"] = {k: s[k] for k in keys} | {"wall_s": time.perf_counter() - t0}
    return out


def _place_tasks(n: int):
    """n setups of the confocal screen (5 mT octant, 15-degree grid, default catalogue) whose base stands free of
    the scene (a refused setup costs nothing), spread over the lattice."""
    from magtwin.jobs.place import place_spec
    from twin.bench.setup import Setup
    from twin.model.twin import Twin
    from twin.placement.catalogue import default_catalogue
    from twin.placement.score import base_overlap
    from twin.placement.search import screen_tasks

    spec = place_spec(Setup(scene="confocal"), default_catalogue(), step_deg=7.5)
    tasks, _ = screen_tasks(spec, Twin(spec.setup))
    free = [t for t in tasks if base_overlap(Twin(t.setup)) is None]
    return free[::max(1, len(free) // n)][:n]


def _spin(n: int = 20_000_000) -> float:
    t0 = time.perf_counter()
    total = 0
    for i in range(n):
        total += i
    return time.perf_counter() - t0


def _cpu_ceiling() -> float:
    """The machine's own ratio for two CPU-bound processes against one (what 2 workers can give at best)."""
    import multiprocessing as mp

    alone = _spin()
    with mp.get_context("spawn").Pool(2) as pool:
        t0 = time.perf_counter()
        pool.map(_spin, [20_000_000, 20_000_000])
        both = time.perf_counter() - t0
    return 2 * alone / both


def place_scaling(n: int = 32) -> dict:
    """Setups evaluated per second by ``magtwin place``'s task pool on 1 and 2 local worker processes (the same n
    confocal setups, screened on a 15-degree octant at 5 mT; the results must be identical), and on a local Dask
    cluster of 2 worker processes."""
    from twin.placement.score import evaluate_setup
    from twin.placement.task_pool import map_tasks

    tasks = _place_tasks(n)
    rates, results = {}, {}
    for workers in (1, 2):
        # one worker is one core: this process as a worker (the field plugin's batches then use one thread)
        os.environ["MAGTWIN_IN_WORKER"] = "1" if workers == 1 else ""
        t0 = time.perf_counter()
        results[workers] = map_tasks(evaluate_setup, tasks, workers=workers)
        rates[workers] = len(tasks) / (time.perf_counter() - t0)
    os.environ.pop("MAGTWIN_IN_WORKER")
    same = [(r.coverage, r.clearance_mm) for r in results[1]] == [(r.coverage, r.clearance_mm) for r in results[2]]
    out = {"n_setups": len(tasks), "setups_per_s_1": rates[1], "setups_per_s_2": rates[2],
           "ratio": rates[2] / rates[1], "identical": same, "machine_ratio_2_processes": _cpu_ceiling()}
    try:
        from distributed import LocalCluster
    except ImportError:
        return out
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None) as cluster:
        t0 = time.perf_counter()
        dask_results = map_tasks(evaluate_setup, tasks, dask=cluster.scheduler_address)
        out["setups_per_s_dask_2"] = len(tasks) / (time.perf_counter() - t0)
    out["dask_identical"] = [r.coverage for r in dask_results] == [r.coverage for r in results[1]]
    return out


def sweep() -> dict:
    """``magtwin sweep`` on the free bench at 5 mT: 270 deg in 10-degree steps with joint 6 alone (the transverse
    bar of assets/tools/transverse_bar.toml) beside the same sweep by whole-arm motion with the default cylinder,
    and a full turn; arm seconds are the plans' motion time, seconds the computation."""
    from magtwin.jobs.sweep import sweep as sweep_job
    from twin.bench.config import load_tool
    from twin.bench.setup import Setup
    from twin.core.assets import asset

    setup = Setup(tool=load_tool(asset("tools", "transverse_bar.toml")))
    keys = ("n_steps", "n_reached", "n_segments", "n_designed_steps", "max_angle_error_deg", "max_amplitude_error_mT",
            "seconds", "arm_seconds")
    out = {}
    for name, span in (("270deg", (-220.0, 50.0)), ("full_turn", (-180.0, 170.0))):
        s = sweep_job(setup, field_T=5e-3, plane="xy", range_deg=span, step_deg=10.0).summary
        out[name] = {k: s[k] for k in keys} | {"cylinder": {k: s["cylinder"][k] for k in keys[:2] + keys[4:]},
                                             "arm_speedup": s.get("arm_speedup")}
    return out


def _real_bench(nominal, seed: int, poses):
    """A simulated real bench (every source of calibration/budget/sources.py at its value, drawn from seed):
    the true twin, its draw, the arm and Hall sensor, and readings (16 samples) at ``poses``, each with a fresh
    repeatability error (a calibration run without the physics: the arm where it is sent)."""
    from bridge.hall import SimHall
    from bridge.links.sim import SimRobot
    from calibration.bench.model import draw_truth
    from calibration.budget.sources import check_values
    from twin.bench.hall_model import HallModel

    truth, draw = draw_truth(nominal, check_values({}), np.random.default_rng(seed), poses[0])
    robot = SimRobot(nominal.setup, joint_noise_rad=draw.joint_noise_rad, seed=seed)
    hall = SimHall(truth, robot, HallModel(gain=tuple(map(tuple, draw.hall_matrix))), seed=seed)
    B = []
    for q in poses:
        robot.data.qpos[robot._adr] = q
        robot._hidden = robot._rng.normal(0.0, draw.joint_noise_rad, 6)
        B.append(hall.read(16).B_T)
    return truth, draw, robot, hall, np.array(B)


def calibration(benches: int = 5, held_out: int = 200) -> dict:
    """Held-out prediction of real benches after the whole-bench calibration on the designed trajectory,
    against the sensor-model fit on the paper-arc trajectory (the baseline), same benches: angle (deg) and |B|
    (%) between the predicted and the true reading at other rolls and configurations, and the fit's time."""
    from calibration.bench.design import candidate_poses, design_trajectory
    from calibration.bench.fit import fit_bench
    from calibration.bench.sensor_fit import fit_hall
    from calibration.bench.trajectory import calibration_trajectory
    from twin import Twin
    from twin.core.rotations import angle_between

    nominal = Twin()
    design = design_trajectory(nominal)
    arcs = np.array([s.q for s in calibration_trajectory(nominal) if s.q is not None])
    cands = candidate_poses(nominal)
    Qh = cands[np.random.default_rng(0).choice(len(cands), held_out, replace=False)]
    rows, fit_s = {"bench": [], "sensor": []}, []
    for seed in range(benches):
        truth, draw, _, _, B = _real_bench(nominal, 100 + seed, design.Q)
        B_arcs = _real_bench(nominal, 100 + seed, arcs)[-1]
        true = truth.states(Qh).B_sensor @ draw.hall_matrix.T
        t0 = time.perf_counter()
        cal = fit_bench(nominal, design.Q, B)
        fit_s.append(time.perf_counter() - t0)
        sensor = fit_hall(nominal, arcs, B_arcs)
        for key, pred in (("bench", cal.predict(Qh)), ("sensor", _calibrated_reading(nominal, sensor, Qh))):
            rows[key].append((np.degrees(angle_between(pred, true)),
                              100 * np.abs(np.linalg.norm(pred, axis=1) / np.linalg.norm(true, axis=1) - 1)))
    out = {"benches": benches, "held_out_poses": held_out, "n_poses_designed": len(design.Q),
           "n_poses_arcs": len(arcs), "fit_s_median": statistics.median(fit_s)}
    for key, r in rows.items():
        a, m = np.concatenate([x[0] for x in r]), np.concatenate([x[1] for x in r])
        out[key] = {"angle_deg_median": float(np.median(a)), "angle_deg_max": float(a.max()),
                    "magnitude_pct_median": float(np.median(m)), "magnitude_pct_max": float(m.max())}
    out["ratio_median_angle"] = out["sensor"]["angle_deg_median"] / out["bench"]["angle_deg_median"]
    return out


def _calibrated_reading(nominal, cal, Q):
    """The reading a calibration's twin predicts at joints Q (through its file, as every command applies it)."""
    import tempfile

    from calibration.calfile import apply_calibration, load_calibration, write_calibration
    from twin import Twin

    with tempfile.TemporaryDirectory() as tmp:
        path = write_calibration(Path(tmp) / "cal.toml", nominal, cal)
        twin = Twin(apply_calibration(nominal.setup, load_calibration(path)))
    return twin.hall_reading(twin.states(Q).B_sensor)


def refine(fields: int = 10, field_mT: float = 20.0) -> dict:
    """The Hall finish (64-sample readings) on a simulated real bench after its whole-bench calibration: for
    ``fields`` random fields at ``field_mT``, the true field's angle and |B| error against the target open loop
    (the baseline: the same request without refine) and refined."""
    import tempfile

    import magtwin
    from bridge import refine as finish
    from calibration.bench.design import design_trajectory
    from calibration.bench.fit import fit_bench
    from calibration.calfile import write_calibration
    from twin import Twin
    from twin.core.rotations import angle_between

    nominal = Twin()
    design = design_trajectory(nominal)
    _, _, robot, hall, B = _real_bench(nominal, 11, design.Q)
    cal = fit_bench(nominal, design.Q, B)
    rng = np.random.default_rng(0)
    errors, corrections = {"open_loop": [], "refined": []}, []
    with tempfile.TemporaryDirectory() as tmp:
        path = write_calibration(Path(tmp) / "cal.toml", nominal, cal)
        with magtwin.VectorMagnet(robot=robot, hall=hall, calibration=path, log_dir=Path(tmp) / "log") as vm:
            for _ in range(fields):
                u = rng.normal(size=3)
                target = field_mT * 1e-3 * u / np.linalg.norm(u)
                for key, flag in (("open_loop", False), ("refined", True)):
                    r = vm.set_field(target, refine=flag)
                    true = hall.true_field()
                    errors[key].append((float(np.degrees(angle_between(true, target))),
                                        float(abs(np.linalg.norm(true) - field_mT * 1e-3) * 1e3)))
                    corrections += [r.refine.corrections] if flag else []
    out = {"fields": fields, "field_mT": field_mT, "samples": finish.HALL_SAMPLES, "corrections_max": max(corrections),
           "one_move_scatter_deg_T": finish.move_scatter(vm.twin, design.Q[0], finish.JOINT_REPEATABILITY_RAD)}
    for key, e in errors.items():
        a = np.array(e)
        out[key] = {"angle_deg_median": float(np.median(a[:, 0])), "magnitude_mT_median": float(np.median(a[:, 1]))}
    return out


def budget(runs: int = 30) -> dict:
    """``magtwin budget`` as the acceptance asks (5 mT, 10-degree grid): the free octant at 16 and 1 Hall
    samples and the confocal octant at 16; the paper's situation is the baseline in the same run."""
    from magtwin.jobs.calibration import budget as budget_job
    from twin.bench.setup import Setup

    out = {}
    for scene, samples in (("free", 16), ("free", 1), ("confocal", 16)):
        t0 = time.perf_counter()
        s = budget_job(Setup(scene=scene), field_T=5e-3, step_deg=10.0, runs=runs, hall_samples=samples).summary
        c = s["calibrated"]
        out[f"{scene}_{samples}"] = {"paper_mean_deg": s["mean_deg"], "calibrated_mean_deg": c["mean_deg"],
                                     "calibrated_p95_deg": c["p95_deg"], "n_poses": s["n_poses"],
                                     "ratio_paper_over_calibrated": s["mean_deg"] / c["mean_deg"],
                                     "wall_s": time.perf_counter() - t0}
    return out


def motion(step_deg: float = 10.0, field_mT: float = 5.0) -> dict:
    """Arm time of the 10-degree octant at 5 mT (``magtwin design --method auto``'s targets), run on the simulated
    arm: ``rest_to_rest_arm_s`` in the grid's meander (the paper's order) stopping at every via point (the
    bridge's rest-to-rest moves), ``arm_s`` in the least-time order (``plan_sequence(order="tour")``) with each
    segment one time-optimal motion (``Tolerances(motion="smooth")``, ``twin.planning.smoothing``). Both count
    moving and settling, not the measurement's dwell, under the same speed cap; both plans pass the safety
    gate's dense check before they run, and every smooth curve is checked densely again before it is sent.
    ``unfree_samples``: how often the simulated arm, sampled every 25 physics steps, was inside the margin.
    Also ``track_move_median_s`` (``_track_moves``) and the 5-site session's arm time (``_session_arm_time``)."""
    import tempfile

    from bridge.hall import SimHall
    from bridge.links.sim import SimRobot
    from bridge.runs.run import Tolerances, execute_plan
    from twin import Setup, Twin
    from twin.planning.sequence import plan_sequence
    from twin.studies.design_grid import run_design
    from twin.studies.scan import grid

    ay, az = grid(0, 90, step_deg, "alpha_y"), grid(0, 90, step_deg, "alpha_z")
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for scene in ("free", "confocal"):
            twin = Twin(Setup(scene=scene))
            stops = run_design(twin, field_mT * 1e-3, ay, az, ("axis",), workers=None).stops()
            entry = {}
            for key, order, how in (("rest_to_rest_arm_s", "given", "stops"), ("arm_s", "tour", "smooth")):
                plan = plan_sequence(twin, stops, order=order)
                robot = SimRobot(twin.setup)
                t0 = time.perf_counter()
                execute_plan(plan, twin, robot, SimHall(twin, robot), Path(tmp) / f"{scene}_{order}",
                             tolerances=Tolerances(motion=how))
                entry[key], entry["targets"] = robot.sim_time_s, plan.n_targets
                entry[f"{key}_unfree_samples"] = robot.unfree_samples
                entry[f"{key}_wall_s"] = time.perf_counter() - t0
            entry["ratio"] = entry["arm_s"] / entry["rest_to_rest_arm_s"]
            out[scene] = entry
    out.update(_track_moves())
    out["session"] = _session_arm_time()
    return out


def _session_arm_time() -> dict:
    """The 5-site confocal session (``assets/sessions/confocal_5_sites.toml``): the arm's time over all sites and
    whether every fitted axis is within 1 deg, with the VectorMagnet's smooth motions (``arm_s``) and with its
    rest-to-rest moves (``stops_arm_s``) in the same run."""
    import tempfile

    from bridge.runs.log import RunLog
    from magtwin.workflows.session import load_session, run_session
    from twin.core.assets import asset

    spec = load_session(asset("sessions", "confocal_5_sites.toml"))
    out = {}
    for key, motion in (("arm_s", "smooth"), ("stops_arm_s", "stops")):
        with tempfile.TemporaryDirectory() as tmp:
            log = RunLog(Path(tmp) / "session.jsonl")
            try:
                s = run_session(spec, Path(tmp), [], log, motion=motion)
            finally:
                log.close()
        out[key] = s["arm_s_total"]
        out[f"{key}_all_axes_within_1deg"] = s["all_axes_within_1deg"]
    out["ratio"] = out["arm_s"] / out["stops_arm_s"]
    return out


def _track_moves(duration_s: float = 600.0) -> dict:
    """``motion.track_move_median_s``: over the moves of the bench's ``track`` run (confocal, D = 0.1 deg^2/s,
    seed 0) whose field turns by at most 5 deg at unchanged |B|, the median time from the command to the
    settled arm (sag correction included); beside it the same run with rest-to-rest moves and no sag
    feed-forward (``VectorMagnet(motion="stops")``), the baseline."""
    import tempfile

    from magtwin.jobs.rehearse import track as track_job
    from magtwin.workflows.track_bench import TrackBench

    out = {}
    for key, motion in (("track_move_median_s", "smooth"), ("track_move_median_s_stops", "stops")):
        bench = TrackBench("confocal", math.radians(math.radians(0.1)), duration_s, motion=motion)
        with tempfile.TemporaryDirectory() as tmp:
            s = track_job(bench, Path(tmp) / "track").summary
        out[key] = s["move_s_median_small_turns"]
        out[f"{key}_n_moves"] = s["n_small_turns"]
        out[f"{key}_track_mean_angle_deg"] = s["mean_angle_deg"]
        out[f"{key}_improvement_over_hold"] = s["improvement_over_hold"]
    return out


BENCHMARKS: dict[str, Callable[[], dict]] = {
    "import_time": import_time,
    "field_throughput": field_throughput,
    "collision_rate": collision_rate,
    "collision_rate_confocal": collision_rate_confocal,
    "ik_success": ik_success,
    "scan_time": scan_time,
    "plan_time": plan_time,
    "design_time": design_time,
    "design_grid": design_grid,
    "coverage": coverage,
    "track": track,
    "place_scaling": place_scaling,
    "sweep": sweep,
    "calibration": calibration,
    "refine": refine,
    "budget": budget,
    "motion": motion,
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help=f"entries to run (default all): {', '.join(BENCHMARKS)}")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in BENCHMARKS]
    if unknown:
        parser.exit(2, f"bench.py: error: unknown benchmark {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}\n")
    report = {name: BENCHMARKS[name]() for name in (args.names or BENCHMARKS)}
    report["_machine"] = {"python": platform.python_version(), "cpu_count": os.cpu_count(),
                          "platform": platform.platform()}
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
